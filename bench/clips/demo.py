"""The project's own demo clips: parametric, synthetic motions written as BVH.

They let `mimicbench run` work on a machine without any mocap files. They are NOT motion capture:
each is made of minimum-jerk keyframe interpolation of wrist targets (in the chest frame),
two-bone inverse kinematics for each arm (elbow placed with a pole direction), and a little
trunk and knee motion. The files imitate CMU's MotionBuilder-friendly BVH conversions, so they
take the same reader path as the real clips: CMU joint names, Y-up, facing +Z, CMU length units
(0.0254 / 0.45 m), `Zrotation Yrotation Xrotation` channels, a synthetic T-pose in row 0, 60 fps.

- demo_jab_cross: boxing guard, three jab-cross combinations (left jab, right cross with a trunk
  turn), back to guard. 6 s. Peak wrist speed about 3.5 (jab) and 4.5 m/s (cross).
- demo_wave_two_arms: both arms rise overhead and wave side to side at 1.5 Hz, then lower. 6 s.
  Wrist speed under 1.8 m/s.
- demo_slow_reach: the right hand reaches forward and up, across to the left, and back, with a
  forward lean of the trunk. 8 s. Wrist speed under 0.8 m/s.

`demo_clips_dir()` writes them once (deterministically) into `bench.paths.cache_dir()/demo-clips`
and returns that folder.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from bench.clips.bvh import rotation_channels, write_bvh
from bench.paths import cache_dir

VERSION = "2"  # bump when the generator changes: the cached files are rewritten
FPS = 60.0
UNIT_M = 0.0254 / 0.45  # CMU's length unit
ROT_CHANNELS = ("Zrotation", "Yrotation", "Xrotation")
ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", *ROT_CHANNELS)

# The skeleton, metres, Y-up, facing +Z, the performer's left along +X (CMU MotionBuilder names).
# name, parent, offset; End Sites below.
SKELETON: tuple[tuple[str, str | None, tuple[float, float, float]], ...] = (
    ("Hips", None, (0.0, 0.0, 0.0)),
    ("LHipJoint", "Hips", (0.0, 0.0, 0.0)),
    ("LeftUpLeg", "LHipJoint", (0.09, -0.09, 0.0)),
    ("LeftLeg", "LeftUpLeg", (0.0, -0.40, 0.0)),
    ("LeftFoot", "LeftLeg", (0.0, -0.40, 0.0)),
    ("LeftToeBase", "LeftFoot", (0.0, -0.04, 0.13)),
    ("RHipJoint", "Hips", (0.0, 0.0, 0.0)),
    ("RightUpLeg", "RHipJoint", (-0.09, -0.09, 0.0)),
    ("RightLeg", "RightUpLeg", (0.0, -0.40, 0.0)),
    ("RightFoot", "RightLeg", (0.0, -0.40, 0.0)),
    ("RightToeBase", "RightFoot", (0.0, -0.04, 0.13)),
    ("LowerBack", "Hips", (0.0, 0.0, 0.0)),
    ("Spine", "LowerBack", (0.0, 0.10, 0.0)),
    ("Spine1", "Spine", (0.0, 0.12, 0.0)),
    ("Neck", "Spine1", (0.0, 0.20, 0.0)),
    ("Neck1", "Neck", (0.0, 0.06, 0.0)),
    ("Head", "Neck1", (0.0, 0.06, 0.01)),
    ("LeftShoulder", "Spine1", (0.02, 0.17, 0.0)),
    ("LeftArm", "LeftShoulder", (0.17, 0.0, 0.0)),
    ("LeftForeArm", "LeftArm", (0.28, 0.0, 0.0)),
    ("LeftHand", "LeftForeArm", (0.25, 0.0, 0.0)),
    ("LeftFingerBase", "LeftHand", (0.0, 0.0, 0.0)),
    ("LeftHandIndex1", "LeftFingerBase", (0.08, 0.0, 0.0)),
    ("LThumb", "LeftHand", (0.0, 0.0, 0.0)),
    ("RightShoulder", "Spine1", (-0.02, 0.17, 0.0)),
    ("RightArm", "RightShoulder", (-0.17, 0.0, 0.0)),
    ("RightForeArm", "RightArm", (-0.28, 0.0, 0.0)),
    ("RightHand", "RightForeArm", (-0.25, 0.0, 0.0)),
    ("RightFingerBase", "RightHand", (0.0, 0.0, 0.0)),
    ("RightHandIndex1", "RightFingerBase", (-0.08, 0.0, 0.0)),
    ("RThumb", "RightHand", (0.0, 0.0, 0.0)),
)
END_SITES = {
    "LeftToeBase": (0.0, -0.02, 0.05),
    "RightToeBase": (0.0, -0.02, 0.05),
    "Head": (0.0, 0.17, 0.0),
    "LeftHandIndex1": (0.06, 0.0, 0.0),
    "LThumb": (0.03, 0.0, 0.03),
    "RightHandIndex1": (-0.06, 0.0, 0.0),
    "RThumb": (-0.03, 0.0, 0.03),
}
NAMES = tuple(s[0] for s in SKELETON)
IDX = {n: i for i, n in enumerate(NAMES)}
PARENTS = tuple(-1 if p is None else IDX[p] for _, p, _ in SKELETON)
OFFSETS = np.array([o for _, _, o in SKELETON])
CHEST_ORIGIN = OFFSETS[IDX["Spine"]] + OFFSETS[IDX["Spine1"]]  # in the pelvis frame, spine unbent below Spine1
UPPER_ARM = np.linalg.norm(OFFSETS[IDX["LeftForeArm"]])
FOREARM = np.linalg.norm(OFFSETS[IDX["LeftHand"]])
LEG = np.linalg.norm(OFFSETS[IDX["LeftLeg"]]) + np.linalg.norm(OFFSETS[IDX["LeftFoot"]])
STAND_HEIGHT = 0.09 + LEG + 0.04 + 0.02  # pelvis above the toe tips with straight legs


def min_jerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def keyframes(t: np.ndarray, keys: list[tuple[float, object]]) -> np.ndarray:
    """Minimum-jerk interpolation between (time, value) keys; held before the first, after the last."""
    times = np.array([k[0] for k in keys])
    values = np.array([np.asarray(k[1], float) for k in keys])
    out = np.empty((len(t), *values.shape[1:]))
    seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1)
    for i, (ti, si) in enumerate(zip(t, seg, strict=True)):
        if si >= len(times) - 1:
            out[i] = values[-1]
        else:
            s = min_jerk(np.array((ti - times[si]) / (times[si + 1] - times[si])))
            out[i] = values[si] + s * (values[si + 1] - values[si])
    return out


def _frame(a: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Right-handed frame with columns (a, c x a, c) for unit a perpendicular to unit c."""
    return np.stack([a, np.cross(c, a), c], axis=-1)


def arm_ik(shoulder: np.ndarray, target: np.ndarray, pole: np.ndarray, rest_dir: np.ndarray):
    """Local rotations of the upper arm and the forearm (parent = chest frame) reaching `target`.

    The elbow lies in the plane of the target and `pole`; the elbow is a hinge about the upper
    arm's local z axis. Reach is capped at 97 % of the arm so the elbow never locks straight.
    """
    d = target - shoulder
    dist = np.clip(np.linalg.norm(d), abs(UPPER_ARM - FOREARM) + 1e-3, 0.97 * (UPPER_ARM + FOREARM))
    u = d / np.linalg.norm(d)
    v = pole - np.dot(pole, u) * u
    v /= np.linalg.norm(v)
    alpha = np.arccos((UPPER_ARM**2 + dist**2 - FOREARM**2) / (2 * UPPER_ARM * dist))
    d1 = np.cos(alpha) * u + np.sin(alpha) * v
    elbow = UPPER_ARM * d1
    d2 = (dist * u - elbow) / FOREARM
    n = np.cross(d1, d2)
    n /= np.linalg.norm(n)
    ez = np.array([0.0, 0.0, 1.0])
    R_upper = _frame(d1, n) @ _frame(rest_dir, ez).T
    a = rest_dir
    b = R_upper.T @ d2
    axis = np.cross(a, b)
    angle = np.arctan2(np.linalg.norm(axis), np.dot(a, b))
    R_fore = Rotation.from_rotvec(axis / max(np.linalg.norm(axis), 1e-12) * angle).as_matrix()
    return R_upper, R_fore


class Pose(NamedTuple):
    """Per-frame inputs of one clip, [T, ...]; wrist targets and poles in the pelvis frame."""

    left_wrist: np.ndarray
    right_wrist: np.ndarray
    left_pole: np.ndarray
    right_pole: np.ndarray
    trunk: np.ndarray  # [T, 3] Spine1 rotation as a rotation vector (Y-up file axes)
    knee_deg: np.ndarray  # [T] knee flexion
    root_shift: np.ndarray  # [T, 3] pelvis displacement besides the knee drop


def _guard(side: float) -> np.ndarray:
    return np.array([0.12 * side, 0.40, 0.24])


def _rest(side: float) -> np.ndarray:
    return np.array([0.23 * side, -0.10, 0.08])


def jab_cross(t: np.ndarray) -> Pose:
    lw, rw, yaw = [(0.0, _rest(1))], [(0.0, _rest(-1))], [(0.0, 0.0)]
    lw.append((0.7, _guard(1)))
    rw.append((0.7, _guard(-1)))
    yaw.append((0.7, -0.1))
    start = 1.0
    for _ in range(3):
        jab_out, jab_back = start + 0.25, start + 0.55
        cross_out, cross_back = start + 0.85, start + 1.2
        lw += [(start, _guard(1)), (jab_out, [0.12, 0.42, 0.70]), (jab_back, _guard(1))]
        yaw += [(start, -0.1), (jab_out, -0.25), (jab_back, -0.1), (cross_out - 0.2, 0.0), (cross_out, 0.35)]
        rw += [(jab_back + 0.1, _guard(-1)), (cross_out, [-0.02, 0.42, 0.72]), (cross_back, _guard(-1))]
        yaw += [(cross_back, -0.1)]
        start += 1.4
    lw += [(5.3, _guard(1)), (5.9, _rest(1))]
    rw += [(5.3, _guard(-1)), (5.9, _rest(-1))]
    yaw += [(5.3, -0.1), (5.9, 0.0)]
    T = len(t)
    bounce = 0.008 * np.sin(2 * np.pi * 1.6 * t) * min_jerk(t / 0.7) * min_jerk((6.0 - t) / 0.5)
    knee = 8.0 + 4.0 * min_jerk(t / 0.7) * min_jerk((6.0 - t) / 0.5)
    return Pose(
        keyframes(t, lw),
        keyframes(t, rw),
        np.tile([0.3, -1.0, -0.2], (T, 1)),
        np.tile([-0.3, -1.0, -0.2], (T, 1)),
        np.stack([np.zeros(T), _yaw(t, yaw), np.zeros(T)], 1),
        knee,
        np.stack([np.zeros(T), bounce, np.zeros(T)], 1),
    )


def _yaw(t: np.ndarray, keys: list[tuple[float, float]]) -> np.ndarray:
    return keyframes(t, sorted(keys, key=lambda k: k[0]))


def wave_two_arms(t: np.ndarray) -> Pose:
    T = len(t)
    side, up = np.array([0.62, 0.42, 0.10]), np.array([0.34, 0.80, 0.10])
    path = [(0.0, _rest(1)), (0.6, side), (1.2, up), (4.8, up), (5.4, side), (6.0, _rest(1))]
    lw = keyframes(t, path)  # out to the side, then overhead: the hand never passes the shoulder
    rw = lw * [-1, 1, 1]
    sway = 0.12 * np.sin(2 * np.pi * 1.5 * (t - 1.2)) * min_jerk((t - 1.2) / 0.4) * min_jerk((4.8 - t) / 0.4)
    lw[:, 0] += sway
    rw[:, 0] += sway
    overhead = min_jerk((t - 0.6) / 0.6) * min_jerk((5.4 - t) / 0.6)
    return Pose(
        lw,
        rw,
        np.tile([1.0, -0.6, -0.3], (T, 1)),
        np.tile([-1.0, -0.6, -0.3], (T, 1)),
        np.stack([np.zeros(T), 0.05 * np.sin(2 * np.pi * 1.5 * (t - 1.2)) * overhead, np.zeros(T)], 1),
        np.full(T, 3.0),
        np.zeros((T, 3)),
    )


def slow_reach(t: np.ndarray) -> Pose:
    rw = keyframes(
        t,
        [
            (0.5, _rest(-1)),
            (2.5, [-0.10, 0.55, 0.55]),
            (3.5, [-0.10, 0.55, 0.55]),
            (5.5, [0.18, 0.35, 0.50]),
            (6.0, [0.18, 0.35, 0.50]),
            (7.8, _rest(-1)),
        ],
    )
    lean = keyframes(t, [(0.5, 0.0), (2.5, 0.18), (3.5, 0.18), (5.5, 0.12), (6.0, 0.12), (7.8, 0.0)])[:, None]
    T = len(t)
    trunk = np.concatenate([lean, np.zeros((T, 1)), np.zeros((T, 1))], axis=1)  # lean forward: about +X
    return Pose(
        np.tile(_rest(1), (T, 1)),
        rw,
        np.tile([0.3, -1.0, -0.3], (T, 1)),
        np.tile([-0.3, -1.0, -0.3], (T, 1)),
        trunk,
        np.full(T, 3.0),
        np.zeros((T, 3)),
    )


class DemoClip(NamedTuple):
    name: str
    duration_s: float
    pose: Callable[[np.ndarray], Pose]
    description: str


DEMOS = (
    DemoClip("demo_jab_cross", 6.0, jab_cross, "synthetic boxing: guard, three jab-cross combinations"),
    DemoClip("demo_wave_two_arms", 6.0, wave_two_arms, "synthetic: both arms overhead, waving side to side"),
    DemoClip("demo_slow_reach", 8.0, slow_reach, "synthetic: slow right-hand reach forward-up, across, back"),
)


def demo_motion(clip: DemoClip) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations [T, J, 3, 3] and the root position [T, 3] (metres, Y-up) of a demo clip."""
    t = np.arange(int(round(clip.duration_s * FPS))) / FPS
    pose = clip.pose(t)
    T, J = len(t), len(NAMES)
    R = np.tile(np.eye(3), (T, J, 1, 1))
    chest = Rotation.from_rotvec(pose.trunk).as_matrix()
    R[:, IDX["Spine1"]] = chest
    # Knee flexion k, split between hip and ankle so the thigh and foot tilt by k/2 and the sole stays flat.
    k = np.radians(pose.knee_deg)
    R[:, IDX["LeftUpLeg"]] = R[:, IDX["RightUpLeg"]] = Rotation.from_euler("x", -k[:, None] / 2).as_matrix()
    R[:, IDX["LeftLeg"]] = R[:, IDX["RightLeg"]] = Rotation.from_euler("x", k[:, None]).as_matrix()
    R[:, IDX["LeftFoot"]] = R[:, IDX["RightFoot"]] = Rotation.from_euler("x", -k[:, None] / 2).as_matrix()
    drop = np.linalg.norm(OFFSETS[IDX["LeftLeg"]]) * 2 * (1 - np.cos(k / 2))
    for side, wrist, pole in (("Left", pose.left_wrist, pose.left_pole), ("Right", pose.right_wrist, pose.right_pole)):
        sign = 1.0 if side == "Left" else -1.0
        shoulder_local = OFFSETS[IDX[f"{side}Shoulder"]] + OFFSETS[IDX[f"{side}Arm"]]
        rest_dir = np.array([sign, 0.0, 0.0])
        for i in range(T):
            target = chest[i].T @ (wrist[i] - CHEST_ORIGIN)
            up, fore = arm_ik(shoulder_local, target, chest[i].T @ pole[i], rest_dir)
            R[i, IDX[f"{side}Arm"]] = up
            R[i, IDX[f"{side}ForeArm"]] = fore
    root = np.stack([np.zeros(T), STAND_HEIGHT - drop, np.zeros(T)], axis=1) + pose.root_shift
    return R, root


def write_demo_clip(clip: DemoClip, path: Path) -> Path:
    R, root = demo_motion(clip)
    channels = [ROOT_CHANNELS if p < 0 else ROT_CHANNELS for p in PARENTS]
    columns = [root / UNIT_M] + [rotation_channels(R[:, j], ROT_CHANNELS) for j in range(len(NAMES))]
    data = np.concatenate(columns, axis=1)
    tpose = np.zeros_like(data[:1])
    tpose[0, :3] = data[0, :3]  # CMU-style added T-pose row 0: same root position, zero rotations
    data = np.concatenate([tpose, data])
    end_sites = {IDX[n]: np.array(v) / UNIT_M for n, v in END_SITES.items()}
    return write_bvh(path, NAMES, PARENTS, OFFSETS / UNIT_M, channels, data, 1.0 / FPS, end_sites, decimals=6)


def demo_clips_dir() -> Path:
    """The folder of generated demo clips (written on first use; rewritten when VERSION changes)."""
    folder = cache_dir() / "demo-clips"
    stamp = folder / "VERSION"
    if (
        stamp.is_file()
        and stamp.read_text().strip() == VERSION
        and all((folder / f"{c.name}.bvh").is_file() for c in DEMOS)
    ):
        return folder
    folder.mkdir(parents=True, exist_ok=True)
    for clip in DEMOS:
        tmp = folder / f".{clip.name}.{os.getpid()}.tmp"
        write_demo_clip(clip, tmp)
        os.replace(tmp, folder / f"{clip.name}.bvh")
    tmp = folder / f".VERSION.{os.getpid()}.tmp"
    tmp.write_text(VERSION + "\n")
    os.replace(tmp, stamp)
    return folder


def demo_info(path: str | Path) -> DemoClip | None:
    """The DemoClip a file name belongs to (None if it is not a demo clip's name)."""
    return next((c for c in DEMOS if c.name == Path(path).stem), None)


def is_demo_clip(path: str | Path) -> bool:
    path = Path(path)
    if path.suffix != ".bvh" or path.stem not in {c.name for c in DEMOS}:
        return False
    try:
        return path.resolve().parent == (cache_dir() / "demo-clips").resolve()
    except OSError:
        return False
