"""bench.metrics against hand computations and a second algorithm."""

from __future__ import annotations

import numpy as np
import pytest

from bench import metrics as mt

RECT = np.array([[0.1, 0.06], [-0.1, 0.06], [-0.1, -0.06], [0.1, -0.06]])


def test_cop_of_point_forces_is_their_weighted_centroid():
    pts = np.array([[0.1, 0.2, 0.0], [-0.3, 0.1, 0.0], [0.05, -0.2, 0.0]])
    fz = np.array([100.0, 50.0, 25.0])
    tang = np.array([[3.0, -1.0], [0.5, 2.0], [-4.0, 1.0]])  # friction: no effect on a z=0 CoP
    forces = np.column_stack([tang, fz])
    ref = (pts[:, :2] * fz[:, None]).sum(0) / fz.sum()
    for about in (np.zeros(3), np.array([0.4, -0.7, 0.9])):  # moment about any point
        torque = np.cross(pts - about, forces).sum(0)
        cop = mt.cop_from_wrench(forces.sum(0), torque, about)
        np.testing.assert_allclose(cop, ref, atol=1e-12)


def test_support_polygon_shapes():
    left, right = RECT + [0, 0.1], RECT + [0, -0.1]
    hull = mt.support_polygon(np.vstack([left, right]))
    assert len(hull) == 4
    assert {tuple(np.round(p, 9)) for p in hull} == {(0.1, 0.16), (-0.1, 0.16), (-0.1, -0.16), (0.1, -0.16)}
    # counter-clockwise: positive signed area
    x, y = hull[:, 0], hull[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) == pytest.approx(0.2 * 0.32)
    assert len(mt.support_polygon(np.array([[0, 0], [1, 1], [2, 2], [0.5, 0.5]]))) == 2
    assert len(mt.support_polygon(np.array([[0.3, 0.3]] * 3))) == 1
    assert mt.support_polygon(np.zeros((0, 2))).shape == (0, 2)


@pytest.mark.parametrize(
    ("point", "expected"),
    [
        ((0.0, 0.0), 0.06),  # centre: nearest edges y = +-0.06
        ((0.08, 0.0), 0.02),  # near the front edge
        ((0.2, 0.0), -0.1),  # in front, outside
        ((0.13, 0.1), -0.05),  # beyond a corner: 3-4-5
        ((0.1, 0.0), 0.0),  # on the edge
    ],
)
def test_signed_distance_rectangle(point, expected):
    assert mt.signed_distance(np.array(point), mt.support_polygon(RECT)) == pytest.approx(expected, abs=1e-12)


def test_signed_distance_degenerate_supports_never_nan():
    seg = mt.support_polygon(np.array([[0.0, 0.0], [1.0, 0.0]]))
    assert mt.signed_distance(np.array([0.5, 0.3]), seg) == pytest.approx(-0.3)
    assert mt.signed_distance(np.array([1.3, 0.4]), seg) == pytest.approx(-0.5)
    assert mt.signed_distance(np.array([0.5, 0.0]), seg) == pytest.approx(0.0)
    pt = mt.support_polygon(np.array([[1.0, 1.0]]))
    assert mt.signed_distance(np.array([1.3, 1.4]), pt) == pytest.approx(-0.5)
    assert mt.signed_distance(np.array([0.0, 0.0]), np.zeros((0, 2))) == mt.NO_SUPPORT_MARGIN_M
    assert mt.signed_distance(np.array([np.nan, 0.0]), RECT) == mt.NO_SUPPORT_MARGIN_M


def _random_supports(T=600, seed=0):
    rng = np.random.default_rng(seed)
    c = rng.normal(size=(T, 8, 2)) * 0.1
    act = rng.random((T, 8)) < 0.6
    act[:50] = False  # no support
    act[50:100] = False
    act[50:100, 3] = True  # a point
    c[100:150, :, 1] = 2 * c[100:150, :, 0]  # collinear corners: segments
    p = rng.normal(size=(T, 2)) * 0.1
    p[150:200] = c[150:200, 0] * 0.3 + c[150:200, 1] * 0.3 + c[150:200, 2] * 0.4  # inside when all three on
    return p, c, act


def test_batch_distance_equals_hull_route():
    """The vectorised pair-edge route agrees with scipy's hull + per-edge distance."""
    p, c, act = _random_supports()
    batch = mt.signed_distance_batch(p, c, act)
    ref = np.array([mt.signed_distance(p[k], mt.support_polygon(c[k][act[k]])) for k in range(len(p))])
    np.testing.assert_allclose(batch, ref, atol=1e-12)
    assert np.all(np.isfinite(batch))
    assert np.all(batch[:50] == mt.NO_SUPPORT_MARGIN_M)
    assert (batch > 0).any() and (batch < 0).any()


def test_zmp_margins_two_feet_then_one_then_none():
    T = 30
    feet = np.stack([RECT + [0, 0.1], RECT + [0, -0.1]])  # [F=2, C=4, 2]
    corners = np.repeat(feet[None], T, axis=0)
    contact = np.ones((T, 2), dtype=bool)
    contact[10:20, 1] = False  # right foot lifted
    contact[20:25] = False  # both in the air
    force = np.tile([0.0, 0.0, 500.0], (T, 1))
    force[20:25, 2] = 0.0
    point = np.tile([0.0, -0.05, 0.0], (T, 1))  # CoP at y = -0.05
    z = mt.zmp_margins(force, np.zeros((T, 3)), point, corners, contact)
    np.testing.assert_allclose(z.margin_m[:10], 0.1)  # double support: x edges 0.1 away, y edge 0.11
    np.testing.assert_allclose(z.margin_m[10:20], -0.09)  # left sole only: y in [0.04, 0.16]
    np.testing.assert_allclose(z.margin_m[20:25], mt.NO_SUPPORT_MARGIN_M)
    assert np.isnan(z.zmp_xy[20:25]).all()
    np.testing.assert_allclose(z.margin_m[25:], 0.1)
    p, c, act = _random_supports(T=300, seed=1)
    F = np.tile([0.0, 0.0, 1.0], (300, 1))
    pt = np.column_stack([p, np.zeros(300)])
    z = mt.zmp_margins(F, np.zeros((300, 3)), pt, c.reshape(300, 2, 4, 2), act.reshape(300, 2, 4)[:, :, 0])
    ref = mt.signed_distance_batch(p, c, np.repeat(act.reshape(300, 2, 4)[:, :, :1], 4, axis=2).reshape(300, 8))
    np.testing.assert_allclose(z.margin_m, ref, atol=2e-4)


def test_torque_stats():
    demand = np.array([[1.0, -2.0], [3.0, 0.5], [-0.5, 0.1], [0.0, -4.5]])
    s = mt.torque_stats(demand, np.array([2.0, 4.0]))
    assert s.max_ratio == pytest.approx(1.5)
    assert s.saturation_fraction == pytest.approx(0.5)  # rows 1 and 3
    np.testing.assert_allclose(s.max_ratio_per_joint, [1.5, 1.125])
    np.testing.assert_allclose(s.saturation_fraction_per_joint, [0.25, 0.25])


def test_tracking_and_fall():
    assert mt.joint_rmse(np.array([[0.1, -0.1], [0.0, 0.0]]), np.zeros((2, 2))) == pytest.approx(np.sqrt(0.02 / 4))
    e = mt.hand_error(np.array([[[0.3, 0.4, 0.0]], [[0.0, 0.0, 0.0]]]), np.zeros((2, 1, 3)))
    assert e.rms_m == pytest.approx(np.sqrt(0.25 / 2)) and e.max_m == pytest.approx(0.5)
    t = np.arange(5) * 0.1
    ok = mt.fall_check(t, np.array([1.0, 0.95, 0.9, 0.9, 0.9]), np.zeros(5))
    assert not ok.fell and ok.pelvis_drop_m == pytest.approx(0.1)
    low = mt.fall_check(t, np.array([1.0, 0.9, 0.8, 0.7, 0.6]), np.zeros(5))
    assert low.fell and low.first_fall_time_s == pytest.approx(0.2)  # 0.2 m below at t = 0.2
    knee = mt.fall_check(t, np.ones(5), np.array([0, 0, 1, 0, 0]))
    assert knee.fell and knee.non_foot_floor_contact and knee.first_fall_time_s == pytest.approx(0.2)
