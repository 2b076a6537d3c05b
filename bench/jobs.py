"""Jobs: what one benchmark run is (a `Job`, picklable) and its `run_key`.

`expand_jobs` turns a suite into jobs, each with the key that names its row: a hash of the clip's
bytes, the robot's files, the method's full config, the replay settings and `code_version()` (the
source that shapes a row). How jobs are executed (worker pools, Ray) is bench.runner's; what one
job does is bench.runjob's. Neither of those is imported here.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.errors import BadInput
from bench.jsonable import plain

KEY_LENGTH = 20  # hex digits of the sha256 kept in run_key


@dataclass(frozen=True)
class Job:
    clip: str  # clip id (file stem)
    clip_path: str
    robot: str
    label: str  # the `method` column: a method entry's label or an external entry's label
    method: str  # the method run ("" for external motions)
    overrides: tuple[tuple[str, Any], ...]
    config: dict[str, Any]  # the method's full config after overrides (or the import settings)
    run_key: str
    out_dir: str
    timeout_s: float
    replay: dict[str, Any] = field(default_factory=dict)
    source: str = "method"  # "method" | "external"
    motion_file: str = ""  # external: the motion file
    motion_format: str = "auto"
    fps: float | None = None
    asf: str | None = None
    code_version: str = ""

    @property
    def stem(self) -> str:
        """File-name stem of this run's outputs (motion, rrd, time series): plain names only, so
        every file stays in its folder under the run directory (bench.names)."""
        from bench.names import check_name

        parts = [check_name(kind, value) for kind, value in (("clip", self.clip), ("robot", self.robot))]
        return f"{parts[0]}__{parts[1]}__{check_name('label', self.label)}__{self.run_key[:12]}"

    @property
    def name(self) -> str:
        return f"{self.clip} {self.robot} {self.label}"


# ----------------------------------------------------------------------------- run keys


_hash_cache: dict[tuple[str, int, int], str] = {}


def file_sha256(path: str | Path) -> str:
    path = Path(path)
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _hash_cache:
        digest = hashlib.sha256()
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                digest.update(chunk)
        _hash_cache[key] = digest.hexdigest()
    return _hash_cache[key]


# sources that shape tables and reports but not a run's numbers or files: editing them keeps results
NOT_RESULTS = (
    "bench/suites/",
    "bench/commands/",
    "bench/cli.py",
    "bench/compare.py",
    "bench/report.py",
    "bench/snapshots.py",
)


def code_version() -> str:
    """Package version + a hash of the source that decides results (bench/ and methods/ code and
    data files, less the presentation modules in NOT_RESULTS), so an edit that can change a run
    gives new run keys; the git commit goes into meta.json.
    `$MIMICBENCH_CODE_VERSION` replaces it (to keep results across edits known not to matter)."""
    pinned = os.environ.get("MIMICBENCH_CODE_VERSION")
    if pinned:
        return pinned
    from importlib.metadata import PackageNotFoundError, version

    from bench.paths import REPO_ROOT

    try:
        pkg = version("mimicbench")
    except PackageNotFoundError:
        pkg = "0"
    digest = hashlib.sha256()
    files: list[Path] = []
    for top in ("bench", "methods"):
        root = REPO_ROOT / top
        files += [p for p in root.rglob("*") if p.suffix in (".py", ".toml", ".json") and p.is_file()]
    for p in sorted(files):
        rel = p.relative_to(REPO_ROOT).as_posix()
        if rel.startswith(NOT_RESULTS) or "__pycache__" in rel:
            continue
        digest.update(rel.encode() + b"\0" + p.read_bytes() + b"\0")
    return f"{pkg}+{digest.hexdigest()[:12]}"


def robot_fingerprint(name: str) -> str:
    """sha256 of the robot's TOML and the URDF (and SRDF) it names."""
    from bench.names import check_name
    from bench.paths import robots_dir
    from bench.robots import robot_names
    from bench.robots.spec import load_spec

    toml = robots_dir() / f"{check_name('robot name', name)}.toml"
    if not toml.is_file():
        raise BadInput(f"unknown robot {name!r} (known: {', '.join(robot_names()) or 'none'})")
    digest = hashlib.sha256(toml.read_bytes())
    spec = load_spec(toml)
    for path in (spec.model.urdf, spec.model.srdf):
        if path is not None:
            digest.update(file_sha256(path).encode())
    return digest.hexdigest()


def make_run_key(parts: dict[str, Any]) -> str:
    text = json.dumps(parts, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:KEY_LENGTH]


# ----------------------------------------------------------------------------- jobs


def expand_jobs(
    suite: Any, clip_paths: list[Path], out_dir: Path, version: str | None = None
) -> tuple[list[Job], list[str]]:
    """Every clip x robot x (method entry | external entry) of the suite, with its run key.

    Returns the jobs and notes on what was left out (an external folder without a file for a clip).
    """
    import methods as method_registry
    from bench.suite import entry_of

    version = version or code_version()
    notes: list[str] = []
    robots = {r: robot_fingerprint(r) for r in suite.robots}
    for e in suite.external:
        for r in e.robots or ():
            robots.setdefault(r, robot_fingerprint(r))
    configs = {}
    for m in suite.methods:
        method = method_registry.get(m.method)
        with entry_of(suite, f"[methods.{m.label}]"):  # a bad setting names the suite file and line
            cfg = method_registry.make_config(method, dict(m.overrides))
        configs[m.label] = plain(method_registry.config_dict(cfg))
    with entry_of(suite, "[replay]"):
        replays = _replay_tables(suite.replay)
    jobs: list[Job] = []
    for clip_path in clip_paths:
        for replay in replays:  # one run per controller, the plan computed by each
            clip = _ClipRuns(suite, Path(clip_path), out_dir, robots, replay, version)
            jobs += clip.method_jobs(configs)
            jobs += clip.external_jobs(notes)
    return jobs, list(dict.fromkeys(notes))


class _ClipRuns:
    """The jobs of one clip: what every one of its runs shares (identity, clip hash, settings)."""

    def __init__(self, suite: Any, clip_path: Path, out_dir: Path, robots: dict, replay: dict, version: str):
        from bench.clips import sidecars
        from bench.suite import clip_id

        self.suite, self.robots, self.replay, self.version = suite, robots, replay, version
        self.cid = clip_id(clip_path)
        extra = sidecars(clip_path)
        self.asf = str(extra[0]) if extra else None
        self.hash = file_sha256(clip_path) + "".join(file_sha256(p) for p in extra)
        self.common = dict(
            clip=self.cid,
            clip_path=str(clip_path),
            out_dir=str(out_dir),
            timeout_s=suite.timeout_s,
            replay=replay,
            asf=self.asf,
            code_version=version,
        )

    def key(self, robot: str, label: str, **parts: Any) -> str:
        ident = {"clip": self.hash, "clip_id": self.cid, "robot": self.robots[robot], "label": label}
        return make_run_key({**ident, **parts, "replay": self.replay, "code": self.version})

    def method_jobs(self, configs: dict[str, Any]) -> list[Job]:
        jobs = []
        for robot in self.suite.robots:
            for m in self.suite.methods:
                config = configs[m.label]
                key = self.key(robot, m.label, method=m.method, config=config)
                jobs.append(
                    Job(
                        robot=robot,
                        label=m.label,
                        method=m.method,
                        overrides=m.overrides,
                        config=config,
                        run_key=key,
                        **self.common,
                    )
                )
        return jobs

    def external_jobs(self, notes: list[str]) -> list[Job]:
        jobs = []
        for e in self.suite.external:
            for robot in e.robots or self.suite.robots:
                found = _match_external(e.folder, self.cid, robot)
                if found is None:
                    notes.append(f"{e.label}: no motion file for {self.cid} on {robot} in {e.folder}")
                    continue
                if e.robots is None and found.parent.resolve() == Path(e.folder).resolve():
                    made_for = _robot_of(found, e.format, e.fps)
                    if made_for is not None and made_for != robot:
                        continue  # another robot's file: not a run of this one
                config = {"format": e.format, "fps": e.fps, "file": Path(found).name}
                key = self.key(robot, e.label, external=file_sha256(found), config=config)
                jobs.append(
                    Job(
                        robot=robot,
                        label=e.label,
                        method="",
                        overrides=(),
                        config=config,
                        run_key=key,
                        source="external",
                        motion_file=str(found),
                        motion_format=e.format,
                        fps=e.fps,
                        **self.common,
                    )
                )
        return jobs


@functools.cache
def _robot_of(path: Path, fmt: str, fps: float | None) -> str | None:
    """The robot a motion file is for, as the importer reads it (None when it cannot tell)."""
    try:
        from bench.importers import load_motion_file

        return str(load_motion_file(path, fmt, None, fps).robot)
    except Exception:  # noqa: BLE001 - undecided: the run itself will report the problem
        return None


def _replay_tables(settings: dict[str, Any]) -> list[dict[str, Any]]:
    """The [replay] table (bench.replay.settings, typed and bounded) as one plain table per
    controller: each a run's `replay` settings and part of its run key."""
    from bench.replay.settings import parse_replay, settings_table

    def bad(message: str, _key: str | None = None) -> BadInput:
        return BadInput(message)

    s = parse_replay(settings, bad)
    return [settings_table(s, c) for c in s.controllers]


def _match_external(folder: Path, cid: str, robot: str) -> Path | None:
    if not Path(folder).is_dir():
        raise BadInput("external folder does not exist", folder)
    from bench.importers import match_external

    found = match_external(Path(folder), cid, robot=robot)
    return Path(found) if found else None
