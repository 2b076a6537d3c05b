"""The clip formats: one reader module each, registered in one table.

A reader module (bench/clips/bvh.py, bench/clips/asfamc.py) is a clip format when it defines

    FORMAT: str                       # its name in `clips info` / `clips list` ("bvh", "asf/amc")
    SUFFIXES: tuple[str, ...]         # clip file suffixes, lower case (".bvh",)
    def read_clip(path: Path, sidecar: Path | None) -> RawClip   # BadInput on a bad file

and, when a clip needs files beside it (CMU's .amc needs its subject's .asf skeleton):

    SIDECAR: str                      # what the extra file is called ("asf": the --asf option, clips list)
    SIDECAR_SUFFIXES: tuple[str, ...] # the extra file's suffixes (".asf",)
    def sidecars(path: Path) -> tuple[Path, ...]     # the files found beside the clip, () if none
    def missing_sidecar(path: Path) -> str           # the error when they are not there
    def sidecar_given(path: Path) -> str             # the error when the sidecar is given as the clip

Everything that asks "is this a clip, of which format, what else does it read" asks here: load_clip,
find_clips, `clips list` / `clips info`, the suites' clip patterns, the run key (which hashes the
sidecars too) and the importers' clip names. A new format is one reader module and one line in
`BUILTIN` (or `register(module)`, as the tests do).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from types import ModuleType

BUILTIN = ("bench.clips.bvh", "bench.clips.asfamc")
_registered: list[ModuleType | str] = list(BUILTIN)


def register(module: ModuleType | str) -> None:
    """Add a clip format (a module, or its dotted name); its suffixes must be new."""
    mod = importlib.import_module(module) if isinstance(module, str) else module
    for attr in ("FORMAT", "SUFFIXES", "read_clip"):
        if not hasattr(mod, attr):
            raise TypeError(f"{mod.__name__} is not a clip format: no {attr}")
    taken = set(clip_suffixes())
    if taken & set(mod.SUFFIXES):
        raise ValueError(f"{mod.__name__}: suffix already registered: {sorted(taken & set(mod.SUFFIXES))}")
    _registered.append(mod)


def unregister(module: ModuleType) -> None:
    _registered[:] = [m for m in formats() if m is not module]


def formats() -> list[ModuleType]:
    """The registered reader modules, in order (built-ins imported on first use)."""
    for i, m in enumerate(_registered):
        if isinstance(m, str):
            _registered[i] = importlib.import_module(m)
    return list(_registered)  # type: ignore[arg-type]


def clip_suffixes() -> tuple[str, ...]:
    """Every clip file suffix (lower case), e.g. (".bvh", ".amc")."""
    return tuple(s for m in formats() for s in m.SUFFIXES)


def sidecar_suffixes() -> tuple[str, ...]:
    return tuple(s for m in formats() for s in getattr(m, "SIDECAR_SUFFIXES", ()))


def format_of(path: str | Path) -> ModuleType | None:
    """The reader module for this file name (by suffix, case ignored), None when none reads it."""
    suffix = Path(path).suffix.lower()
    return next((m for m in formats() if suffix in m.SUFFIXES), None)


def sidecar_format(path: str | Path) -> ModuleType | None:
    """The reader module whose sidecar this file is (e.g. an .asf skeleton)."""
    suffix = Path(path).suffix.lower()
    return next((m for m in formats() if suffix in getattr(m, "SIDECAR_SUFFIXES", ())), None)


def sidecars(path: str | Path) -> tuple[Path, ...]:
    """The files beside a clip that reading it needs (hashed with it in the run key)."""
    fmt = format_of(path)
    return tuple(fmt.sidecars(Path(path))) if fmt is not None and hasattr(fmt, "sidecars") else ()


def is_complete(path: str | Path) -> bool:
    """A clip file whose sidecars are all there (what a folder walk lists)."""
    fmt = format_of(path)
    if fmt is None:
        return False
    return not hasattr(fmt, "sidecars") or bool(fmt.sidecars(Path(path)))
