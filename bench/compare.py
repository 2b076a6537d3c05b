"""Comparison tables: per method (or robot, clip, controller) the medians and worst cases of the metrics.

Worst means max for ratios, errors, stretch and solve time, min for margins and distances. Statistics
are over the runs that have the value (a failed run has none); counts are over all runs; a rate is
the share of the runs that have the flag. The markdown has three tables (plans, imitation, replay),
each with a legend under it saying what every column is and its unit. Columns whose field no run has
(e.g. self-collision before bench.selfcollision fills it) are left out of the markdown.

No aggregate contains the replay's no-support sentinel (`bench.metrics.NO_SUPPORT_MARGIN_M`): the
replay scores margins over samples with support only (bench.replayscore), and a value equal to the
sentinel in an older row is dropped here as "no value".
"""

from __future__ import annotations

import json
import math
from collections import Counter
from typing import Any, NamedTuple

import pandas as pd

from bench.metrics import NO_SUPPORT_MARGIN_M


class Metric(NamedTuple):
    key: str  # stem of the output columns
    column: str  # column of runs.parquet
    title: str  # markdown header
    worst: str  # "max" | "min"
    scale: float = 1.0  # markdown display scale
    rate: bool = False  # a fraction (mean of a bool) rather than median/worst
    table: str = "plan"  # "plan" | "imitation" | "replay"
    legend: str = ""  # what the column is, with its unit
    optional: bool = False  # shown in the markdown only when some run has it
    sentinel: bool = False  # drop values equal to NO_SUPPORT_MARGIN_M


METRICS = (
    Metric("torque_ratio", "plan_max_torque_ratio", "torque ratio", "max", legend="max |tau| / tau_max (1 kHz RNEA)"),
    Metric("velocity_ratio", "plan_max_velocity_ratio", "velocity ratio", "max", legend="max |qd| / qd_max"),
    Metric(
        "position_violation_rad",
        "plan_max_position_violation_rad",
        "position viol. mrad",
        "max",
        1000.0,
        legend="max distance outside the joint range, mrad",
    ),
    Metric(
        "within_limits",
        "plan_within_limits",
        "within limits",
        "min",
        rate=True,
        legend="share of plans with velocity and torque ratios <= 1.005 and position violation <= 1e-6 rad",
    ),
    Metric(
        "plan_self_distance_m",
        "plan_min_self_distance_m",
        "self distance mm",
        "min",
        1000.0,
        optional=True,
        legend="least distance between two robot bodies over the plan, mm (< 0: penetration)",
    ),
    Metric(
        "plan_self_collision_fraction",
        "plan_self_collision_fraction",
        "self-collision share",
        "max",
        optional=True,
        legend="share of the plan's samples with two robot bodies in contact",
    ),
    Metric("time_stretch", "time_stretch", "time stretch", "max", legend="motion / clip duration"),
    Metric("solve_time_s", "solve_time_s", "solve time s", "max", legend="the method's wall time, s"),
    Metric(
        "mpjpe_g_mm",
        "fidelity_mpjpe_g_mm",
        "MPJPE-G mm",
        "max",
        table="imitation",
        legend="plan vs scaled human keypoints (head, hands; pelvis frame), mean distance, mm (SMPLSim mpjpe_g)",
    ),
    Metric(
        "mpjpe_l_mm",
        "fidelity_mpjpe_l_mm",
        "MPJPE-L mm",
        "max",
        table="imitation",
        legend="root-relative (= MPJPE-G on a fixed-base plan, the pelvis is the root), mm",
    ),
    Metric(
        "mpjpe_pa_mm",
        "fidelity_mpjpe_pa_mm",
        "MPJPE-PA mm",
        "max",
        table="imitation",
        legend="after a per-frame similarity Procrustes, mm",
    ),
    Metric(
        "vel_dist",
        "fidelity_vel_dist",
        "vel dist",
        "max",
        table="imitation",
        legend="mean |first-difference error|, mm per clip frame",
    ),
    Metric(
        "accel_dist",
        "fidelity_accel_dist",
        "accel dist",
        "max",
        table="imitation",
        legend="mean |second-difference error|, mm per clip frame^2",
    ),
    Metric(
        "jerk_plan",
        "fidelity_jerk_plan",
        "jerk plan",
        "max",
        table="imitation",
        legend="normalised (dimensionless) jerk of the plan's keypoints",
    ),
    Metric(
        "jerk_human",
        "fidelity_jerk_human",
        "jerk human",
        "max",
        table="imitation",
        legend="the same for the human reference keypoints (what the plan started from)",
    ),
    Metric(
        "joint_rmse_rad",
        "fidelity_joint_rmse_rad",
        "joint RMSE rad",
        "max",
        table="imitation",
        legend="RMS of q - q_c over frames and joints, rad",
    ),
    Metric(
        "keypoint_rmse_m",
        "fidelity_keypoint_rmse_m",
        "keypoint RMSE m",
        "max",
        table="imitation",
        legend="RMS keypoint distance, m",
    ),
    Metric("fall_rate", "sim_fell", "fall rate", "max", rate=True, table="replay", legend="share of replays that fell"),
    Metric(
        "success_rate",
        "sim_success",
        "success",
        "min",
        rate=True,
        table="replay",
        legend="share with no fall and mean keypoint error < 0.5 m throughout (ProtoMotions)",
    ),
    Metric(
        "fall_time_s",
        "sim_fall_time_s",
        "fall time s",
        "min",
        table="replay",
        legend="when the fallen ones fell, s from the start of the motion (< 0: while settling)",
    ),
    Metric(
        "zmp_margin_m",
        "sim_min_zmp_margin_m",
        "ZMP margin mm",
        "min",
        1000.0,
        table="replay",
        sentinel=True,
        legend="worst signed ZMP margin over samples with support, up to a fall, mm (+ inside)",
    ),
    Metric(
        "no_support_fraction",
        "sim_no_support_fraction",
        "no support",
        "max",
        table="replay",
        legend="share of samples with no foot pushing on the floor",
    ),
    Metric(
        "plan_zmp_margin_m",
        "sim_plan_zmp_min_margin_m",
        "plan ZMP margin mm",
        "min",
        1000.0,
        table="replay",
        legend="the plan's rigid-body ZMP margin, legs still (or balanced), mm",
    ),
    Metric(
        "torque_saturation",
        "sim_torque_saturation_fraction",
        "torque saturation",
        "max",
        table="replay",
        legend="share of samples with a joint's demanded torque over its limit",
    ),
    Metric(
        "tracking_rmse_rad",
        "sim_joint_rmse_rad",
        "tracking RMSE rad",
        "max",
        table="replay",
        legend="simulated vs planned joints, rad",
    ),
    Metric(
        "sim_mpjpe_g_mm",
        "sim_mpjpe_g_mm",
        "sim MPJPE-G mm",
        "max",
        table="replay",
        legend="simulated vs planned pelvis, head, hands (world), mm",
    ),
    Metric(
        "sim_mpjpe_pa_mm",
        "sim_mpjpe_pa_mm",
        "sim MPJPE-PA mm",
        "max",
        table="replay",
        legend="the same after Procrustes, mm",
    ),
    Metric(
        "foot_sliding_m",
        "sim_foot_sliding_m",
        "foot sliding mm",
        "max",
        1000.0,
        table="replay",
        legend="horizontal path of the soles while in contact, mm",
    ),
    Metric(
        "sim_self_collision_steps",
        "sim_self_collision_steps",
        "self-contact steps",
        "max",
        table="replay",
        legend="1 kHz steps with two robot bodies in contact",
    ),
    Metric(
        "sim_self_penetration_m",
        "sim_self_penetration_max_m",
        "self penetration mm",
        "max",
        1000.0,
        table="replay",
        optional=True,
        legend="deepest contact between two robot bodies, mm",
    ),
)
STATUSES = ("ok", "not_converged", "infeasible", "failed")
GROUPINGS = ("method", "robot", "clip", "controller")
TABLES = (
    ("plan", "Plans (1 kHz plan check)"),
    ("imitation", "Imitation of the human (plan vs reference, the field's metrics)"),
    ("replay", "Replay (MuJoCo, scored up to a fall)"),
)


def compare_table(df: pd.DataFrame, by: str = "method") -> list[dict[str, Any]]:
    """One dict per group: `by` value, `runs`, the status counts, `<metric>_median` and
    `<metric>_worst` (or the rate `<metric>`), and `fall_reasons` ("reason count, ...")."""
    if by not in GROUPINGS:
        raise ValueError(f"by must be one of {', '.join(GROUPINGS)}, not {by!r}")
    groups = []
    for name in group_order(df, by):
        part = df[df[by].astype(str) == name]
        row: dict[str, Any] = {by: name, "runs": int(len(part))}
        status = part["status"].astype(str)
        for s in STATUSES:
            row[s] = int((status == s).sum())
        for m in METRICS:
            values = _values(part, m.column, m.sentinel)
            if m.rate:
                row[m.key] = float(values.mean()) if len(values) else math.nan
                continue
            row[f"{m.key}_median"] = float(values.median()) if len(values) else math.nan
            worst = values.max() if m.worst == "max" else values.min()
            row[f"{m.key}_worst"] = float(worst) if len(values) else math.nan
        row["fall_reasons"] = _reasons(part)
        groups.append(row)
    return groups


def group_order(df: pd.DataFrame, by: str) -> list[str]:
    """Groups in order of first appearance (the table follows the suite: clips, robots, methods)."""
    if by not in df.columns:
        return []
    return list(dict.fromkeys(str(v) for v in df[by].dropna()))


def _values(part: pd.DataFrame, column: str, sentinel: bool = False) -> pd.Series:
    if column not in part.columns:
        return pd.Series([], dtype=float)
    col = part[column]
    if col.dtype == object or str(col.dtype) == "boolean":
        col = col.map(lambda v: float(v) if isinstance(v, (bool, int, float)) and v == v else math.nan)
    values = pd.to_numeric(col, errors="coerce").dropna().astype(float)
    return values[values != NO_SUPPORT_MARGIN_M] if sentinel else values


def _reasons(part: pd.DataFrame) -> str:
    if "sim_fall_reason" not in part.columns:
        return ""
    reasons = [str(r) for r in part["sim_fall_reason"] if isinstance(r, str) and r]
    return ", ".join(f"{r} {n}" for r, n in Counter(reasons).most_common())


def format_table(groups: list[dict[str, Any]], by: str, fmt: str = "md") -> str:
    if fmt == "json":
        return json.dumps({"by": by, "groups": [_json_row(g) for g in groups]})
    if fmt == "csv":
        return pd.DataFrame(groups).to_csv(index=False)
    if fmt == "md":
        return markdown(groups, by)
    raise ValueError(f"unknown format {fmt!r}")


def _json_row(row: dict[str, Any]) -> dict[str, Any]:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}


def _present(groups: list[dict[str, Any]], m: Metric) -> bool:
    keys = [m.key] if m.rate else [f"{m.key}_median"]
    return any(isinstance(g.get(k), float) and math.isfinite(g[k]) for g in groups for k in keys)


def markdown(groups: list[dict[str, Any]], by: str) -> str:
    """Three readable tables (plans, imitation, replay), median / worst in one cell per metric,
    each followed by its legend."""
    out = []
    for table, heading in TABLES:
        metrics = [m for m in METRICS if m.table == table and (not m.optional or _present(groups, m))]
        out += [f"**{heading}**", "", _one_table(groups, by, table, metrics), "", _legend(table, metrics), ""]
    return "\n".join(out).rstrip() + "\n"


def _one_table(groups: list[dict[str, Any]], by: str, table: str, metrics: list[Metric]) -> str:
    header = [by, "runs"]
    if table == "plan":
        header += ["ok", "not conv.", "infeas.", "failed"]
    header += [m.title if m.rate else f"{m.title} (med / worst)" for m in metrics]
    if table == "replay":
        header.append("fall reasons")
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|"]
    for g in groups:
        cells = [str(g[by]), str(g["runs"])]
        if table == "plan":
            cells += [str(g[s]) for s in STATUSES]
        for m in metrics:
            if m.rate:
                cells.append(_num(g[m.key], 1.0, percent=True))
            else:
                cells.append(f"{_num(g[m.key + '_median'], m.scale)} / {_num(g[m.key + '_worst'], m.scale)}")
        if table == "replay":
            cells.append(g.get("fall_reasons") or "-")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _legend(table: str, metrics: list[Metric]) -> str:
    text = "; ".join(f"*{m.title}*: {m.legend}" for m in metrics)
    if table == "plan":
        text = "*ok / not conv. / infeas. / failed*: the solver's status counts; " + text
    if table == "replay":
        text += "; *fall reasons*: how the fallen replays fell (tipped_forward/back/side, lost_support, ...)"
    return "Legend: " + text + ". Each cell: median / worst over the runs that have the value; - : none has it."


def _num(value: float, scale: float, percent: bool = False) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if percent:
        return f"{100 * value:.0f}%"
    v = value * scale
    if abs(v) < 1e-6:  # rounding noise (a position "violation" of 1e-13 rad) reads as what it is
        return "0"
    if abs(v) >= 100:
        return f"{v:.0f}"
    return f"{v:.3g}"
