"""Is a plan within its limits? The verdict of the independent 1 kHz plan check (bench.plancheck).

`within_limits` is true when the plan's velocity and torque ratios are at most `RATIO_TOL` and no
joint leaves its position range by more than `POSITION_TOL_RAD`: the tolerances with which
methods/alm.py certifies its plans (CERTIFY_TOL, CERTIFY_Q_TOL: a 1 kHz re-sampling of a spline
can peak 0.5 % above the limit the solver met at its own nodes). It sits beside the solver's
`status`, which keeps its meaning: a sequential plan can end `ok` and not be within limits.
"""

from __future__ import annotations

import math
from typing import Any

RATIO_TOL = 1.005  # velocity and torque: |value| / limit
POSITION_TOL_RAD = 1e-6
WITHIN_LIMITS_IS = (
    f"velocity and torque ratios <= {RATIO_TOL:g} and position violation <= {POSITION_TOL_RAD:g} rad (1 kHz plan check)"
)


def within_limits(plan: Any) -> bool | None:
    """The verdict for a PlanCheck (or a mapping with its three fields); None when there is no
    plan (a failed run) or a figure is missing."""
    if plan is None:
        return None
    get = plan.get if isinstance(plan, dict) else lambda k: getattr(plan, k, None)
    figures = [get(k) for k in ("max_velocity_ratio", "max_torque_ratio", "max_position_violation_rad")]
    if any(not isinstance(v, (int, float)) or not math.isfinite(v) for v in figures):
        return None
    vel, trq, pos = figures
    return bool(vel <= RATIO_TOL and trq <= RATIO_TOL and pos <= POSITION_TOL_RAD)
