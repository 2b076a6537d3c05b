"""The field's imitation metrics (bench.fieldmetrics) on a plan and on its replay.

- Plan (`plan_imitation`, into `fidelity`): the robot's keypoints (head, hands: the problem's
  `keypoint_frames`) at the motion's frame times against the scaled human keypoints P_c, both in
  the pelvis frame of the fixed-base upper-body model. The pelvis is that frame's origin and the
  root, so `mpjpe_l_mm` equals `mpjpe_g_mm` on a plan; `vel_dist` and `accel_dist` are per
  reference frame (the clip's frame rate, `imitation_fps`), on the time-normalised axis. With three
  keypoints the Procrustes figure measures the shape of the head-hands triangle only.
  Normalised jerk of the plan (its keypoints at as many uniform samples over the motion's
  duration as the clip has frames) and of the human (P_c at the clip's rate): dimensionless, so
  a re-timed plan compares with its human directly.
- Replay (`replay_imitation`): simulated against planned keypoints in the world (the planned
  pelvis where the robot stands; the simulated one where MuJoCo put it), pelvis first (the root),
  at the replay's hand-error rate, up to the fall; success at 0.5 m (ProtoMotions).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from bench import fieldmetrics as fm
from bench import metrics as mt
from bench.ik import Keypoints

KEYS = ("head", "right_hand", "left_hand")


def plan_imitation(problem: Any, motion: Any) -> dict[str, float]:
    """`fidelity` fields of a plan against the problem's human reference keypoints."""
    kp = Keypoints(problem.model, problem.keypoint_frames)
    P = kp.trajectory(motion.sample(np.asarray(motion.frame_times, float)).q)
    im = fm.imitation(P, problem.keypoints_ref)
    n = problem.n_frames
    out = dict(im._asdict())
    out["imitation_fps"] = float(problem.fps) if n > 1 else float("nan")
    if n >= 4 and motion.duration_s > 0:
        t = np.linspace(motion.t_start, motion.t_end, n)
        out["jerk_plan"] = fm.normalised_jerk(kp.trajectory(motion.sample(t).q), float(t[1] - t[0]))
    else:
        out["jerk_plan"] = float("nan")
    out["jerk_human"] = fm.normalised_jerk(problem.keypoints_ref, 1.0 / problem.fps) if n >= 4 else float("nan")
    return out


def _rotations(wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = (np.asarray(wxyz, dtype=float) / np.linalg.norm(wxyz, axis=1, keepdims=True)).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def world_keypoints(local: np.ndarray, pelvis_qpos: np.ndarray) -> np.ndarray:
    """[T, 1 + K, 3]: the pelvis, then keypoints `local` [T, K, 3] (pelvis frame) placed by the
    pelvis pose `pelvis_qpos` [T, 7] (MuJoCo free joint: position, quaternion wxyz)."""
    pose = np.asarray(pelvis_qpos, dtype=float)
    pos = pose[:, :3]
    world = np.einsum("tij,tkj->tki", _rotations(pose[:, 3:7]), np.asarray(local, dtype=float)) + pos[:, None]
    return np.concatenate([pos[:, None], world], axis=1)


def replay_imitation(
    robot: Any, rm: Any, qpos: np.ndarray, q_ref: np.ndarray, rows: np.ndarray, metrics: dict[str, Any]
) -> dict[str, Any]:
    """Imitation figures of a replay at `rows` (samples of the motion window), up to its fall:
    mpjpe_* / vel_dist / accel_dist of the simulated keypoints against the planned ones,
    `success`, the hand error (replacing the one over the whole motion), the simulated jerk."""
    fall_t = metrics.get("fall_replay_time_s")
    fell = bool(metrics.get("fell"))
    dt = float(rm.dt)
    if fell and fall_t is not None:
        rows = rows[rows * dt < fall_t]
    kp = Keypoints(robot.upper_model, [robot.keypoint_frames[k] for k in KEYS])
    root = slice(rm.root_qadr, rm.root_qadr + 7)
    standing = np.asarray(robot.mj.standing_qpos, dtype=float)[root]
    out: dict[str, Any] = {"success": False}
    if len(rows) < 3:
        nan = float("nan")
        out.update(mpjpe_g_mm=nan, mpjpe_l_mm=nan, mpjpe_pa_mm=nan, vel_dist=nan, accel_dist=nan)
        return out
    local_sim = kp.trajectory(qpos[rows][:, rm.tracked_qadr])
    local_plan = kp.trajectory(q_ref[rows])
    sim = world_keypoints(local_sim, qpos[rows][:, root])
    plan = world_keypoints(local_plan, np.tile(standing, (len(rows), 1)))
    out.update(fm.imitation(sim, plan, root=0)._asdict())
    err = fm.per_frame_error(sim, plan)
    out["success"] = fm.success(fell, err)
    out["tracking_error_max_m"] = float(err.max())
    step = float(rows[1] - rows[0]) * dt
    out["imitation_rate_hz"] = 1.0 / step
    out["jerk_sim"] = fm.normalised_jerk(sim[:, 1:], step)
    hands = mt.hand_error(local_sim[:, 1:3], local_plan[:, 1:3])  # pelvis frame, as bench.replay's
    out["hand_error_m"], out["hand_error_max_m"] = hands.rms_m, hands.max_m
    out["success_is"] = (
        f"no fall and the mean over pelvis, head and hands of |p_sim - p_plan| (world) below "
        f"{fm.SUCCESS_DISTANCE_M:g} m at every sample of the motion (ProtoMotions)"
    )
    return out
