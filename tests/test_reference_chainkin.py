"""bench.reference.chainkin: the batched bone residuals and Jacobians against pinocchio's, frame by frame."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from bench.reference import retarget_spec, tpose_q
from bench.reference.chainkin import ChainKinematics, jlog3, log3
from bench.reference.joints import _residual, chain_tasks


def test_log3_and_jlog3_are_pinocchios():
    rng = np.random.default_rng(0)
    axes = rng.normal(size=(40, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    # angles from 0 to pi, with the small-angle and near-pi branches
    angles = np.r_[rng.uniform(0.0, 3.0, 33), 0.0, 1e-9, 1e-5, 3e-4, np.pi - 2e-2, np.pi - 5e-3, np.pi - 1e-7]
    R = np.stack([pin.exp3(a * v) for a, v in zip(angles, axes, strict=True)])
    log, theta = log3(R)
    J = jlog3(R, log, theta)
    for i in range(len(R)):
        assert np.allclose(log[i], pin.log3(R[i]), atol=1e-12)
        assert np.allclose(J[i], pin.Jlog3(R[i]), atol=1e-9)


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_chain_residuals_and_jacobians_are_pinocchios(name):
    from bench.robots import load_robot

    robot = load_robot(name)
    model, data = robot.upper_model, robot.upper_model.createData()
    spec = retarget_spec(robot)
    rng = np.random.default_rng(1)
    Q = rng.uniform(-1.5, 1.5, size=(12, model.nq))
    for chain in chain_tasks(model, spec, tpose_q(robot, spec)):
        rel = {b.bone: np.stack([pin.exp3(v) for v in rng.normal(size=(len(Q), 3))]) for b in chain.bones}
        batch = ChainKinematics(model, chain).residual(Q, [rel[b.bone] for b in chain.bones])
        for t in range(len(Q)):
            pin.computeJointJacobians(model, data, Q[t])
            r, J = _residual(model, data, chain, rel, t)
            assert np.allclose(batch.r[t], r, atol=1e-10), chain.name
            assert np.allclose(batch.J[t], J, atol=1e-8), chain.name
