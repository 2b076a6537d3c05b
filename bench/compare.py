"""Comparison tables: per method (or robot, or clip) the medians and worst cases of the metrics.

Worst means max for ratios, errors, stretch and solve time, min for the ZMP margins (the plan's
rigid-body ZMP with the robot standing still, and the replay's measured one). Statistics
are over the runs that have the value (a failed run has none); counts are over all runs.
"""

from __future__ import annotations

import json
import math
from typing import Any, NamedTuple

import pandas as pd


class Metric(NamedTuple):
    key: str  # stem of the output columns
    column: str  # column of runs.parquet
    title: str  # markdown header
    worst: str  # "max" | "min"
    scale: float = 1.0  # markdown display scale
    rate: bool = False  # a fraction (mean of a bool) rather than median/worst


METRICS = (
    Metric("torque_ratio", "plan_max_torque_ratio", "torque ratio", "max"),
    Metric("velocity_ratio", "plan_max_velocity_ratio", "velocity ratio", "max"),
    Metric("plan_zmp_margin_m", "sim_plan_zmp_min_margin_m", "plan ZMP margin mm", "min", 1000.0),
    Metric("zmp_margin_m", "sim_min_zmp_margin_m", "ZMP margin mm", "min", 1000.0),
    Metric("fall_rate", "sim_fell", "fall rate", "max", rate=True),
    Metric("tracking_rmse_rad", "sim_joint_rmse_rad", "tracking RMSE rad", "max"),
    Metric("keypoint_rmse_m", "fidelity_keypoint_rmse_m", "fidelity keypoint RMSE m", "max"),
    Metric("joint_rmse_rad", "fidelity_joint_rmse_rad", "fidelity joint RMSE rad", "max"),
    Metric("time_stretch", "time_stretch", "time stretch", "max"),
    Metric("solve_time_s", "solve_time_s", "solve time s", "max"),
)
STATUSES = ("ok", "not_converged", "infeasible", "failed")


def compare_table(df: pd.DataFrame, by: str = "method") -> list[dict[str, Any]]:
    """One dict per group: `by` value, `runs`, the status counts, `<metric>_median` and
    `<metric>_worst` (or `fall_rate`)."""
    if by not in ("method", "robot", "clip", "controller"):
        raise ValueError(f"by must be method, robot, clip or controller, not {by!r}")
    groups = []
    for name in group_order(df, by):
        part = df[df[by].astype(str) == name]
        row: dict[str, Any] = {by: name, "runs": int(len(part))}
        status = part["status"].astype(str)
        for s in STATUSES:
            row[s] = int((status == s).sum())
        for m in METRICS:
            values = _values(part, m.column)
            if m.rate:
                row[m.key] = float(values.mean()) if len(values) else math.nan
                continue
            row[f"{m.key}_median"] = float(values.median()) if len(values) else math.nan
            worst = values.max() if m.worst == "max" else values.min()
            row[f"{m.key}_worst"] = float(worst) if len(values) else math.nan
        groups.append(row)
    return groups


def group_order(df: pd.DataFrame, by: str) -> list[str]:
    """Groups in order of first appearance (the table follows the suite: clips, robots, methods)."""
    if by not in df.columns:
        return []
    return list(dict.fromkeys(str(v) for v in df[by].dropna()))


def _values(part: pd.DataFrame, column: str) -> pd.Series:
    if column not in part.columns:
        return pd.Series([], dtype=float)
    col = part[column]
    if col.dtype == object or str(col.dtype) == "boolean":
        col = col.map(lambda v: float(v) if isinstance(v, (bool, int, float)) and v == v else math.nan)
    return pd.to_numeric(col, errors="coerce").dropna().astype(float)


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


def markdown(groups: list[dict[str, Any]], by: str) -> str:
    """A readable table: median / worst in one cell per metric."""
    header = [by, "runs", "ok", "not conv.", "infeas.", "failed"]
    header += [m.title if m.rate else f"{m.title} (med / worst)" for m in METRICS]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|"]
    for g in groups:
        cells = [str(g[by]), str(g["runs"]), str(g["ok"]), str(g["not_converged"]), str(g["infeasible"])]
        cells.append(str(g["failed"]))
        for m in METRICS:
            if m.rate:
                cells.append(_num(g[m.key], 1.0, percent=True))
            else:
                cells.append(f"{_num(g[m.key + '_median'], m.scale)} / {_num(g[m.key + '_worst'], m.scale)}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _num(value: float, scale: float, percent: bool = False) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if percent:
        return f"{100 * value:.0f}%"
    v = value * scale
    if v == 0:
        return "0"
    if abs(v) >= 100:
        return f"{v:.0f}"
    return f"{v:.3g}"
