"""within_limits from the plan check's figures, at the stated tolerance (bench.verdict)."""

from __future__ import annotations

import math

from bench.verdict import POSITION_TOL_RAD, RATIO_TOL, within_limits


def _plan(vel=0.9, trq=0.9, pos=0.0):
    return {"max_velocity_ratio": vel, "max_torque_ratio": trq, "max_position_violation_rad": pos}


def test_within_limits_at_the_stated_tolerance():
    assert within_limits(_plan())
    assert within_limits(_plan(vel=RATIO_TOL, trq=RATIO_TOL, pos=POSITION_TOL_RAD))
    # the figures of sequential's cmu_02_05 plan on talos (status ok): velocity 1.03x, 8 mrad out
    assert not within_limits(_plan(vel=1.0309, trq=0.998, pos=0.0082))
    assert not within_limits(_plan(vel=1.0051))
    assert not within_limits(_plan(trq=1.0051))
    assert not within_limits(_plan(pos=2e-6))
    assert within_limits(None) is None and within_limits(_plan(trq=math.nan)) is None
