"""bench.balance: the seed's ZMP compensation by the pelvis (cart-table model), against closed
forms, the feet's placements, and a real plan whose ZMP leaves G1's soles."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from bench import metrics as mt
from bench.balance import cart_table, cart_table_correction, com_share, leg_ik, zmp_target
from bench.planzmp import WholeBody
from bench.robots import load_robot


def test_cart_table_correction_matches_the_closed_form():
    """c - tau^2 c'' = P on [0, L], c(0) = c(L) = 0: c = P (1 - cosh((t - L/2)/tau) / cosh(L/(2 tau)))."""
    z, L, P, dt = 0.7, 2.0, 0.03, 0.002
    g = 9.81
    tau = np.sqrt(z / g)
    t = np.arange(0.0, L + dt / 2, dt)
    dp = np.full((len(t), 2), P)
    c = cart_table_correction(dp, dt, z, g)
    exact = P * (1 - np.cosh((t - L / 2) / tau) / np.cosh(L / (2 * tau)))
    np.testing.assert_allclose(c[:, 0], exact, atol=2e-6)
    assert c[0, 0] == 0.0 and c[-1, 0] == 0.0


def test_zmp_target_moves_only_what_is_outside_the_margin():
    hull = mt.support_polygon(np.array([[0.1, 0.15], [-0.1, 0.15], [-0.1, -0.15], [0.1, -0.15]]))
    zmp = np.array([[0.0, 0.0], [0.3, 0.0], [0.095, 0.1], [-0.5, -0.5]])
    out = zmp_target(zmp, hull, 0.02)
    np.testing.assert_array_equal(out[0], zmp[0])  # 10 cm inside: kept
    for p in out[1:]:
        assert mt.signed_distance(p, hull) == pytest.approx(0.02, abs=1e-9)
    np.testing.assert_allclose(out[1], [0.08, 0.0], atol=1e-9)  # straight back along x


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_leg_ik_keeps_the_feet_where_they_stand(name):
    wb = WholeBody(load_robot(name))
    offsets = np.array([[0.03, 0.0, 0.0], [-0.02, 0.025, 0.0], [0.0, -0.03, -0.01]])
    q_legs = leg_ik(wb, offsets)
    feet = wb.foot_placements()
    data = wb.model.createData()
    for off, ql in zip(offsets, q_legs, strict=True):
        q = wb.q0.copy()
        q[:3] += off
        q[wb.legs_q] = ql
        pin.framesForwardKinematics(wb.model, data, q)
        for f, target in zip(wb.foot_frames, feet, strict=True):
            assert np.abs(pin.log6(data.oMf[f].actInv(target)).vector).max() < 1e-9


def test_moving_the_pelvis_moves_most_of_the_mass():
    share = com_share(WholeBody(load_robot("g1")))
    assert np.all((share > 0.6) & (share < 1.0))  # all but the feet and shins


@pytest.mark.slow
def test_the_compensated_zmp_stays_in_the_soles(clips_dir):
    """G1's alm plan of cmu_02_10 asks for a ZMP 6.5 cm outside its soles (pelvis still); moving
    the pelvis by at most a few cm brings the whole-body ZMP back inside, with the margin."""
    from bench.pipeline import retarget_clip

    rt = retarget_clip(clips_dir / "cmu_02_10_wash_self.bvh", "g1", "alm")
    m = rt.result.motion
    t = np.arange(m.t_start, m.t_end, 0.01)
    bp = cart_table(rt.robot, t, *m.sample(t), margin_m=0.02)
    hull = WholeBody(rt.robot).support_hull()
    before = np.array([mt.signed_distance(p, hull) for p in bp.zmp_plan])
    after = np.array([mt.signed_distance(p, hull) for p in bp.zmp_after])
    assert before.min() < -0.05
    assert after.min() > 0.015
    assert 0.005 < np.abs(bp.base_offset).max() < 0.06
    np.testing.assert_allclose(bp.base_offset[[0, -1]], 0.0, atol=1e-12)  # starts and ends standing


@pytest.mark.slow
def test_replay_with_the_pelvis_balancing_stands_where_held_legs_tip(clips_dir):
    """G1's alm plan of cmu_02_05 (within every limit; its ZMP 2.4 cm out of the soles, pelvis
    still) tips the robot at 14.8 s with the legs held; with the seed's compensation it stands."""
    from bench.pipeline import retarget_clip
    from bench.replay import replay

    rt = retarget_clip(clips_dir / "cmu_02_05_punch_strike.bvh", "g1", "alm")
    held = replay(rt.robot, rt.result.motion).metrics
    moved = replay(rt.robot, rt.result.motion, balance="cart-table").metrics
    assert held["plan_zmp_min_margin_m"] < 0.0 and held["fell"]
    assert moved["plan_zmp_before_balance_min_margin_m"] == pytest.approx(held["plan_zmp_min_margin_m"])
    assert moved["plan_zmp_min_margin_m"] > 0.01
    assert not moved["fell"] and moved["min_zmp_margin_m"] > -1e-3  # the CoP reaches an edge at most
    assert moved["balance"] == "cart-table" and 0.0 < moved["pelvis_shift_max_m"] < 0.06
