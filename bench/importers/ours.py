"""mimicbench's own motion npz (CONTRACT.md), read by bench.motion.load_motion: the exact spline
when the file stores one, else a cubic through its samples. Joints are matched by name."""

from __future__ import annotations

from pathlib import Path

from bench.errors import BadInput
from bench.importers.mapping import Raw
from bench.importers.npzfile import is_archive, read_npz
from bench.motion import load_motion

FORMAT = "npz"
SUFFIXES: tuple[str, ...] = ()  # an .npz: told from mjlab's by its keys
NPZ = "a mimicbench motion (times, joint_names, q)"


def sniff(path: Path, head: bytes) -> bool:
    return is_archive(path, head) and {"times", "joint_names", "q"} <= set(read_npz(path))


def read(path: Path, fps: float | None) -> Raw:
    if fps is not None:
        raise BadInput("--fps does not apply to a mimicbench motion .npz (it stores its times)", path)
    motion, raw = load_motion(path)
    return Raw(
        q=raw["q"],
        joint_names=motion.joint_names,
        fps=None,
        fps_source="times",
        robot_hint=motion.robot,
        motion=motion,
        method=motion.method,
        clip=motion.clip,
        meta=motion.meta,
    )
