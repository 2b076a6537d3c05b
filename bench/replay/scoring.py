"""Scoring a replay: the CONTRACT `replay --json` metrics and the time series for logs and plots.

Windows (`score`): `fell` and self-collisions over the whole replay; ZMP and torque from the end
of the settling to the end; joint and hand tracking during the motion. Demanded torque is the
actuators' force law before any clamp; the ZMP is the centre of pressure of every robot-floor
contact; with no foot on the floor the margin is `bench.metrics.NO_SUPPORT_MARGIN_M`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import mujoco
import numpy as np

from bench import metrics as mt
from bench import replayscore as rs
from bench.replay.model import ReplayModel
from bench.replay.simulate import FALL_DROP_M, Trace


class ReplaySeries(NamedTuple):
    """Time series for logs and plots (1 kHz unless said)."""

    times: np.ndarray  # [T] s from the start of the replay (the motion starts at settle_s)
    joint_names: tuple[str, ...]
    q: np.ndarray  # [T, J] simulated upper-body joints
    q_ref: np.ndarray  # [T, J] the plan
    tau_demand: np.ndarray  # [T, J]
    tau_applied: np.ndarray  # [T, J]
    tau_limit: np.ndarray  # [J]
    zmp_xy: np.ndarray  # [T, 2]
    zmp_margin_m: np.ndarray  # [T]
    qpos: np.ndarray  # [T, nq] the whole MuJoCo state, for the 3-D log
    qvel: np.ndarray  # [T, nv]
    ctrl: np.ndarray  # [T, nu] the open-loop controls
    corners_xy: np.ndarray  # [T, F, C, 2]
    foot_contact: np.ndarray  # [T, F] bool
    settle_s: float
    motion_s: float
    plan_zmp_times: np.ndarray | None = None  # [P] s, the plan's rigid-body ZMP (bench.planzmp), 100 Hz
    plan_zmp_xy: np.ndarray | None = None  # [P, 2]
    plan_zmp_margin_m: np.ndarray | None = None  # [P]
    self_penetration_m: np.ndarray | None = None  # [T] deepest robot-robot penetration (>= 0; 0: none)
    fall_s: float | None = None  # s from the start of the replay: the fall's first sample (None: stood)
    fall_reason: str = ""
    stopped_after_fall: bool = False  # the simulation stopped soon after the fall (times end there)


def score(
    rm: ReplayModel,
    tr: Trace,
    settle_steps: int,
    motion_steps: int,
    hands_sim: np.ndarray | None = None,
    hands_plan: np.ndarray | None = None,
    max_drop_m: float = FALL_DROP_M,
    hand_rows: np.ndarray | None = None,
    planned_steps: int | None = None,
) -> tuple[dict[str, Any], ReplaySeries]:
    """The CONTRACT `replay --json` metrics (plus extras) from a trace.

    Windows: `fell` and self-collisions over the whole replay; ZMP and torque from the end of
    the settling (so the first touch-down is not scored) to the end; joint and hand tracking
    during the motion only. `hands_*` [S, H, 3] are hand positions sampled in the motion window,
    at trace rows `hand_rows` (scored up to a fall when given). `planned_steps`: the replay's
    length as planned, where the simulation stopped after a fall (default: the trace's).
    """
    T = len(tr.times)
    planned = T if planned_steps is None else int(planned_steps)
    after = slice(min(settle_steps, T - 1), T)
    during = slice(settle_steps, min(settle_steps + motion_steps + 1, T))
    q_sim = tr.qpos[:, rm.tracked_qadr]
    feet = tr.foot_found > 0
    z = mt.zmp_margins(
        tr.floor_force[after], tr.floor_torque[after], tr.floor_point[after], tr.corners[after, ..., :2], feet[after]
    )
    zmp = np.full((T, 2), np.nan)
    margin = np.full(T, np.nan)
    zmp[after], margin[after] = z.zmp_xy, rs.with_gaps(z.margin_m, rs.has_support(z.zmp_xy, feet[after]))
    torque = mt.torque_stats(tr.tau_demand[after], rm.tracked_limit)
    legs = mt.torque_stats(tr.tau_held_demand[after], rm.held_limit)
    non_foot = tr.floor_found - tr.foot_found.sum(axis=1)
    fall = mt.fall_check(tr.times, tr.qpos[:, rm.root_qadr + 2], non_foot, max_drop_m=max_drop_m)
    com_end = _end_com_margin(rm, tr)
    if not fall.fell and com_end < 0.0:  # tipping over at the end: a longer hold would see it fall
        fall = fall._replace(fell=True, first_fall_time_s=float(tr.times[-1]))
    self_contacts = tr.all_found - tr.floor_found
    hands = _hand_error(
        hands_sim, hands_plan, hand_rows if fall.fell else None, rs.fall_index(tr.times, True, fall.first_fall_time_s)
    )
    names = rm.layout.tracked_joints
    m = rm.model
    passive = bool(np.any(m.dof_damping[rm.tracked_dadr] > 0) or np.any(m.dof_frictionloss[rm.tracked_dadr] > 0))
    metrics: dict[str, Any] = {
        "fell": fall.fell,
        "min_zmp_margin_m": float(z.margin_m.min()),
        "zmp_outside_fraction": float(np.mean(z.margin_m < 0.0)),
        "max_torque_demand_ratio": torque.max_ratio,
        "torque_saturation_fraction": torque.saturation_fraction,
        "joint_rmse_rad": mt.joint_rmse(q_sim[during], tr.q_ref[during]),
        "hand_error_m": hands.rms_m,
        "self_collision_steps": int(np.count_nonzero(self_contacts > 0)),
        **_self_contact(rm, tr, rs.fall_index(tr.times, fall.fell, fall.first_fall_time_s)),
        "sim_time_s": float(T * rm.dt),
        "wall_time_s": tr.wall_time_s,
        # extras
        "hand_error_max_m": hands.max_m,
        "hand_error_is": "RMS over the motion's 1 kHz samples and both hands of |p_sim - p_plan|, pelvis frame",
        "pelvis_drop_m": fall.pelvis_drop_m,
        "end_com_margin_m": com_end,
        "fall_time_s": fall.first_fall_time_s,
        "non_foot_floor_contact": fall.non_foot_floor_contact,
        "median_zmp_margin_m": float(np.median(z.margin_m)),
        "max_torque_demand_ratio_per_joint": dict(zip(names, map(float, torque.max_ratio_per_joint), strict=True)),
        "torque_saturation_fraction_per_joint": dict(
            zip(names, map(float, torque.saturation_fraction_per_joint), strict=True)
        ),
        "leg_max_torque_demand_ratio": legs.max_ratio,
        "leg_torque_saturation_fraction": legs.saturation_fraction,
        **_descriptions(max_drop_m, passive),
        "rate_hz": 1.0 / rm.dt,
        "settle_s": settle_steps * rm.dt,  # rest -> start posture, then held (not scored but for falls)
        "motion_s": motion_steps * rm.dt,
        "hold_s": (planned - settle_steps - motion_steps) * rm.dt,
        "planned_sim_time_s": planned * rm.dt,
        "stopped_after_fall": planned > T,
        "no_support_margin_m": mt.NO_SUPPORT_MARGIN_M,
    }
    # support-aware margins, everything scored up to the fall, fall time and reason (bench.replayscore)
    metrics.update(rs.score_up_to_fall(rm, tr, settle_steps, motion_steps, z, fall, com_end, max_drop_m))
    return metrics, _series(rm, tr, q_sim, zmp, margin, feet, settle_steps, motion_steps, metrics)


def _series(
    rm: ReplayModel,
    tr: Trace,
    q_sim: np.ndarray,
    zmp: np.ndarray,
    margin: np.ndarray,
    feet: np.ndarray,
    settle_steps: int,
    motion_steps: int,
    metrics: dict[str, Any],
) -> ReplaySeries:
    """The time series of a scored trace (`metrics`: its figures, for the fall)."""
    return ReplaySeries(
        times=tr.times,
        joint_names=rm.layout.tracked_joints,
        q=q_sim,
        q_ref=tr.q_ref,
        tau_demand=tr.tau_demand,
        tau_applied=tr.tau_applied,
        tau_limit=rm.tracked_limit,
        zmp_xy=zmp,
        zmp_margin_m=margin,
        qpos=tr.qpos,
        qvel=tr.qvel,
        ctrl=tr.ctrl,
        corners_xy=tr.corners[..., :2],
        foot_contact=feet,
        settle_s=settle_steps * rm.dt,
        motion_s=motion_steps * rm.dt,
        self_penetration_m=None if tr.self_found is None else np.where(tr.self_found > 0, -tr.self_dist, 0.0).clip(0.0),
        fall_s=metrics["fall_replay_time_s"] if metrics["fell"] else None,
        fall_reason=metrics["fall_reason"],
        stopped_after_fall=metrics["stopped_after_fall"],
    )


def _hand_error(sim: np.ndarray | None, plan: np.ndarray | None, rows: np.ndarray | None, end: int) -> mt.HandError:
    """bench.metrics.hand_error of the samples at trace `rows` before row `end` (a fall's; NaN if
    none is left), of every sample if `rows` is None."""
    nan = mt.HandError(float("nan"), float("nan"))
    if sim is None:
        return nan
    if rows is not None:
        keep = np.asarray(rows) < end
        if not keep.any():
            return nan
        sim, plan = sim[keep], plan[keep]
    return mt.hand_error(sim, plan)


def _descriptions(max_drop_m: float, passive: bool) -> dict[str, str]:
    """What the fall, torque-demand and self-collision figures mean (in the replay's output)."""
    return {
        "fell_is": (
            f"the pelvis drops more than {max_drop_m:g} m, a body other than a foot touches the floor, or "
            "the replay ends with the centre of mass outside the support polygon (tipping over)"
        ),
        "torque_demand_is": (
            "sum of the joint's position (kp), velocity (kv) and feed-forward (plan RNEA) actuators before "
            "MuJoCo's clamp at the effort limit; upper-body joints; "
            + ("passive joint damping/friction kept in the model" if passive else "no passive joint damping/friction")
        ),
        "self_collision_is": (
            "1 kHz steps with any contact between two robot bodies; MuJoCo excludes bodies welded "
            "together, one joint apart, or touching at the standing posture, and the robot TOML's "
            "[mujoco] exclude_unreachable / exclude_held pairs (robots/README.md)"
        ),
    }


def _self_contact(rm: ReplayModel, tr: Trace, end: int) -> dict[str, Any]:
    """Robot-robot contact figures (bench.selfcollision.replay_self_contact) of a trace's samples
    before `end` (bench.replayscore.fall_index): scored up to a fall, as every other figure, so a
    robot lying on the floor with an arm under its torso adds nothing."""
    from bench.selfcollision import replay_self_contact

    if tr.self_found is None:
        return {}
    return replay_self_contact(rm.model, tr.qpos[:end], tr.self_found[:end], tr.self_dist[:end], rm.layout.floor_geom)


def _end_com_margin(rm: ReplayModel, tr: Trace) -> float:
    """Signed distance of the robot's centre of mass (floor projection) at the last sample to the
    support polygon of the feet then on the floor (no foot: NO_SUPPORT_MARGIN_M)."""
    d = mujoco.MjData(rm.model)
    d.qpos[:] = tr.qpos[-1]
    mujoco.mj_kinematics(rm.model, d)
    mujoco.mj_comPos(rm.model, d)
    com = d.subtree_com[rm.root_id, :2]
    feet = tr.foot_found[-1] > 0
    corners = tr.corners[-1, ..., :2].reshape(1, -1, 2)
    active = np.repeat(feet, tr.corners.shape[2])[None]
    return float(mt.signed_distance_batch(com[None], corners, active)[0])


def floor_wrench(
    model: mujoco.MjModel, data: mujoco.MjData, floor_geom: str = "floor"
) -> tuple[np.ndarray, np.ndarray]:
    """Net force and moment about the world origin that the floor exerts on the robot, summed
    over `data.contact` with `mj_contactForce` (the per-contact route; the replay's contact
    sensor is the same sum done in C)."""
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, floor_geom)
    force, torque = np.zeros(3), np.zeros(3)
    f6 = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        if floor not in (c.geom1, c.geom2) or c.efc_address < 0:
            continue
        mujoco.mj_contactForce(model, data, i, f6)
        frame = c.frame.reshape(3, 3)  # rows: normal, tangents (world)
        f = frame.T @ f6[:3]  # force of geom1 on geom2, world
        t = frame.T @ f6[3:]
        if c.geom2 == floor:  # we want the floor on the robot
            f, t = -f, -t
        force += f
        torque += t + np.cross(c.pos, f)
    return force, torque
