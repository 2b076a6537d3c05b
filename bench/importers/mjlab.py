"""mjlab / BeyondMimic motion npz (their csv_to_npz.py): `fps` ([1] or scalar), `joint_pos` and
`joint_vel` [T, D], `body_pos_w` [T, B, 3], `body_quat_w` [T, B, 4] (wxyz), `body_lin_vel_w`,
`body_ang_vel_w`. Body 0 is the root (pelvis). Joints are in the robot's documented order unless
the file names them (`joint_names` or `dof_names`): mjlab takes them from the MuJoCo model, whose
order is the URDF's. (Isaac Lab, which BeyondMimic's original scripts use, orders an articulation's
joints breadth-first: such a file must carry its joint names, or it would be read in the wrong
order.) `joint_vel` is not used: velocities come from the interpolation, like every other format's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.errors import BadInput
from bench.importers.mapping import Raw, check_finite, check_fps
from bench.importers.npzfile import is_archive, read_npz

FORMAT = "mjlab"
SUFFIXES: tuple[str, ...] = ()  # an .npz: told from ours by its keys
NPZ = "an mjlab one (fps, joint_pos)"
KEYS = ("fps", "joint_pos")


def sniff(path: Path, head: bytes) -> bool:
    return is_archive(path, head) and "joint_pos" in read_npz(path)


def read(path: Path, fps: float | None) -> Raw:
    raw = read_npz(path)
    if "joint_pos" not in raw or (fps is None and "fps" not in raw):
        missing = [k for k in KEYS if k not in raw]
        raise BadInput(f"not an mjlab motion: no {', '.join(missing)}", path)
    q = np.asarray(raw["joint_pos"], dtype=float)
    if q.ndim != 2:
        raise BadInput(f"joint_pos has shape {list(q.shape)}, expected [T, joints]", path)
    check_finite(path, "joint_pos", q)
    names = None
    for key in ("joint_names", "dof_names"):
        if key in raw:
            names = tuple(str(n) for n in np.asarray(raw[key]).reshape(-1))
    root_pos = root_quat = None
    if "body_pos_w" in raw and "body_quat_w" in raw:
        pos, quat = np.asarray(raw["body_pos_w"], dtype=float), np.asarray(raw["body_quat_w"], dtype=float)
        if pos.ndim != 3 or pos.shape[0] != len(q) or pos.shape[2] != 3:
            raise BadInput(f"body_pos_w has shape {list(pos.shape)}, expected [{len(q)}, bodies, 3]", path)
        if quat.shape != pos.shape[:2] + (4,):
            raise BadInput(f"body_quat_w has shape {list(quat.shape)}, expected {list(pos.shape[:2]) + [4]}", path)
        root_pos, root_quat = pos[:, 0], quat[:, 0]
        check_finite(path, "body_pos_w", root_pos)
        check_finite(path, "body_quat_w", root_quat)
    if fps is not None:
        rate, source = check_fps(path, fps, "--fps"), "--fps"
    else:
        rate, source = check_fps(path, raw["fps"], "the file's fps"), "file"
    return Raw(q=q, joint_names=names, fps=rate, fps_source=source, root_pos=root_pos, root_quat_wxyz=root_quat)


def write(
    path: str | Path,
    fps: float,
    joint_pos: np.ndarray,
    joint_vel: np.ndarray,
    body_pos_w: np.ndarray,
    body_quat_w: np.ndarray,
) -> Path:
    """Write a file in this format (tests, and converting our motions for other tools)."""
    path = Path(path)
    np.savez(
        path,
        fps=np.array([fps]),
        joint_pos=joint_pos,
        joint_vel=joint_vel,
        body_pos_w=body_pos_w,
        body_quat_w=body_quat_w,
        body_lin_vel_w=np.zeros_like(body_pos_w),
        body_ang_vel_w=np.zeros_like(body_pos_w),
    )
    return path
