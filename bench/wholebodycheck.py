"""The plan check for whole-body plans: an upper-body motion plus a pelvis translation, the legs
keeping both soles flat and fixed (bench.wholebody).

Independent of the solver that made the plan: re-sampled at 1 kHz, the legs solved by inverse
kinematics at every sample, free-flyer RNEA for every joint's torque (the legs' with the floor's
push at the sole corners split as the soles can carry it, bench.footforce) and for the floor
wrench, whose ZMP's signed distance to the soles' hull (bench.planzmp.hull_margin) is the margin.
Each ratio is max over joints (legs included) and samples of |value| / limit.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from bench.metrics import NO_SUPPORT_MARGIN_M  # the margin where the floor would have to pull
from bench.motion import Motion
from bench.plancheck import PlanCheck, sample_times
from bench.planzmp import hull_margin
from bench.wholebody import StandingBody, pelvis_spline, sample_pelvis


class WholeBodySamples(NamedTuple):
    times: np.ndarray  # [T]
    q: np.ndarray  # [T, n] every actuated joint (robot.joint_names order)
    qd: np.ndarray
    tau: np.ndarray  # [T, n] the legs' with the floor's corner forces
    zmp_xy: np.ndarray  # [T, 2] (NaN: no push)
    zmp_margin_m: np.ndarray  # [T] signed distance to the soles' hull (+ inside)
    normal_share: np.ndarray  # [T] floor's vertical force / weight
    foot_error: np.ndarray  # [T] leg inverse kinematics' foot pose error left


class WholeBodyCheck(NamedTuple):
    max_torque_ratio: float  # every actuated joint, legs included
    max_velocity_ratio: float
    max_position_violation_rad: float
    worst_torque_joint: str
    worst_torque_time_s: float
    worst_velocity_joint: str
    worst_position_joint: str
    legs_max_torque_ratio: float
    legs_max_velocity_ratio: float
    legs_max_position_violation_rad: float
    zmp_min_margin_m: float
    zmp_worst_time_s: float
    min_normal_share: float
    foot_error_max: float
    samples: int
    rate_hz: float

    def as_dict(self) -> dict[str, Any]:
        return {k: (v if isinstance(v, str) else float(v)) for k, v in self._asdict().items()}


def sample_whole_body(robot: Any, motion: Motion, pelvis, times: np.ndarray) -> WholeBodySamples:
    """The plan (upper-body `motion`, pelvis offsets BSpline `pelvis`) at `times`."""
    body = StandingBody(robot)
    wb = body.wb
    cols = [motion.joint_names.index(j) for j in robot.upper_joint_names]
    s = motion.sample(times)
    up = (s.q[:, cols], s.qd[:, cols], s.qdd[:, cols])
    pel = sample_pelvis(pelvis, times)
    legs = body.legs(*pel)
    Q, V, A = body.states(up, pel, legs)
    tau, wrench = body.inverse_dynamics(Q, V, A)
    tau_act = tau[:, 6:].copy()
    tau_act[:, wb.legs_v - 6] = body.leg_torques(tau, legs)
    zmp = body.zmp(wrench)
    share = wrench[:, 2] / body.weight
    margin = hull_margin(np.nan_to_num(zmp), body.hull)
    margin[~np.isfinite(zmp[:, 0])] = NO_SUPPORT_MARGIN_M
    return WholeBodySamples(times, Q[:, 7:], V[:, 6:], tau_act, zmp, margin, share, legs.foot_error)


def summarise(robot: Any, s: WholeBodySamples, rate_hz: float) -> WholeBodyCheck:
    lim = robot.full_limits
    names = robot.joint_names
    legs = np.array([names.index(j) for j in robot.leg_joint_names])
    over = np.maximum(s.q - lim.q_max, lim.q_min - s.q).clip(min=0.0)
    vel = np.abs(s.qd) / lim.qd_max
    trq = np.abs(s.tau) / lim.tau_max

    def worst(a):
        i, j = np.unravel_index(int(np.argmax(a)), a.shape)
        return float(a[i, j]), names[j], float(s.times[i])

    tr, tj, tt = worst(trq)
    vr, vj, _ = worst(vel)
    pv, pj, _ = worst(over)
    k = int(np.argmin(s.zmp_margin_m))
    return WholeBodyCheck(
        tr,
        vr,
        pv,
        tj,
        tt,
        vj,
        pj if pv > 0 else "",
        float(trq[:, legs].max()),
        float(vel[:, legs].max()),
        float(over[:, legs].max()),
        float(s.zmp_margin_m[k]),
        float(s.times[k]),
        float(s.normal_share.min()),
        float(s.foot_error.max()),
        len(s.times),
        float(rate_hz),
    )


def check_whole_body(
    robot: Any, motion: Motion, pelvis, rate_hz: float = 1000.0
) -> tuple[WholeBodyCheck, WholeBodySamples]:
    """The whole-body plan check at `rate_hz` over the motion's interval."""
    s = sample_whole_body(robot, motion, pelvis, sample_times(motion, rate_hz))
    return summarise(robot, s, rate_hz), s


def plan_check(robot: Any, motion: Motion, rate_hz: float = 1000.0) -> PlanCheck | None:
    """bench.plancheck.PlanCheck of a whole-body motion (every joint, legs included, the upper
    body's torques with the pelvis and legs moving), or None for an upper-body motion."""
    pelvis = pelvis_spline(motion)
    if pelvis is None:
        return None
    chk, s = check_whole_body(robot, motion, pelvis, rate_hz)
    lim = robot.full_limits
    vel = np.abs(s.qd) / lim.qd_max
    over = np.maximum(s.q - lim.q_max, lim.q_min - s.q).clip(min=0.0)
    tv = float(s.times[np.unravel_index(int(np.argmax(vel)), vel.shape)[0]])
    tp = (
        float(s.times[np.unravel_index(int(np.argmax(over)), over.shape)[0]])
        if chk.max_position_violation_rad > 0
        else float("nan")
    )
    return PlanCheck(
        chk.max_torque_ratio,
        chk.max_velocity_ratio,
        chk.max_position_violation_rad,
        chk.worst_torque_joint,
        chk.worst_torque_time_s,
        chk.worst_velocity_joint,
        tv,
        chk.worst_position_joint,
        tp,
        chk.samples,
        chk.rate_hz,
    )
