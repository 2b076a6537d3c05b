"""Support-aware ZMP figures, scoring up to the fall, fall time and reason (bench.replayscore),
on the tiny box robot of tests/replay_models.py and on hand-made arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench import metrics as mt
from bench import replayscore as rs
from bench import results
from bench.compare import compare_table
from bench.replay import ReplayModel, score, simulate
from tests.replay_models import box_layout, box_robot_spec, standing_qpos

ARM_LEN = 0.25
FF = -2.0 * 9.81 * ARM_LEN  # holds the arm horizontal


def _model() -> ReplayModel:
    return ReplayModel(box_robot_spec(arm_effort=50.0, arm_len=ARM_LEN), box_layout())


def _standing(rm: ReplayModel, T: int = 1500, qvel0=None):
    return simulate(rm, standing_qpos(0.0), np.zeros((T, 1)), np.zeros((T, 1)), np.full((T, 1), FF), qvel0)


def test_support_stats_by_hand():
    margin = np.array([0.03, 0.01, mt.NO_SUPPORT_MARGIN_M, -0.02, 0.05])
    support = np.array([True, True, False, True, True])
    s = rs.support_stats(margin, support)
    assert s.min_margin_m == pytest.approx(-0.02)
    assert s.median_margin_m == pytest.approx(0.02)  # median of 0.03, 0.01, -0.02, 0.05
    assert s.outside_fraction == pytest.approx(0.25)
    assert s.no_support_fraction == pytest.approx(0.2)
    assert s.support_lost
    none = rs.support_stats(np.full(3, mt.NO_SUPPORT_MARGIN_M), np.zeros(3, bool))
    assert math.isnan(none.min_margin_m) and none.no_support_fraction == 1.0


def test_a_replay_losing_support_at_one_sample_keeps_the_sentinel_out_of_every_figure():
    rm = _model()
    tr = _standing(rm)
    settle = 500
    k = 900  # the foot leaves the floor at one sample: no contact, no force
    feet, found, force = tr.foot_found.copy(), tr.floor_found.copy(), tr.floor_force.copy()
    feet[k], found[k], force[k] = 0, 0, 0.0
    lost = tr._replace(foot_found=feet, floor_found=found, floor_force=force)
    metrics, series = score(rm, lost, settle, 800)
    clean, _ = score(rm, tr, settle, 800)
    assert not metrics["fell"]
    n = len(tr.times) - settle
    assert metrics["no_support_fraction"] == pytest.approx(1 / n)
    assert metrics["support_lost"] and not clean["support_lost"]
    assert metrics["min_zmp_margin_m"] > 0.0  # standing still on the sole: inside, never -1 m
    assert metrics["min_zmp_margin_m"] == pytest.approx(clean["min_zmp_margin_m"], abs=1e-9)
    assert metrics["median_zmp_margin_m"] == pytest.approx(clean["median_zmp_margin_m"], abs=1e-6)
    assert math.isnan(series.zmp_margin_m[k])  # a gap in the plots
    assert np.nanmin(series.zmp_margin_m) > 0.0
    # the table's medians and worst cases over such runs never see the sentinel
    rows = []
    for i, m in enumerate((metrics, clean, metrics)):
        row = {"clip": f"c{i}", "robot": "box", "method": "m", "status": "ok", "error": "", "run_key": str(i)}
        row.update({f"sim_{key}": v for key, v in m.items() if isinstance(v, (bool, int, float))})
        rows.append(row)
    (g,) = compare_table(results.to_frame(rows), "method")
    assert g["zmp_margin_m_worst"] > 0.0 and g["zmp_margin_m_median"] > 0.0
    assert g["no_support_fraction_median"] == pytest.approx(1 / n)


@pytest.mark.parametrize(
    ("push", "reason"), [((2.0, 0.0), "tipped_forward"), ((-2.0, 0.0), "tipped_back"), ((0.0, 2.0), "tipped_side")]
)
def test_a_pushed_robot_is_scored_up_to_its_fall_and_says_how_it_fell(push, reason):
    rm = _model()
    qvel0 = np.zeros(rm.model.nv)
    qvel0[:2] = push  # the pelvis pushed, m/s: the foot stays behind
    tr = _standing(rm, 2000, qvel0)
    settle = 10
    metrics, series = score(rm, tr, settle, 1500)
    assert metrics["fell"]
    assert metrics["fall_reason"] == reason
    t_fall = metrics["fall_replay_time_s"]
    assert metrics["fall_time_s"] == pytest.approx(t_fall - settle * rm.dt)
    before = (series.times >= settle * rm.dt) & (series.times < t_fall)
    assert metrics["min_zmp_margin_m"] == pytest.approx(np.nanmin(series.zmp_margin_m[before]))
    assert metrics["scored_until_s"] < t_fall


def test_fall_time_is_negative_when_the_robot_falls_while_settling():
    rm = _model()
    qvel0 = np.zeros(rm.model.nv)
    qvel0[1] = 2.0
    tr = _standing(rm, 2000, qvel0)
    metrics, _ = score(rm, tr, 1500, 400)
    assert metrics["fell"] and metrics["fall_time_s"] < 0.0
    # nothing after the settling was scored: no figure pretends otherwise
    assert math.isnan(metrics["min_zmp_margin_m"]) and math.isnan(metrics["max_torque_demand_ratio"])


def test_fall_reason_upright_cases_by_hand():
    upright = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
    feet = np.ones((3, 1), bool)
    none = np.zeros(3)
    assert rs.fall_reason(upright, 0, 2, feet, none, 0.2, 0.15) == "collapsed"
    assert rs.fall_reason(upright, 0, 2, np.zeros((3, 1), bool), none, 0.0, 0.15) == "lost_support"
    assert rs.fall_reason(upright, 0, 2, feet, np.ones(3), 0.0, 0.15) == "body_contact"
    assert rs.fall_reason(upright, 0, 2, feet, none, 0.0, 0.15, end_com_outside=True) == "com_outside"
    # a robot facing +y (yaw 90 deg) that leans towards +y tipped forward
    yaw = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    lean = np.array([np.cos(0.2), -np.sin(0.2), 0.0, 0.0])  # about -x: the top moves to +y
    w1, v1 = yaw[0], yaw[1:]
    w2, v2 = lean[0], lean[1:]
    # world lean applied after the yaw: q = lean * yaw
    q = np.r_[w2 * w1 - v2 @ v1, w2 * v1 + w1 * v2 + np.cross(v2, v1)]
    quats = np.stack([yaw, yaw, q])
    assert rs.fall_reason(quats, 0, 2, feet, none, 0.2, 0.15) == "tipped_forward"
