"""bench.rnea.torques (one batched pinocchio call) against pinocchio's RNEA called row by row."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from bench.rnea import torques
from bench.robots import load_robot


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_batched_torques_equal_rnea_row_by_row(name: str) -> None:
    model = load_robot(name).upper_model
    data = model.createData()
    rng = np.random.default_rng(0)
    T = 57
    q = rng.uniform(-1.0, 1.0, (T, model.nq))
    v, a = rng.normal(size=(T, model.nv)), rng.normal(size=(T, model.nv))
    expected = np.array([pin.rnea(model, data, q[i], v[i], a[i]) for i in range(T)])
    assert np.abs(expected).max() > 1.0  # gravity and inertia: not a trivial answer
    np.testing.assert_array_equal(torques(model, q, v, a), expected)
    out = np.full((T, model.nv), np.nan)
    assert torques(model, q, v, a, out=out) is out
    np.testing.assert_array_equal(out, expected)
    strided = np.full((model.nv, T), np.nan).T  # an `out` that is not C-ordered
    torques(model, q, v, a, out=strided)
    np.testing.assert_array_equal(strided, expected)
    np.testing.assert_array_equal(torques(model, q[::2], v[::2], a[::2]), expected[::2])  # strided inputs
    assert torques(model, q[:0], v[:0], a[:0]).shape == (0, model.nv)


def test_a_model_changed_after_its_first_batch_is_used_as_changed() -> None:
    model = load_robot("g1").upper_model.copy()
    q = np.zeros((3, model.nq))
    v = a = np.zeros((3, model.nv))
    before = torques(model, q, v, a)
    model.gravity = pin.Motion(np.zeros(6))  # no gravity: at rest, no torque
    np.testing.assert_array_equal(torques(model, q, v, a), 0.0)
    assert np.abs(before).max() > 1.0
