"""The plan check: does a motion respect the robot's limits, and how close is it to the reference?

Independent of every solver: the motion is re-sampled at 1 kHz, torques come from pinocchio's
RNEA on the fixed-base upper-body model (tau = M(q) qdd + C(q, qd) qd + g(q), the pelvis held
still and upright), and each figure is max over joints and samples of |value| / limit.
Self-collision (when the robot's collision model is given, bench.selfcollision): the least signed
distance over the samples and the pairs (negative = penetration), where and when, and the share
of samples with a penetration.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from bench.checkgrid import check_grid
from bench.errors import BadInput
from bench.ik import Keypoints
from bench.limits import MAX_CHECK_RATE_HZ, MIN_CHECK_RATE_HZ
from bench.motion import Motion
from bench.problem import Limits, Problem
from bench.rnea import torques
from bench.selfcollision import SelfCollision


class PlanCheck(NamedTuple):
    max_torque_ratio: float  # max |tau| / tau_max
    max_velocity_ratio: float  # max |qd| / qd_max
    max_position_violation_rad: float  # max distance outside [q_min, q_max], 0 if inside
    worst_torque_joint: str
    worst_torque_time_s: float
    worst_velocity_joint: str
    worst_velocity_time_s: float
    worst_position_joint: str
    worst_position_time_s: float
    samples: int
    rate_hz: float
    min_self_distance_m: float = float("nan")  # signed, m (nan: no collision model given)
    min_self_distance_pair: str = ""  # "bodyA|bodyB"
    min_self_distance_time_s: float = float("nan")
    self_collision_fraction: float = float("nan")  # share of samples with a pair closer than 0

    def limits_dict(self) -> dict[str, float]:
        """The three CONTRACT `plan` fields."""
        return {
            "max_torque_ratio": self.max_torque_ratio,
            "max_velocity_ratio": self.max_velocity_ratio,
            "max_position_violation_rad": self.max_position_violation_rad,
        }


class Fidelity(NamedTuple):
    joint_rmse_rad: float  # RMS over frames and joints of q(t_n) - q_c[n]
    keypoint_rmse_m: float  # RMS over frames and keypoints of |P(q(t_n)) - P_c[n]|


def sample_times(motion: Motion, rate_hz: float = 1000.0) -> np.ndarray:
    """The check's grid; its rate never below 1 kHz (a coarser grid misses peaks between samples)."""
    if not MIN_CHECK_RATE_HZ <= rate_hz <= MAX_CHECK_RATE_HZ:
        low, high = MIN_CHECK_RATE_HZ, MAX_CHECK_RATE_HZ
        raise BadInput(f"the plan check's rate {rate_hz:g} Hz is outside [{low:g}, {high:g}]")
    return check_grid(motion.t_start, motion.t_end, rate_hz)


def check_plan(
    model: pin.Model, limits: Limits, motion: Motion, rate_hz: float = 1000.0, collision: SelfCollision | None = None
) -> PlanCheck:
    """Sample `motion` at `rate_hz` and compare position, velocity and RNEA torque with `limits`;
    with `collision` (bench.selfcollision.for_robot) also the self-collision distances."""
    names = tuple(model.names[1:])
    if tuple(motion.joint_names) != names:
        raise ValueError(f"motion joints {motion.joint_names} are not the model's {names}")
    t = sample_times(motion, rate_hz)
    s = motion.sample(t)
    tau = torques(model, s.q, s.qd, s.qdd)
    over = np.maximum(s.q - limits.q_max, limits.q_min - s.q).clip(min=0.0)
    vel = np.abs(s.qd) / limits.qd_max
    trq = np.abs(tau) / limits.tau_max

    def worst(a: np.ndarray) -> tuple[float, str, float]:
        i, j = np.unravel_index(int(np.argmax(a)), a.shape)
        return float(a[i, j]), names[j], float(t[i])

    tr, tj, tt = worst(trq)
    vr, vj, vt = worst(vel)
    pv, pj, pt = worst(over)
    if pv == 0.0:
        pj, pt = "", float("nan")
    out = PlanCheck(tr, vr, pv, tj, tt, vj, vt, pj, pt, len(t), float(rate_hz))
    if collision is None:
        return out
    sc = collision.check(s.q)
    return out._replace(
        min_self_distance_m=sc.min_distance_m,
        min_self_distance_pair=sc.pair,
        min_self_distance_time_s=float(t[sc.time_index]) if sc.time_index >= 0 else float("nan"),
        self_collision_fraction=sc.colliding_fraction,
    )


def fidelity(problem: Problem, motion: Motion) -> Fidelity:
    """q(frame_times[n]) vs q_c[n] and P(q(frame_times[n])) vs P_c[n]: the time-normalised axis."""
    ft = np.asarray(motion.frame_times, float)
    if len(ft) != problem.n_frames:
        raise ValueError(f"motion has {len(ft)} frame times, the problem {problem.n_frames} frames")
    q = motion.sample(ft).q
    joint = float(np.sqrt(np.mean((q - problem.q_ref) ** 2)))
    P = Keypoints(problem.model, problem.keypoint_frames).trajectory(q)
    err = np.linalg.norm(P - problem.keypoints_ref, axis=-1)
    return Fidelity(joint, float(np.sqrt(np.mean(err**2))))
