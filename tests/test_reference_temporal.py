"""The whole-clip refinement of q_c (bench/reference/temporal.py) and the rest-posture start.

- its Gauss-Newton model: the gradient against central finite differences of the cost, the
  sparse Hessian against the same matrix assembled densely, the quadratic model against the cost;
- on the synthetic toy clip of test_reference.py with slow joints: q_c keeps to the velocity
  limits far better than the per-frame solve, at a small orientation cost, with no jump;
- on a real clip on Talos: the hanging-arm twists slow down;
- a robot (one inline TOML) whose T-pose is outside its limits: warned at load, and q_c within
  its limits where the clip allows.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

from bench.reference import ReferenceWarning, joint_problem, reference_joints, tpose_outside_limits
from bench.reference.joints import solve_joints
from bench.reference.temporal import (
    VelocityTerms,
    _evaluate,
    _hessian,
    _normal_equations,
    orientation_residual,
    refine_joints,
    velocity_ratio,
)
from tests.test_reference import known_angles, synthetic_human, toy  # noqa: F401 (toy: a fixture)

CLIPS = Path(os.environ.get("MIMICBENCH_CLIPS", "/nonexistent"))


@pytest.fixture(scope="module")
def slow(toy):  # noqa: F811
    """The toy robot with velocity limits of 1 rad/s, and a 2 s clip whose joints reach ~1.9 rad/s."""
    lim = toy.limits
    slow = dataclasses.replace(lim, qd_max=np.ones_like(lim.qd_max))
    robot = type(toy)(**{**vars(toy), "limits": slow})
    s = np.linspace(-1.0, 1.0, 241)
    q = known_angles(toy.upper_joint_names, s)
    return robot, q, synthetic_human(toy, q, s + 1.0)


def _per_frame(robot, human):
    jp = joint_problem(human, robot)
    lim = robot.limits
    sol = solve_joints(
        robot.upper_model, jp.tasks, jp.rel, jp.q_tpose, jp.q_init, lim.q_min, lim.q_max, q_rest=jp.q_rest
    )
    return jp, sol


def test_gauss_newton_model_matches_finite_differences(slow):
    robot, _, human = slow
    jp, sol = _per_frame(robot, human)
    model, chain = robot.upper_model, jp.tasks[2]  # the left arm
    idx, lim = chain.idx, robot.limits
    Q = sol.q[40:60].copy()
    Q[:, idx] += 0.05 * np.sin(np.arange(20))[:, None] * np.linspace(1, 2, len(idx))  # off the optimum
    Q[3, idx[0]] = 10.2  # one joint over its limit
    terms = VelocityTerms(smooth=0.01)
    weights = (jp.q_tpose[idx], jp.dt * lim.qd_max[idx], lim.q_min[idx], lim.q_max[idx], terms, 1e-5, 0.1)
    data = model.createData()

    def cost(Qx):
        return _evaluate(model, data, chain, jp.rel, Qx, 40, weights, jacobian=False).cost

    current = _evaluate(model, data, chain, jp.rel, Q, 40, weights, jacobian=True)
    blocks, c, g = _normal_equations(Q[:, idx], current, weights)
    rng = np.random.default_rng(0)
    for t, k in zip(rng.integers(0, 20, 12), rng.integers(0, len(idx), 12), strict=True):
        e = 1e-6
        Qp, Qm = Q.copy(), Q.copy()
        Qp[t, idx[k]] += e
        Qm[t, idx[k]] -= e
        fd = (cost(Qp) - cost(Qm)) / (2 * e)
        assert g[t, k] == pytest.approx(0.5 * fd, rel=1e-4, abs=1e-7), (t, k)
    # the sparse Hessian is the dense Gauss-Newton matrix: blocks J'J + diag, plus D' C D
    T, n = Q[:, idx].shape
    expect = np.zeros((T * n, T * n))
    for t in range(T):
        over = (Q[t, idx] > lim.q_max[idx]) | (Q[t, idx] < lim.q_min[idx])
        J = current.J[t]
        expect[t * n : (t + 1) * n, t * n : (t + 1) * n] = J.T @ J + np.diag(1e-5 + 0.1 * over)
    D = np.zeros(((T - 1) * n, T * n))
    for t in range(T - 1):
        D[t * n : (t + 1) * n, t * n : (t + 1) * n] = -np.eye(n)
        D[t * n : (t + 1) * n, (t + 1) * n : (t + 2) * n] = np.eye(n)
    expect += D.T @ np.diag(c.ravel()) @ D
    assert np.allclose(_hessian(blocks, c).toarray(), expect, atol=1e-10)
    # and the Gauss-Newton step of the smooth part is exact: the cost is quadratic in the joint terms
    dq = 1e-3 * rng.standard_normal((T, n))
    Qd = Q.copy()
    Qd[:, idx] += dq
    predicted = cost(Q) + 2 * float(g.ravel() @ dq.ravel()) + float(dq.ravel() @ expect @ dq.ravel())
    assert cost(Qd) == pytest.approx(predicted, rel=1e-4)


def test_refinement_keeps_slow_joints_near_their_velocity_limits(slow):
    robot, q_true, human = slow
    jp, sol = _per_frame(robot, human)
    before = velocity_ratio(sol.q, jp.dt, robot.limits.qd_max)
    assert before.max() > 1.6  # the per-frame solve follows the human: ~1.9 rad/s against 1 rad/s
    ref = refine_joints(robot.upper_model, jp.tasks, jp.rel, sol, jp.q_tpose, jp.dt, robot.limits)
    after = velocity_ratio(ref.q, jp.dt, robot.limits.qd_max)
    assert after.max() < VelocityTerms().ratio + 1e-6  # q_c keeps to the limits (0.95 of them)
    assert np.mean(ref.residual_rad) > np.mean(sol.residual_rad)  # the orientation given up...
    # ... is less than a rate limiter gives up (the per-frame solution followed at the limits)
    cap = jp.dt * robot.limits.qd_max
    limited = sol.q.copy()
    for t in range(1, len(limited)):
        limited[t] = limited[t - 1] + np.clip(sol.q[t] - limited[t - 1], -cap, cap)
    naive = orientation_residual(robot.upper_model, jp.tasks, jp.rel, limited)
    assert np.sqrt(np.mean(ref.residual_rad**2)) < 0.8 * np.sqrt(np.mean(naive**2))
    assert np.max(np.abs(ref.q - q_true)) < 0.4  # the same branch (another is ~pi away), lagging the truth
    assert ref.branch_switches == sol.branch_switches
    # what build_problem uses: the same bound, with the per-frame solution's own rotations as targets
    used = reference_joints(human, robot)
    assert velocity_ratio(used.q, jp.dt, robot.limits.qd_max).max() < VelocityTerms().ratio + 1e-6
    assert np.sqrt(np.mean(used.residual_rad**2)) < 0.8 * np.sqrt(np.mean(naive**2))


def test_refinement_leaves_a_robot_that_can_follow_alone(toy, slow):  # noqa: F811
    _, _, human = slow
    jp, sol = _per_frame(toy, human)  # 10 rad/s limits: never reached
    ref = refine_joints(toy.upper_model, jp.tasks, jp.rel, sol, jp.q_tpose, jp.dt, toy.limits)
    assert ref is sol


@pytest.mark.skipif(not (CLIPS / "cmu_05_12_dance_arms_high_slow.bvh").is_file(), reason="needs MIMICBENCH_CLIPS")
def test_talos_arms_slow_down_on_a_real_clip():
    from bench.clips import load_clip
    from bench.robots import load_robot

    robot = load_robot("talos")
    human = load_clip(CLIPS / "cmu_05_12_dance_arms_high_slow.bvh").window(0.0, 3.0)
    jp, sol = _per_frame(robot, human)
    ref = refine_joints(robot.upper_model, jp.tasks, jp.rel, sol, jp.q_tpose, jp.dt, robot.limits)
    before = velocity_ratio(sol.q, jp.dt, robot.limits.qd_max).max()
    after = velocity_ratio(ref.q, jp.dt, robot.limits.qd_max).max()
    assert after < 0.5 * before, (before, after)
    assert np.mean(ref.residual_rad) < np.mean(sol.residual_rad) + 0.02


def _short_armed_g1(tmp_path: Path) -> Path:
    """G1 whose shoulders cannot roll past 1 rad: its T-pose (roll +-pi/2) is out of reach."""
    text = (Path(__file__).parents[1] / "robots" / "g1.toml").read_text()
    text = text.replace('name = "g1"', 'name = "g1short"', 1)
    text = text.replace(
        "[limits]\n",
        "[limits]\nleft_shoulder_roll_joint = { q_max = 1.0 }\nright_shoulder_roll_joint = { q_min = -1.0 }\n",
        1,
    )
    path = tmp_path / "g1short.toml"
    path.write_text(text)
    return path


@pytest.mark.skipif(not (CLIPS / "cmu_02_05_punch_strike.bvh").is_file(), reason="needs MIMICBENCH_CLIPS")
def test_unreachable_t_pose_is_warned_and_the_reference_stays_within_limits(tmp_path):
    from bench.clips import load_clip
    from bench.robots import load_robot

    assert tpose_outside_limits(load_robot("g1")) == []
    with pytest.warns(ReferenceWarning, match="left_shoulder_roll_joint.*right_shoulder_roll_joint"):
        robot = load_robot(_short_armed_g1(tmp_path))
    human = load_clip(CLIPS / "cmu_02_05_punch_strike.bvh").window(0.0, 2.0)
    jp, sol = _per_frame(robot, human)
    lim = robot.limits
    excess = np.maximum(sol.q - lim.q_max, lim.q_min - sol.q).clip(min=0.0)
    assert excess.max() < 0.02  # the punches stay below shoulder height: all within reach
