"""Replay figures that tell the truth: support-aware ZMP margins, scoring up to a fall, why it fell.

Called by the replay's scoring (`bench.replay.score`) on its trace; every function here is pure
numpy on the recorded arrays so that each can be checked on a hand-made trace.

- A sample has support when a foot touches the floor and the floor pushes (the centre of pressure
  exists). Samples without support have no ZMP margin: they are counted (`no_support_fraction`,
  `support_lost`) and left out of every margin figure, never averaged as the -1 m sentinel of
  `bench.metrics.NO_SUPPORT_MARGIN_M`; in the time series they are NaN (gaps in the plots).
- A replay that fell is scored up to its fall: ZMP, torque, tracking, self-collision and foot
  figures use the samples before the fall only (the fall itself is the result).
- `fall_time_s` counts from the start of the motion (negative: the robot fell while settling);
  `fall_reason` says why in one word (`FALL_REASONS`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from bench import fieldmetrics as fm
from bench import metrics as mt

TILT_RAD = np.deg2rad(5.0)  # a pelvis tilted less than this at the fall did not tip
FALL_REASONS = (
    "tipped_forward",  # the pelvis leans towards the robot's heading at the start
    "tipped_back",
    "tipped_side",
    "lost_support",  # upright, but no foot on the floor when the fall was seen
    "collapsed",  # the pelvis dropped without tipping
    "body_contact",  # a body other than a foot touched the floor, upright
    "com_outside",  # the replay ended with the centre of mass outside the soles
)


CONTRACT_ORDER = (  # `replay --json` (CONTRACT.md): these first, in this order, where present
    "controller",
    "fell",
    "fall_time_s",
    "min_zmp_margin_m",
    "no_support_fraction",
    "zmp_outside_fraction",
    "max_torque_demand_ratio",
    "torque_saturation_fraction",
    "joint_rmse_rad",
    "hand_error_m",
    "self_collision_steps",
    "self_penetration_max_m",
    "success",
    "sim_time_s",
    "wall_time_s",
)


def contract_first(metrics: dict[str, Any]) -> dict[str, Any]:
    """The replay metrics with the CONTRACT fields first, in CONTRACT order, then the rest."""
    head = {k: metrics[k] for k in CONTRACT_ORDER if k in metrics}
    return head | {k: v for k, v in metrics.items() if k not in head}


def has_support(zmp_xy: np.ndarray, feet_in_contact: np.ndarray) -> np.ndarray:
    """[T] bool: some foot touches the floor and the centre of pressure exists."""
    zmp = np.asarray(zmp_xy, dtype=float)
    return np.asarray(feet_in_contact, dtype=bool).any(axis=1) & np.all(np.isfinite(zmp), axis=1)


def with_gaps(margin_m: np.ndarray, support: np.ndarray) -> np.ndarray:
    """The margin series with NaN where there is no support (drawn as gaps, never as -1 m)."""
    return np.where(np.asarray(support, dtype=bool), np.asarray(margin_m, dtype=float), np.nan)


class SupportStats(NamedTuple):
    min_margin_m: float  # worst margin over samples with support (NaN if none has)
    median_margin_m: float
    outside_fraction: float  # share of the samples with support whose ZMP is outside
    no_support_fraction: float  # share of all samples without support
    support_lost: bool  # some sample had no support


def support_stats(margin_m: np.ndarray, support: np.ndarray) -> SupportStats:
    m = np.asarray(margin_m, dtype=float)
    s = np.asarray(support, dtype=bool)
    nan = float("nan")
    if not len(m):
        return SupportStats(nan, nan, nan, nan, False)
    kept = m[s]
    return SupportStats(
        float(kept.min()) if kept.size else nan,
        float(np.median(kept)) if kept.size else nan,
        float(np.mean(kept < 0.0)) if kept.size else nan,
        float(np.mean(~s)),
        bool((~s).any()),
    )


def fall_index(times: np.ndarray, fell: bool, fall_time_s: float | None) -> int:
    """One past the last scored sample: the fall's sample when the robot fell, else all."""
    T = len(times)
    if not fell or fall_time_s is None:
        return T
    return int(np.clip(np.searchsorted(times, fall_time_s), 1, T))


def fall_reason(
    pelvis_quat_wxyz: np.ndarray,
    start: int,
    at: int,
    feet_in_contact: np.ndarray,
    non_foot_contacts: np.ndarray,
    pelvis_drop_m: float,
    max_drop_m: float,
    end_com_outside: bool = False,
) -> str:
    """Why a replay fell, from the pelvis orientation at the fall (`at`) seen in the robot's
    heading frame at the start of the scored window (`start`): tipped towards its heading,
    away from it, or sideways (a fallen robot often has its feet in the air: the tilt says
    more); upright: no foot on the floor, a body touching the floor, a drop."""
    R0 = _rotation(pelvis_quat_wxyz[start])
    Rf = _rotation(pelvis_quat_wxyz[min(at, len(pelvis_quat_wxyz) - 1)])
    heading = np.array([R0[0, 0], R0[1, 0], 0.0])
    heading /= max(np.linalg.norm(heading), 1e-12)
    lateral = np.cross([0.0, 0.0, 1.0], heading)
    up = Rf[:, 2]
    k = min(at, len(feet_in_contact) - 1)
    if np.arccos(np.clip(up[2], -1.0, 1.0)) > TILT_RAD:
        forward, side = float(up @ heading), float(up @ lateral)
        if abs(forward) >= abs(side):
            return "tipped_forward" if forward > 0 else "tipped_back"
        return "tipped_side"
    if not np.asarray(feet_in_contact[k], dtype=bool).any():
        return "lost_support"
    if np.asarray(non_foot_contacts)[k] > 0:
        return "body_contact"
    if pelvis_drop_m > max_drop_m:
        return "collapsed"
    return "com_outside" if end_com_outside else "collapsed"


def _rotation(wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(wxyz, dtype=float) / np.linalg.norm(wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _torque(demand: np.ndarray, limit: np.ndarray) -> mt.TorqueStats:
    """bench.metrics.torque_stats, NaN for an empty window (nothing was scored, not 0)."""
    if len(demand):
        return mt.torque_stats(demand, limit)
    nan = np.full(len(limit), np.nan)
    return mt.TorqueStats(float("nan"), float("nan"), nan, nan)


def score_up_to_fall(
    rm: Any,
    tr: Any,
    settle_steps: int,
    motion_steps: int,
    zmp_margin: mt.ZmpTrace,
    fall: mt.FallCheck,
    end_com_margin_m: float,
    max_drop_m: float,
) -> dict[str, Any]:
    """The replay figures that depend on support and on the fall, replacing the raw ones.

    `zmp_margin` covers the samples from the end of the settling (`settle_steps`) to the end, as
    `bench.replay.score` computes it; `fall` is its fall check (the end-of-replay tipping included).
    """
    T = len(tr.times)
    dt = float(rm.dt)
    a = min(settle_steps, T - 1)
    end = fall_index(tr.times, fall.fell, fall.first_fall_time_s)
    scored = slice(a, max(end, a))  # empty when the robot fell while settling
    feet = tr.foot_found > 0
    support = has_support(zmp_margin.zmp_xy, feet[a:])[: scored.stop - a]
    zs = support_stats(zmp_margin.margin_m[: scored.stop - a], support)
    torque = _torque(tr.tau_demand[scored], rm.tracked_limit)
    legs = _torque(tr.tau_held_demand[scored], rm.held_limit)
    during = slice(settle_steps, min(settle_steps + motion_steps + 1, T, end))
    q_sim = tr.qpos[:, rm.tracked_qadr]
    self_contacts = (tr.all_found - tr.floor_found)[:end]
    foot = fm.foot_contact(tr.corners[scored], feet[scored], dt)
    names = rm.layout.tracked_joints
    out: dict[str, Any] = {
        "min_zmp_margin_m": zs.min_margin_m,
        "median_zmp_margin_m": zs.median_margin_m,
        "zmp_outside_fraction": zs.outside_fraction,
        "no_support_fraction": zs.no_support_fraction,
        "support_lost": zs.support_lost,
        "max_torque_demand_ratio": torque.max_ratio,
        "torque_saturation_fraction": torque.saturation_fraction,
        "max_torque_demand_ratio_per_joint": dict(zip(names, map(float, torque.max_ratio_per_joint), strict=True)),
        "torque_saturation_fraction_per_joint": dict(
            zip(names, map(float, torque.saturation_fraction_per_joint), strict=True)
        ),
        "leg_max_torque_demand_ratio": legs.max_ratio,
        "leg_torque_saturation_fraction": legs.saturation_fraction,
        "joint_rmse_rad": mt.joint_rmse(q_sim[during], tr.q_ref[during]) if during.stop > during.start else np.nan,
        "self_collision_steps": int(np.count_nonzero(self_contacts > 0)),
        "foot_sliding_m": foot.sliding_m,
        "foot_slip_speed_max_m_s": foot.max_slip_speed_m_s,
        "foot_penetration_max_m": foot.penetration_max_m,
        "scored_until_s": float(tr.times[end - 1]) - settle_steps * dt if end > 0 else float("nan"),
        "fall_time_s": None,
        "fall_replay_time_s": fall.first_fall_time_s,
        "fall_reason": "",
        "support_is": (
            "a sample has support when a foot touches the floor and the floor pushes; margins are over "
            "the samples with support only, from the end of the settling to the end or the fall"
        ),
        "scored_is": "a replay that fell is scored up to its fall (the fall itself is the result)",
    }
    if fall.fell and fall.first_fall_time_s is not None:
        out["fall_time_s"] = float(fall.first_fall_time_s) - settle_steps * dt
        nonfoot = tr.floor_found - tr.foot_found.sum(axis=1)
        quat = tr.qpos[:, rm.root_qadr + 3 : rm.root_qadr + 7]
        out["fall_reason"] = fall_reason(
            quat, a, end - 1, feet, nonfoot, fall.pelvis_drop_m, max_drop_m, end_com_margin_m < 0.0
        )
    return out
