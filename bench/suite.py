"""Benchmark suites: which clips, robots and methods a `mimicbench run` covers.

A suite is a TOML file, `bench/suites/<name>.toml` or any user file:

    description = "what this suite measures"
    clips = ["cmu_02_05", "mocap/*.bvh", "more_clips/"]   # ids, globs, files or folders; [] = search path
    subfolders = false                                    # true: also folders' asfamc/ (CMU AMC copies)
    robots = ["talos", "g1"]                              # default: every robot in the robots folder
    timeout_s = 600                                       # per run; a run past it becomes a failed row

    [methods.kinematic]                                   # one table per method, its config overrides
    [methods.alm]
    knot_spacing = 0.1
    [methods.alm_fine]                                    # a second configuration of the same method
    method = "alm"
    knot_spacing = 0.05

    [replay]                                              # bench.replay.settings: controller(s), durations,
    controllers = ["held", "wbc"]                         # rrd, timeseries; one run per controller
    hold_s = 1.0

    [report]                                              # what the report's Fig. 2 shows (optional)
    fig2_clip = "cmu_02_05"                               # default: the boxing clip
    fig2_joint = "arm_left_4_joint"                       # default: chosen by motion range

    [[external]]                                          # motions made by another tool, scored alike
    label = "gmr"
    folder = "../peers/gmr"                               # files matched to clips by name
    format = "auto"                                       # auto|npz|gmr|csv|mjlab
    robots = ["g1"]                                       # default: the suite's robots that
                                                          # the file is for (folder/<robot>/, or
                                                          # the robot the importer reads in it)
    fps = 30                                              # only for formats without a frame rate

`methods = ["kinematic", "alm"]` (a plain list) is accepted too. Relative paths resolve against
the suite file's folder. Clip ids (names that are neither a path nor a glob) are looked up on the
clip search path (CONTRACT.md): a clip matches an id when its file stem equals the id or starts
with `id_` (`cmu_02_05` matches `cmu_02_05_punch_strike.bvh`).
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import os
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from bench.clips.formats import clip_suffixes
from bench.errors import BadInput
from bench.limits import read_bytes
from bench.names import NAME_RULE, check_name, is_name

SUITES_DIR = Path(__file__).resolve().parent / "suites"
_TOP_KEYS = {
    "name",
    "description",
    "clips",
    "subfolders",
    "robots",
    "methods",
    "timeout_s",
    "replay",
    "external",
    "report",
}
_REPORT_KEYS = {"fig2_clip", "fig2_robot", "fig2_joint"}  # bench.report: which clip, robot, joint Fig. 2 shows
_EXTERNAL_KEYS = {"label", "folder", "format", "fps", "robots"}
MAX_TIMEOUT_S = 86_400.0  # a run's deadline: at most a day
MAX_SUITE_BYTES = 1 << 20


@dataclass(frozen=True)
class MethodEntry:
    """One column of the comparison: `label` runs method `method` with `overrides` on its config."""

    label: str
    method: str
    overrides: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class ExternalEntry:
    """Motions another tool produced, one file per clip in `folder`, scored as method `label`."""

    label: str
    folder: Path
    format: str = "auto"
    fps: float | None = None
    robots: tuple[str, ...] | None = None


@dataclass(frozen=True)
class Suite:
    name: str
    source: Path | None  # the TOML file it came from
    description: str = ""
    clips: tuple[str, ...] = ()  # as written: ids, globs, files, folders; () = the search path
    subfolders: bool = False  # also the asfamc/ sub-folders bench.clips.find_clips looks into
    robots: tuple[str, ...] = ()  # load_suite: every robot in the robots folder when the file names none
    methods: tuple[MethodEntry, ...] = ()
    external: tuple[ExternalEntry, ...] = ()
    replay: dict[str, Any] = field(default_factory=dict)
    timeout_s: float = 600.0
    text_sha256: str = ""
    report: dict[str, str] = field(default_factory=dict)  # [report]: fig2_clip, fig2_robot, fig2_joint

    @property
    def base_dir(self) -> Path:
        return self.source.parent if self.source is not None else Path.cwd()

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(m.label for m in self.methods) + tuple(e.label for e in self.external)

    def describe(self) -> dict[str, Any]:
        """JSON-ready summary (for meta.json)."""
        return {
            "name": self.name,
            "source": str(self.source) if self.source else None,
            "sha256": self.text_sha256,
            "description": self.description,
            "clips": list(self.clips),
            "subfolders": self.subfolders,
            "robots": list(self.robots),
            "methods": [{"label": m.label, "method": m.method, "overrides": dict(m.overrides)} for m in self.methods],
            "external": [
                {
                    "label": e.label,
                    "folder": str(e.folder),
                    "format": e.format,
                    "fps": e.fps,
                    "robots": list(e.robots) if e.robots else None,
                }
                for e in self.external
            ],
            "replay": dict(self.replay),
            "timeout_s": self.timeout_s,
            "report": dict(self.report),
        }


def suite_names() -> list[str]:
    """The suites shipped in bench/suites/."""
    return sorted(p.stem for p in SUITES_DIR.glob("*.toml"))


def load_suite(name_or_path: str | Path) -> Suite:
    """A shipped suite by name, or a TOML file by path."""
    text_path = Path(name_or_path)
    if text_path.suffix == ".toml" or text_path.exists() or os.sep in str(name_or_path):
        path = text_path
        if not path.is_file():
            raise BadInput("no such suite file", path)
    else:
        path = SUITES_DIR / f"{name_or_path}.toml"
        if not path.is_file():
            raise BadInput(f"unknown suite {str(name_or_path)!r} (shipped: {', '.join(suite_names())}; or give a file)")
    raw_bytes = read_bytes(path, "suite file", MAX_SUITE_BYTES)
    try:
        text = raw_bytes.decode("utf-8")
        data = tomllib.loads(text)
    except UnicodeDecodeError:
        raise BadInput("suite file is not UTF-8 text", path) from None
    except tomllib.TOMLDecodeError as exc:
        raise BadInput(f"not valid TOML: {exc}", path, _toml_error_line(exc)) from None
    except RecursionError:  # arrays nested thousands deep
        raise BadInput("not usable TOML: nested too deep", path) from None
    return parse_suite(data, path, text, hashlib.sha256(raw_bytes).hexdigest())


def parse_suite(data: dict[str, Any], path: Path | None, text: str = "", sha: str = "") -> Suite:
    def bad(message: str, needle: str | None = None) -> BadInput:
        return BadInput(message, path, _line_of(text, needle) if needle else None)

    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise bad(f"unknown suite key {unknown[0]!r} (known: {', '.join(sorted(_TOP_KEYS))})", unknown[0])
    name = str(data.get("name") or (path.stem if path else "suite"))
    clips = _str_list(data.get("clips", []), "clips", bad)
    robots = _str_list(data["robots"], "robots", bad) if "robots" in data else _every_robot()
    if not robots:
        raise bad("robots is empty", "robots")
    methods = _methods(data.get("methods", {}), bad)
    external = _external(data.get("external", []), path.parent if path else Path.cwd(), bad)
    labels = [m.label for m in methods] + [e.label for e in external]
    robot_names = robots + [r for e in external for r in e.robots or ()]
    _check_names(robot_names, labels, [m.method for m in methods], bad)
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise bad(f"label {dup[0]!r} is used twice (methods and external entries need distinct labels)", dup[0])
    if not labels:
        raise bad("the suite names no methods and no external entries", "methods")
    replay = data.get("replay", {})
    from bench.replay.settings import parse_replay

    parse_replay(replay, bad)  # typed and checked here, with the file's line
    subfolders = data.get("subfolders", False)
    if not isinstance(subfolders, bool):
        raise bad("subfolders must be true or false", "subfolders")
    report = data.get("report", {})
    if not isinstance(report, dict) or not all(isinstance(v, str) for v in report.values()):
        raise bad("[report] must be a table of strings (fig2_clip, fig2_robot, fig2_joint)", "report")
    if set(report) - _REPORT_KEYS:
        key = sorted(set(report) - _REPORT_KEYS)[0]
        raise bad(f"unknown [report] key {key!r} (known: {', '.join(sorted(_REPORT_KEYS))})", key)
    timeout = data.get("timeout_s", 600.0)
    number = not isinstance(timeout, bool) and isinstance(timeout, (int, float))
    if not number or not (0 < timeout <= MAX_TIMEOUT_S):  # NaN fails too: it would disable the deadline
        raise bad(
            f"timeout_s must be a positive number of seconds, at most {MAX_TIMEOUT_S:g}, got {timeout!r}", "timeout_s"
        )
    return Suite(
        name=name,
        source=path.resolve() if path else None,
        description=str(data.get("description", "")),
        clips=tuple(clips),
        subfolders=subfolders,
        robots=tuple(robots),
        methods=tuple(methods),
        external=tuple(external),
        replay=dict(replay),
        timeout_s=float(timeout),
        text_sha256=sha,
        report=dict(report),
    )


def _check_names(robots: list[str], labels: list[str], methods: list[str], bad) -> None:
    """Robot names and labels name files under the run folder: plain names only (bench.names)."""
    for kind, values in (("robot name", robots), ("label", labels), ("method", methods)):
        for value in values:
            if not is_name(value):
                raise bad(f"{kind} {value!r} is not a plain name ({NAME_RULE})", value)


def with_overrides(
    suite: Suite,
    *,
    clips: list[Path] | None = None,
    robots: str | list[str] | None = None,
    methods: str | list[str] | None = None,
) -> Suite:
    """The suite with the CLI's `--clips`, `--robots a,b`, `--methods a,b` applied.

    `--clips` replaces the suite's folders and globs (its clip ids are then looked up in the given
    folders); `--methods` picks labels: a label of the suite keeps its overrides, any other name is
    that method with its default settings.
    """
    if clips:
        suite = replace(suite, clips=tuple(c for c in suite.clips if _is_id(c, suite.base_dir)))
    if robots:
        names = [check_name("--robots: robot name", n) for n in _split_names(robots)]
        if not names:
            raise BadInput("--robots is empty")
        suite = replace(suite, robots=tuple(names))
    if methods:
        picked = [check_name("--methods: name", n) for n in _split_names(methods)]
        by_label = {m.label: m for m in suite.methods}
        ext = {e.label: e for e in suite.external}
        new_methods = tuple(by_label.get(n, MethodEntry(n, n)) for n in picked if n not in ext)
        new_ext = tuple(ext[n] for n in picked if n in ext)
        if not new_methods and not new_ext:
            raise BadInput("--methods is empty")
        suite = replace(suite, methods=new_methods, external=new_ext)
    return suite


def resolve_clips(suite: Suite, search_path: list[Path]) -> list[Path]:
    """The clip files the suite covers, in a stable order, without duplicates.

    `search_path` is the CONTRACT clip search path (`bench.paths.clip_search_path`); an empty
    list means the generated demo clips.
    """
    from bench.clips import find_clips as find_all

    def find_clips(dirs: list[Path]) -> list[Path]:
        hits = find_all(dirs)
        if suite.subfolders or not dirs:
            return hits
        # compared as listed, not resolved: a folder of symlinks to clips elsewhere is that folder's clips
        tops = {Path(os.path.abspath(d)) for d in dirs}
        return [p for p in hits if Path(os.path.abspath(p)).parent in tops or Path(os.path.abspath(p)) in tops]

    found: list[Path] = []
    base = suite.base_dir
    entries = list(suite.clips)
    paths = [e for e in entries if not _is_id(e, base)]
    ids = [e for e in entries if _is_id(e, base)]
    if not entries:
        found.extend(find_clips(list(search_path)))
    for entry in paths:
        expanded = _expand(entry, base)
        if any(ch in entry for ch in "*?["):
            hits = sorted(Path(p) for p in glob.glob(str(expanded), recursive=True))
            hits = [h for h in hits if h.suffix.lower() in clip_suffixes() and h.is_file()]
            if not hits:
                raise BadInput(f"clip pattern {entry!r} matches no {' or '.join(clip_suffixes())} file", suite.source)
            found.extend(hits)
        elif expanded.is_dir():
            found.extend(find_clips([expanded]))
        elif expanded.is_file():
            found.append(expanded)
        else:
            raise BadInput(f"clip {entry!r} names no file or folder ({expanded})", suite.source)
    if ids:
        pool = find_clips(list(search_path))
        for clip_id in ids:
            hits = [p for p in pool if p.stem == clip_id or p.stem.startswith(clip_id + "_")]
            if not hits:
                where = ", ".join(str(p) for p in search_path) or "the demo clips"
                raise BadInput(f"clip {clip_id!r} is not on the clip search path ({where})", suite.source)
            found.extend(hits)
    unique: dict[Path, Path] = {}  # the same file reached twice (a link and its target) is one clip
    for p in found:
        unique.setdefault(Path(p).resolve(), Path(os.path.abspath(p)))
    return list(unique.values())


def _every_robot() -> list[str]:
    """A suite that names no robots runs every robot of the robots folder (one TOML each)."""
    from bench.robots import robot_names

    return robot_names()


def clip_id(path: Path) -> str:
    """The name a clip goes by in the results (its file stem, a plain name: bench.names)."""
    stem = Path(path).stem
    if not is_name(stem):
        raise BadInput(f"the clip's file name {stem!r} is not a plain name ({NAME_RULE}): rename the file", path)
    return stem


def _is_id(entry: str, base: Path) -> bool:
    if any(ch in entry for ch in "*?[") or "/" in entry or os.sep in entry or entry.startswith("~"):
        return False
    if Path(entry).suffix.lower() in clip_suffixes():
        return False
    return not _expand(entry, base).exists()


def _expand(entry: str, base: Path) -> Path:
    path = Path(os.path.expandvars(os.path.expanduser(entry)))
    return path if path.is_absolute() else base / path


def _split_names(value: str | list[str]) -> list[str]:
    items = value.split(",") if isinstance(value, str) else list(value)
    return [s.strip() for s in items if s and s.strip()]


def _str_list(value: Any, key: str, bad) -> list[str]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, str) and v.strip() for v in value):
        raise bad(f"{key} must be a list of non-empty strings", key)
    return [v.strip() for v in value]


def _methods(value: Any, bad) -> list[MethodEntry]:
    if isinstance(value, list):
        return [MethodEntry(n, n) for n in _str_list(value, "methods", bad)]
    if not isinstance(value, dict):
        raise bad("methods must be a list of names or [methods.NAME] tables", "methods")
    entries = []
    for label, table in value.items():
        if not isinstance(table, dict):
            raise bad(f"methods.{label} must be a table of settings", label)
        settings = dict(table)
        method = str(settings.pop("method", label))
        entries.append(MethodEntry(label, method, tuple(sorted(settings.items()))))
    return entries


def _external(value: Any, base: Path, bad) -> list[ExternalEntry]:
    from bench.importers import formats as importer_formats

    if isinstance(value, dict):  # [external.gmr] tables
        value = [{"label": k, **v} if isinstance(v, dict) else v for k, v in value.items()]
    if not isinstance(value, list):
        raise bad("external must be [[external]] tables with label and folder", "external")
    entries = []
    for table in value:
        if not isinstance(table, dict) or "label" not in table or "folder" not in table:
            raise bad("each external entry needs a label and a folder", "external")
        unknown = sorted(set(table) - _EXTERNAL_KEYS)
        if unknown:
            raise bad(f"unknown key {unknown[0]!r} in an external entry (known: {', '.join(sorted(_EXTERNAL_KEYS))})")
        fmt = str(table.get("format", "auto"))
        known = ("auto", *importer_formats())
        if fmt not in known:
            raise bad(f"external format {fmt!r} is not one of {', '.join(known)}", fmt)
        fps = table.get("fps")
        if fps is not None and (isinstance(fps, bool) or not isinstance(fps, (int, float)) or fps <= 0):
            raise bad(f"external fps must be a positive number, got {fps!r}", "fps")
        robots = table.get("robots")
        folder = _expand(str(table["folder"]), base)
        entries.append(
            ExternalEntry(
                label=str(table["label"]),
                folder=folder,
                format=fmt,
                fps=None if fps is None else float(fps),
                robots=None if robots is None else tuple(_str_list(robots, "external robots", bad)),
            )
        )
    return entries


@contextlib.contextmanager
def entry_of(suite: Suite, needle: str) -> Iterator[None]:
    """A BadInput raised while checking one entry of the suite (a method's settings, [replay])
    comes out naming the suite file and the line where `needle` (e.g. `[methods.alm]`) is."""
    try:
        yield
    except BadInput as exc:
        if exc.file is not None or suite.source is None:
            raise
        try:
            line = _line_of(suite.source.read_text(encoding="utf-8"), needle)
        except (OSError, UnicodeDecodeError):
            line = None
        raise BadInput(exc.message, suite.source, line) from None


def _line_of(text: str, needle: str) -> int | None:
    for number, line in enumerate(text.splitlines(), start=1):
        if needle in line:
            return number
    return None


def _toml_error_line(exc: tomllib.TOMLDecodeError) -> int | None:
    line = getattr(exc, "lineno", None)
    if line:
        return int(line)
    import re

    match = re.search(r"line (\d+)", str(exc))
    return int(match.group(1)) if match else None
