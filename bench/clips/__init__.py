"""Mocap clips: read BVH and CMU ASF/AMC files into a `HumanMotion`, find clips on a search path.

    from bench.clips import load_clip, find_clips
    human = load_clip("cmu_02_05_punch_strike.bvh")     # metres, Z-up, facing +X
    human.position("right_wrist")                        # [T, 3], canonical joint names

Modules: bvh (BVH reader/writer), asfamc (ASF/AMC reader), skeleton (RawClip, forward
kinematics), build (units, axes, heading, floor), conventions (canonical joint names), catalog
(clips/catalog.toml, checksums), demo (the project's own generated clips).
"""

from __future__ import annotations

from pathlib import Path

from bench.clips.human import HumanMotion
from bench.errors import BadInput

CLIP_SUFFIXES = (".bvh", ".amc")

__all__ = ["HumanMotion", "find_clips", "load_clip", "asf_for"]


def asf_for(amc: Path) -> Path | None:
    """The ASF skeleton of an AMC file in the same folder: `SS_TT.amc` -> `SS.asf`, else `SS_TT.asf`."""
    stem = amc.stem
    candidates = [stem.split("_")[0], stem]
    folders = [amc.parent]
    if amc.is_symlink():  # a clip set of links: the skeleton may sit beside the link's target
        folders.append(amc.resolve().parent)
    for folder in folders:
        for c in candidates:
            for suffix in (".asf", ".ASF"):
                path = folder / (c + suffix)
                if path.is_file():
                    return path
    return None


def load_clip(path: str | Path, asf: str | Path | None = None) -> HumanMotion:
    """Read a .bvh file, or a CMU .amc file with its .asf skeleton (`asf`, else found beside it)."""
    from bench.clips.build import build_human

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".bvh":
        from bench.clips.bvh import bvh_to_raw, read_bvh

        if asf is not None:
            raise BadInput("an ASF skeleton (--asf) goes with an .amc clip, not a .bvh file", path)
        return build_human(bvh_to_raw(read_bvh(path)), path)
    if suffix == ".amc":
        from bench.clips.asfamc import amc_to_raw, read_amc, read_asf

        if not path.is_file():
            raise BadInput("no such file", path)
        skeleton_path = Path(asf) if asf is not None else asf_for(path)
        if skeleton_path is None:
            raise BadInput(
                f"no ASF skeleton for this AMC (looked for {path.stem.split('_')[0]}.asf beside it); give --asf FILE",
                path,
            )
        skeleton = read_asf(skeleton_path)
        return build_human(amc_to_raw(skeleton, read_amc(path, skeleton)), path)
    if suffix == ".asf":
        amcs = sorted(p.name for p in path.parent.glob(f"{path.stem}_*.amc")) if path.parent.is_dir() else []
        hint = f" (beside it: {', '.join(amcs[:3])})" if amcs else " and there is no AMC beside it"
        raise BadInput(f"an ASF file is a skeleton without motion: give its AMC file{hint}", path)
    if not path.exists():
        raise BadInput("no such file", path)
    raise BadInput(f"not a clip file: expected .bvh or .amc, got {path.suffix or 'no extension'!r}", path)


def find_clips(dirs: list[Path] | list[str]) -> list[Path]:
    """Every .bvh file, and every .amc file that has its .asf, in the given directories (sorted).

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
            for p in sorted(folder.iterdir()):
                if not p.is_file():  # a FIFO, socket or dangling link named *.bvh would hang or fail a read
                    continue
                if p.suffix.lower() == ".bvh" or (p.suffix.lower() == ".amc" and asf_for(p) is not None):
                    found.append(p)
    seen: set[Path] = set()
    unique = []
    for p in found:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(p)
    return unique
