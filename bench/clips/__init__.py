"""Mocap clips: read BVH and CMU ASF/AMC files into a `HumanMotion`, find clips on a search path.

    from bench.clips import load_clip, find_clips
    human = load_clip("cmu_02_05_punch_strike.bvh")     # metres, Z-up, facing +X
    human.position("right_wrist")                        # [T, 3], canonical joint names

Modules: formats (the table of clip formats), bvh (BVH reader/writer), asfamc (ASF/AMC reader),
skeleton (RawClip, forward kinematics), build (units, axes, heading, floor), conventions (canonical
joint names), catalog (clips/catalog.toml, checksums), demo (the project's own generated clips).
"""

from __future__ import annotations

from pathlib import Path
from typing import NoReturn

from bench.clips import formats
from bench.clips.asfamc import asf_for
from bench.clips.formats import sidecars
from bench.clips.human import HumanMotion
from bench.errors import BadInput

__all__ = ["HumanMotion", "find_clips", "load_clip", "asf_for", "sidecars"]


def load_clip(path: str | Path, asf: str | Path | None = None) -> HumanMotion:
    """Read a clip file of any registered format (bench.clips.formats): a .bvh file, or a CMU
    .amc file with its .asf skeleton (`asf`, else found beside it)."""
    from bench.clips.build import build_human

    path = Path(path)
    fmt = formats.format_of(path)
    if fmt is None:
        _not_a_clip(path)
    takes_sidecar = hasattr(fmt, "sidecars")
    if asf is not None and not takes_sidecar:
        with_sidecars = " or ".join(s for m in formats.formats() if hasattr(m, "sidecars") for s in m.SUFFIXES)
        raise BadInput(f"an ASF skeleton (--asf) goes with an {with_sidecars} clip, not a {path.suffix} file", path)
    sidecar = None
    if takes_sidecar:
        if not path.is_file():
            raise BadInput("no such file", path)
        found = fmt.sidecars(path)
        sidecar = Path(asf) if asf is not None else (found[0] if found else None)
        if sidecar is None:
            raise BadInput(fmt.missing_sidecar(path), path)
    return build_human(fmt.read_clip(path, sidecar), path)


def _not_a_clip(path: Path) -> NoReturn:
    owner = formats.sidecar_format(path)
    if owner is not None:
        raise BadInput(owner.sidecar_given(path), path)
    if not path.exists():
        raise BadInput("no such file", path)
    expected = " or ".join(formats.clip_suffixes())
    raise BadInput(f"not a clip file: expected {expected}, got {path.suffix or 'no extension'!r}", path)


def find_clips(dirs: list[Path] | list[str]) -> list[Path]:
    """Every clip file with its sidecars (a .bvh file, an .amc file that has its .asf), in the
    given directories (sorted).

    A directory's `asfamc/` sub-folder is searched too. An empty list means the generated demo
    clips. A file given instead of a directory is taken as it is.
    """
    if not dirs:
        from bench.clips.demo import demo_clips_dir

        dirs = [demo_clips_dir()]
    found: list[Path] = []
    for d in map(Path, dirs):
        if d.is_file():
            found.append(d)
            continue
        if not d.is_dir():
            raise BadInput("clip directory does not exist", d)
        for folder in (d, d / "asfamc"):
            if not folder.is_dir():
                continue
            found += [p for p in sorted(folder.iterdir()) if formats.is_complete(p)]
    seen: set[Path] = set()
    unique = []
    for p in found:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(p)
    return unique
