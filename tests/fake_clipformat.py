"""A test-only clip format, one module (registered by test_seams.py with
bench.clips.formats.register): a `.mocap` file holds BVH text, and its frame rate is in a `.rate`
file beside it (a sidecar, like an AMC's ASF skeleton)."""

from __future__ import annotations

from pathlib import Path

from bench.clips.bvh import bvh_to_raw, read_bvh
from bench.clips.skeleton import RawClip

FORMAT = "test/mocap"
SUFFIXES = (".mocap",)
SIDECAR = "rate"
SIDECAR_SUFFIXES = (".rate",)


def sidecars(path: Path) -> tuple[Path, ...]:
    rate = path.with_suffix(".rate")
    return (rate,) if rate.is_file() else ()


def missing_sidecar(path: Path) -> str:
    return f"no {path.stem}.rate beside this clip"


def sidecar_given(path: Path) -> str:
    return "a .rate file holds a frame rate, not a motion"


def read_clip(path: Path, sidecar: Path | None) -> RawClip:
    raw = bvh_to_raw(read_bvh(path))
    return raw._replace(format=FORMAT, fps=float(sidecar.read_text()))
