"""Benchmark suites: which clips, robots and methods a `mimicbench run` covers.

A suite is a TOML file, `bench/suites/<name>.toml` or any user file:

    description = "what this suite measures"
    clips = ["cmu_02_05", "mocap/*.bvh", "more_clips/"]   # ids, globs, files or folders; [] = search path
    subfolders = false                                    # true: also folders' asfamc/ (CMU AMC copies)
    robots = ["talos", "g1"]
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

import glob
import hashlib
import os
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from bench.errors import BadInput

SUITES_DIR = Path(__file__).resolve().parent / "suites"
CLIP_SUFFIXES = (".bvh", ".amc")
_TOP_KEYS = {"name", "description", "clips", "subfolders", "robots", "methods", "timeout_s", "replay", "external"}
_EXTERNAL_KEYS = {"label", "folder", "format", "fps", "robots"}
_FORMATS = ("auto", "npz", "gmr", "csv", "mjlab")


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
    robots: tuple[str, ...] = ("talos", "g1")
    methods: tuple[MethodEntry, ...] = ()
    external: tuple[ExternalEntry, ...] = ()
    replay: dict[str, Any] = field(default_factory=dict)
    timeout_s: float = 600.0
    text_sha256: str = ""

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
    raw_bytes = path.read_bytes()
    try:
        text = raw_bytes.decode("utf-8")
        data = tomllib.loads(text)
    except UnicodeDecodeError:
        raise BadInput("suite file is not UTF-8 text", path) from None
    except tomllib.TOMLDecodeError as exc:
        raise BadInput(f"not valid TOML: {exc}", path, _toml_error_line(exc)) from None
    return parse_suite(data, path, text, hashlib.sha256(raw_bytes).hexdigest())


def parse_suite(data: dict[str, Any], path: Path | None, text: str = "", sha: str = "") -> Suite:
    def bad(message: str, needle: str | None = None) -> BadInput:
        return BadInput(message, path, _line_of(text, needle) if needle else None)

    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise bad(f"unknown suite key {unknown[0]!r} (known: {', '.join(sorted(_TOP_KEYS))})", unknown[0])
    name = str(data.get("name") or (path.stem if path else "suite"))
    clips = _str_list(data.get("clips", []), "clips", bad)
    robots = _str_list(data.get("robots", ["talos", "g1"]), "robots", bad)
    if not robots:
        raise bad("robots is empty", "robots")
    methods = _methods(data.get("methods", {}), bad)
    external = _external(data.get("external", []), path.parent if path else Path.cwd(), bad)
    labels = [m.label for m in methods] + [e.label for e in external]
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
    timeout = data.get("timeout_s", 600.0)
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or timeout <= 0:
        raise bad(f"timeout_s must be a positive number of seconds, got {timeout!r}", "timeout_s")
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
    )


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
        names = _split_names(robots)
        if not names:
            raise BadInput("--robots is empty")
        suite = replace(suite, robots=tuple(names))
    if methods:
        picked = _split_names(methods)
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
        tops = {Path(d).resolve() for d in dirs}
        return [p for p in hits if Path(p).resolve().parent in tops or Path(p).resolve() in tops]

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
            hits = [h for h in hits if h.suffix.lower() in CLIP_SUFFIXES and h.is_file()]
            if not hits:
                raise BadInput(f"clip pattern {entry!r} matches no .bvh or .amc file", suite.source)
            found.extend(hits)
        elif expanded.is_dir():
            found.extend(find_clips([expanded]))
        else:
            found.append(expanded)
    if ids:
        pool = find_clips(list(search_path))
        for clip_id in ids:
            hits = [p for p in pool if p.stem == clip_id or p.stem.startswith(clip_id + "_")]
            if not hits:
                where = ", ".join(str(p) for p in search_path) or "the demo clips"
                raise BadInput(f"clip {clip_id!r} is not on the clip search path ({where})", suite.source)
            found.extend(hits)
    unique: dict[Path, None] = {}
    for p in found:
        unique.setdefault(Path(p).resolve(), None)
    return list(unique)


def clip_id(path: Path) -> str:
    """The name a clip goes by in the results (its file stem)."""
    return Path(path).stem


def _is_id(entry: str, base: Path) -> bool:
    if any(ch in entry for ch in "*?[") or "/" in entry or os.sep in entry or entry.startswith("~"):
        return False
    if Path(entry).suffix.lower() in CLIP_SUFFIXES:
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
        if fmt not in _FORMATS:
            raise bad(f"external format {fmt!r} is not one of {', '.join(_FORMATS)}", fmt)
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
