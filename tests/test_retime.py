"""Algorithm 1 of the seed paper (time re-parameterisation)."""

from __future__ import annotations

import numpy as np
import pytest

from bench.retime import retime


def algorithm1_literal(q, f, qd_max):
    """The seed's pseudo code, loop for loop."""
    dts = []
    for n in range(len(q) - 1):
        dq = np.abs(q[n + 1] - q[n])
        dt = 1.0 / f
        while np.any(dq / dt > qd_max):
            dt += 1.0 / f
        dts.append(dt)
    return np.concatenate([[0.0], np.cumsum(dts)])


def test_matches_the_literal_pseudo_code():
    rng = np.random.default_rng(0)
    q = np.cumsum(rng.normal(scale=0.05, size=(300, 4)), axis=0)
    qd_max = np.array([2.0, 3.0, 5.0, 1.5])
    rt = retime(q, 120.0, qd_max)
    assert np.allclose(rt.times, algorithm1_literal(q, 120.0, qd_max))
    assert rt.time_stretch == pytest.approx(rt.times[-1] / (299 / 120.0))


def test_ramp_three_times_too_fast_is_stretched_three_times():
    f = 100.0
    q = np.linspace(0, 3.0, 101)[:, None]  # 3 rad in 1 s = 3 rad/s, limit 1 rad/s
    rt = retime(q, f, np.array([1.0]))
    assert np.all(rt.steps == 3)
    assert rt.time_stretch == pytest.approx(3.0)
    assert rt.worst_joint == 0
    assert np.max(np.abs(np.diff(q[:, 0])) / np.diff(rt.times)) <= 1.0 + 1e-12


def test_slow_motion_keeps_its_timing_and_safety_factor_slows_it():
    q = np.linspace(0, 0.5, 51)[:, None]  # 0.5 rad/s at 50 Hz
    rt = retime(q, 50.0, np.array([1.0]))
    assert rt.time_stretch == 1.0 and rt.worst_joint == -1
    assert retime(q, 50.0, np.array([1.0]), safety=0.25).time_stretch == 2.0
    with pytest.raises(ValueError):
        retime(q, 50.0, np.array([1.0]), safety=0.0)


def test_torque_stretch_meets_the_target_by_the_inverse_square_law():
    """One joint, gravity 2, dynamic part 18 over the middle interval, limit 10, target 0.8: the
    stretch s solves 2 + 18 / s^2 = 8, s = sqrt(3); a sample whose gravity alone is over the target
    is left alone; the intervals next to the peak's sample slow with it, the others keep their length."""
    from bench.retime import torque_stretch

    ts = np.linspace(0.0, 1.0, 11)  # samples every 0.1 s
    tau_static = np.full((11, 1), 2.0)
    tau = tau_static.copy()
    tau[5] += 18.0
    tau_static[9] = tau[9] = 9.0  # gravity at 0.9 x the limit: no timing helps
    frames = np.array([0.0, 0.25, 0.45, 0.55, 0.75, 1.0])
    new, factor = torque_stretch(ts, tau, tau_static, np.array([10.0]), frames, target=0.8, window_s=0.0)
    r3 = np.sqrt(3.0)
    np.testing.assert_allclose(factor, [1.0, r3, r3, r3, 1.0])
    np.testing.assert_allclose(np.diff(new), np.diff(frames) * factor)
    assert abs(2.0 + 18.0 / factor[2] ** 2 - 8.0) < 1e-12
