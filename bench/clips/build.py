"""RawClip -> HumanMotion: length unit, up axis, heading, floor, canonical names.

The world of a HumanMotion: metres, Z up, floor z = 0 at the lowest ankle/toe (joint origins and
the toes' End Site tips) of the first frame, pelvis above the origin at the first frame, facing
+X (the performer's left along +Y) at the first frame, the heading taken from the hips and the
shoulders together.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from bench.clips import conventions
from bench.clips.human import HumanMotion
from bench.clips.skeleton import RawClip, end_site_positions, forward_kinematics
from bench.errors import BadInput

# Length units a mocap file uses, in metres. "cmu" is the CMU ASF unit (length 0.45: 1/0.45 inch),
# which CMU's BVH conversions keep: a standing hip height of about 17.8 units.
UNITS: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "cmu": 0.0254 / 0.45,
}
THIGH_PLUS_SHIN_M = 0.85  # a typical adult's hip-to-ankle length when straight

# Rotations taking a file's up axis to +Z (then the heading is fixed by a turn about Z).
_TO_Z_UP = {
    "Z": np.eye(3),
    "Y": Rotation.from_euler("x", 90, degrees=True).as_matrix(),  # y -> z, z -> -y
    "X": Rotation.from_euler("y", -90, degrees=True).as_matrix(),  # x -> z
    "-Z": Rotation.from_euler("x", 180, degrees=True).as_matrix(),
    "-Y": Rotation.from_euler("x", -90, degrees=True).as_matrix(),
    "-X": Rotation.from_euler("y", 90, degrees=True).as_matrix(),
}


def detect_units(raw: RawClip, canonical: dict[str, str], path: Path | str) -> float:
    """The file's length unit in metres, from the leg bones (thigh + shin), pose-independent."""
    index = {n: i for i, n in enumerate(raw.names)}
    lengths = []
    for side in ("left", "right"):
        knee, ankle = index[canonical[f"{side}_knee"]], index[canonical[f"{side}_ankle"]]
        lengths.append(
            np.linalg.norm(raw.local_translations[0, knee]) + np.linalg.norm(raw.local_translations[0, ankle])
        )
    leg = float(np.mean(lengths))
    if not math.isfinite(leg) or leg <= 0:
        raise BadInput("cannot tell the length unit: the legs have zero length", path)
    name, unit = min(UNITS.items(), key=lambda kv: abs(math.log(leg * kv[1] / THIGH_PLUS_SHIN_M)))
    if not 0.3 <= leg * unit <= 1.6:
        raise BadInput(f"cannot tell the length unit: thigh + shin is {leg:g} file units", path)
    return unit


def detect_up_axis(positions: np.ndarray, index: dict[str, int]) -> str:
    """The file axis along which the head stands above the ankles (median over the clip)."""
    ankles = 0.5 * (positions[:, index["left_ankle"]] + positions[:, index["right_ankle"]])
    up = np.median(positions[:, index["head"]] - ankles, axis=0)
    axis = int(np.argmax(np.abs(up)))
    return ("-" if up[axis] < 0 else "") + "XYZ"[axis]


def build_human(raw: RawClip, path: str | Path, name: str | None = None) -> HumanMotion:
    path = Path(path)
    if len(raw.local_rotations) == 0:
        raise BadInput("the clip has no frames", path)
    found = conventions.detect(raw.names, path)
    canonical = found.canonical
    unit = raw.units_to_m if raw.units_to_m else detect_units(raw, canonical, path)

    rot, pos = forward_kinematics(raw.parents, raw.local_rotations, raw.local_translations * unit)
    idx = {key: raw.names.index(file_name) for key, file_name in canonical.items()}
    up_axis = detect_up_axis(pos, idx)
    A = _TO_Z_UP[up_axis]
    left = (pos[0, idx["left_hip"]] - pos[0, idx["right_hip"]]) + (
        pos[0, idx["left_shoulder"]] - pos[0, idx["right_shoulder"]]
    )
    left = A @ left
    yaw = math.pi / 2 - math.atan2(left[1], left[0])
    A = Rotation.from_euler("z", yaw).as_matrix() @ A

    pos = pos @ A.T
    rot = A @ rot
    tips = end_site_positions({j: t * unit for j, t in raw.end_sites.items()}, rot, pos)
    feet = [pos[0, idx[k]] for k in ("left_ankle", "right_ankle", "left_toe", "right_toe") if k in idx]
    feet += [tips[idx[k]][0] for k in ("left_toe", "right_toe") if k in idx and idx[k] in tips]
    shift = np.array([-pos[0, idx["pelvis"], 0], -pos[0, idx["pelvis"], 1], -min(p[2] for p in feet)])
    pos = pos + shift
    tips = {j: t + shift for j, t in tips.items()}

    local = raw.local_rotations.copy()
    local[:, 0] = A @ local[:, 0]
    offsets = raw.local_translations[0] * unit
    offsets[0] = pos[0, 0]
    T = len(pos)
    return HumanMotion(
        name=name or path.stem,
        path=path,
        format=raw.format,
        fps=raw.fps,
        times=np.arange(T) / raw.fps,
        joint_names=raw.names,
        parents=raw.parents,
        offsets=offsets,
        local_rotations=local,
        global_rotations=rot,
        positions=pos,
        units_to_m=unit,
        up_axis=up_axis,
        convention=found.convention.name,
        canonical=canonical,
        file_frames=raw.file_frames,
        dropped_frames=raw.dropped_frames,
        end_sites={raw.names[j]: t for j, t in tips.items()},
    )
