"""The field's imitation metrics against hand computations (bench.fieldmetrics)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bench import fieldmetrics as fm


def _points(T=20, K=6, seed=0):
    return np.random.default_rng(seed).normal(size=(T, K, 3))


def test_procrustes_of_a_rotated_scaled_shifted_copy_is_zero():
    gt = _points()
    R = Rotation.from_rotvec(np.random.default_rng(1).normal(size=(len(gt), 3))).as_matrix()
    pred = 2.7 * np.einsum("tij,tkj->tki", R, gt) + np.array([0.3, -1.0, 2.0])
    assert fm.mpjpe(pred, gt) > 0.5
    assert fm.mpjpe(fm.procrustes_align(pred, gt), gt) < 1e-10
    assert fm.imitation(pred, gt).mpjpe_pa_mm < 1e-7


def test_procrustes_does_not_reflect():
    gt = _points(T=3)
    mirrored = gt * np.array([-1.0, 1.0, 1.0])  # a reflection: no rotation reaches it
    assert fm.mpjpe(fm.procrustes_align(mirrored, gt), gt) > 0.05


def test_procrustes_never_worse_than_no_alignment():
    gt, pred = _points(seed=2), _points(seed=3)
    assert fm.mpjpe(fm.procrustes_align(pred, gt), gt) <= fm.mpjpe(pred, gt)


def test_mpjpe_global_and_local_by_hand():
    # two keypoints, two frames: the root (index 0) is off by (0.1, 0, 0) in both frames, the other
    # point by (0.1, 0, 0) in frame 0 and (0.1, 0.3, 0) in frame 1
    gt = np.zeros((2, 2, 3))
    gt[:, 1] = [1.0, 0.0, 0.0]
    pred = gt.copy()
    pred[:, :, 0] += 0.1
    pred[1, 1, 1] += 0.3
    m = fm.imitation(pred, gt, root=0)
    g = (0.1 + 0.1 + 0.1 + math.hypot(0.1, 0.3)) / 4
    assert m.mpjpe_g_mm == pytest.approx(1e3 * g)
    assert m.mpjpe_l_mm == pytest.approx(1e3 * (0 + 0 + 0 + 0.3) / 4)
    # local velocity: only the second point's second step differs, by 0.3: mean over 1 x 2
    assert m.vel_dist == pytest.approx(1e3 * 0.3 / 2)


def test_vel_and_accel_dist_by_hand():
    gt = np.zeros((4, 1, 3))
    pred = np.zeros((4, 1, 3))
    pred[2, 0, 2] = 0.01  # a 1 cm blip at frame 2
    # first differences: 0, +0.01, -0.01 -> mean 0.02 / 3; second: +0.01, -0.02 -> mean 0.015
    assert fm.vel_dist(pred, gt) == pytest.approx(0.02 / 3)
    assert fm.accel_dist(pred, gt) == pytest.approx(0.015)


@pytest.mark.parametrize("duration", [0.5, 3.0])
def test_normalised_jerk_of_a_cubic_and_a_quartic(duration):
    # x = t^3 on [0, D]: x''' = 6, integral 36 D, L = D^3: NJ = sqrt(18), whatever D
    # x = t^4: x''' = 24 t, integral 192 D^3, L = D^4: NJ = sqrt(96)
    T = 4001
    t = np.linspace(0.0, duration, T)
    dt = t[1] - t[0]
    for power, expected in ((3, math.sqrt(18.0)), (4, math.sqrt(96.0))):
        p = np.zeros((T, 1, 3))
        p[:, 0, 0] = t**power
        # the discrete integral covers T - 3 intervals of the T - 1: within 3 / T
        assert fm.normalised_jerk(p, dt) == pytest.approx(expected, rel=3e-3)


def test_normalised_jerk_is_scale_and_time_invariant_and_noise_raises_it():
    t = np.linspace(0.0, 1.0, 501)
    p = np.zeros((len(t), 2, 3))
    p[:, 0, 0] = np.sin(2 * t)
    p[:, 1, 1] = 1 - np.cos(3 * t)
    nj = fm.normalised_jerk(p, t[1] - t[0])
    assert fm.normalised_jerk(5.0 * p, t[1] - t[0]) == pytest.approx(nj)
    assert fm.normalised_jerk(p[::2], 2 * (t[1] - t[0])) == pytest.approx(nj, rel=0.02)
    noisy = p + np.random.default_rng(0).normal(scale=1e-4, size=p.shape)
    assert fm.normalised_jerk(noisy, t[1] - t[0]) > 10 * nj
    assert math.isnan(fm.normalised_jerk(np.zeros((10, 1, 3)), 0.1))


def test_success_rule():
    assert fm.success(False, np.array([0.1, 0.49]))
    assert not fm.success(False, np.array([0.1, 0.51]))
    assert not fm.success(True, np.array([0.0]))


def test_foot_sliding_and_penetration_by_hand():
    T, dt = 5, 0.01
    corners = np.zeros((T, 2, 4, 3))
    corners[..., :2] = np.array([[0.1, 0.05], [-0.1, 0.05], [-0.1, -0.05], [0.1, -0.05]])
    # foot 0 slides 1 cm a step in x while in contact at samples 0..3, then lifts and moves
    corners[:, 0, :, 0] += np.array([0.0, 0.01, 0.02, 0.03, 0.5])[:, None]
    corners[2, 1, 0, 2] = -0.004  # foot 1 sinks 4 mm at one corner
    contact = np.ones((T, 2), dtype=bool)
    contact[4, 0] = False
    fc = fm.foot_contact(corners, contact, dt)
    assert fc.sliding_m == pytest.approx(0.03)
    assert fc.max_slip_speed_m_s == pytest.approx(1.0)
    assert fc.penetration_max_m == pytest.approx(0.004)
