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


@pytest.mark.parametrize(
    ("name", "clip", "start", "end", "switches"),
    [("talos", "cmu_02_05", 0.0, 3.0, 0), ("g1", "cmu_05_04", 5.0, 7.5, 1)],  # G1: a branch switch inside
)
def test_coarse_solve_is_the_frame_by_frame_solve(name, clip, start, end, switches, clips_dir):
    """solve_joints' relaxation (coarse=16) against the definition (coarse=1) on real clips: the same
    frames within AGREE_RAD, the same branch switches."""
    from bench.clips import load_clip
    from bench.reference import joint_problem
    from bench.reference.joints import AGREE_RAD, solve_joints
    from bench.robots import load_robot

    robot = load_robot(name)
    human = load_clip(next(clips_dir.glob(f"{clip}*.bvh"))).window(start, end)
    jp = joint_problem(human, robot)
    lim = robot.limits
    kw = dict(q_init=jp.q_init, q_min=lim.q_min, q_max=lim.q_max, q_rest=jp.q_rest)
    exact = solve_joints(robot.upper_model, jp.tasks, jp.rel, jp.q_tpose, coarse=1, **kw)
    fast = solve_joints(robot.upper_model, jp.tasks, jp.rel, jp.q_tpose, coarse=16, **kw)
    assert exact.branch_switches == fast.branch_switches == switches
    assert np.abs(fast.q - exact.q).max() < 1.5 * AGREE_RAD
    assert np.abs(fast.residual_rad - exact.residual_rad).max() < 1e-4
