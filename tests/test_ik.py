"""bench.ik: the eq. (1) Gauss-Newton step as a box QP, against closed forms and finite differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from bench.ik import (
    BoxQP,
    FrameSolver,
    Keypoints,
    StepTerms,
    box_spline,
    gauss_newton_step,
    step_terms,
    unconstrained_step,
)

ARM_URDF = """<?xml version="1.0"?>
<robot name="arm3">
  <link name="base"/>
  <link name="l1"><inertial><mass value="1"/><origin xyz="0 0 0.15"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l2"><inertial><mass value="1"/><origin xyz="0.15 0 0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l3"><inertial><mass value="0.5"/><origin xyz="0.1 0 0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="10" velocity="3"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="10" velocity="3"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0.3 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="10" velocity="3"/></joint>
  <joint name="tipj" type="fixed"><parent link="l3"/><child link="tip"/><origin xyz="0.2 0 0"/></joint>
</robot>
"""


@pytest.fixture(scope="module")
def arm() -> pin.Model:
    return pin.buildModelFromXML(ARM_URDF)


def test_keypoint_jacobian_matches_finite_differences(arm):
    kp = Keypoints(arm, ["tip", "l3"])
    q = np.array([0.3, -0.4, 0.7])
    P, J = kp.positions_and_jacobian(q)
    eps = 1e-6
    fd = np.column_stack(
        [(kp.positions(q + eps * e) - kp.positions(q - eps * e)).reshape(-1) / (2 * eps) for e in np.eye(3)]
    )
    assert np.allclose(P, kp.positions(q))
    assert np.allclose(J, fd, atol=1e-8)


def test_qp_step_equals_closed_form_when_no_bound_is_active(arm):
    kp = Keypoints(arm, ["tip"])
    q = np.array([0.2, 0.1, -0.3])
    P, J = kp.positions_and_jacobian(q)
    q_ref = q + np.array([0.05, -0.02, 0.03])
    P_ref = P + np.array([[0.01, 0.02, -0.01]])
    terms = step_terms(q, q_ref, P, J, P_ref, sigma=10.0, q_min=q - 5, q_max=q + 5, damping=1e-3)
    dq = gauss_newton_step(BoxQP(3), terms, shortcut=False)  # clarabel itself
    # closed form of min |q+dq-q_ref|^2 + sigma |P + J dq - P_ref|^2 + damping |dq|^2
    H = (1 + 1e-3) * np.eye(3) + 10.0 * J.T @ J
    g = (q - q_ref) + 10.0 * J.T @ (P - P_ref).reshape(-1)
    closed = -np.linalg.solve(H, g)
    assert np.allclose(unconstrained_step(terms), closed, atol=1e-12)
    assert np.allclose(dq, closed, atol=1e-7)
    assert np.allclose(gauss_newton_step(BoxQP(3), terms), closed, atol=1e-12)  # the shortcut
    # a bound that cuts the unconstrained step: the shortcut hands over to clarabel
    tight = terms._replace(ub=np.minimum(terms.ub, 0.5 * closed.clip(min=0) - 1e-9 * (closed <= 0)))
    assert np.allclose(gauss_newton_step(BoxQP(3), tight), gauss_newton_step(BoxQP(3), tight, shortcut=False))
    assert np.all(gauss_newton_step(BoxQP(3), tight) <= tight.ub + 1e-12)


def test_qp_step_meets_kkt_conditions_with_active_bounds():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 6))
    H = A @ A.T + 0.1 * np.eye(6)
    g = rng.normal(size=6) * 5
    lb, ub = -0.2 * np.ones(6), 0.3 * np.ones(6)
    qp = BoxQP(6)
    x = qp.solve(H, g, lb, ub)
    grad = H @ x + g
    free = (x > lb + 1e-6) & (x < ub - 1e-6)
    assert np.any(~free), "test needs an active bound"
    assert np.all(np.abs(grad[free]) < 1e-6)
    assert np.all(grad[np.isclose(x, lb, atol=1e-6)] >= -1e-6)  # pushing further down would not help
    assert np.all(grad[np.isclose(x, ub, atol=1e-6)] <= 1e-6)
    # the same solver, reused with new data, gives the unconstrained answer when bounds are wide
    x2 = qp.solve(H, g, -100 * np.ones(6), 100 * np.ones(6))
    assert np.allclose(x2, -np.linalg.solve(H, g), atol=1e-6)


def test_frame_solver_reaches_the_exact_optimum_and_respects_limits(arm):
    q_min, q_max = np.array([-2, -2, -0.5]), np.array([2, 2, 0.5])
    solver = FrameSolver(arm, ["tip"], q_min, q_max, sigma=10.0)
    q_true = np.array([0.4, -0.3, 0.2])
    P_ref = solver.kp.positions(q_true)
    # joint target consistent with the keypoint target: the optimum is q_true itself
    res = solver.solve(q_true, P_ref, np.zeros(3))
    assert np.allclose(res.q, q_true, atol=1e-6)
    # an unreachable joint target: the solution sits on the bound and its gradient points outwards
    q_ref = np.array([0.4, -0.3, 1.5])
    res = solver.solve(q_ref, P_ref, np.zeros(3), max_iterations=30, tol=1e-10)
    assert res.q[2] == pytest.approx(0.5, abs=1e-7)
    eps = 1e-6
    grad = np.array(
        [
            (solver.cost(res.q + eps * e, q_ref, P_ref) - solver.cost(res.q - eps * e, q_ref, P_ref)) / (2 * eps)
            for e in np.eye(3)
        ]
    )
    assert np.all(np.abs(grad[:2]) < 1e-4)
    assert grad[2] < 0  # the cost would still fall beyond the upper bound


def test_box_spline_stays_inside_the_box_and_keeps_its_ends():
    t = np.linspace(0, 2, 121)
    q = np.column_stack([np.clip(1.3 * np.sin(5 * t), -1, 1), np.clip(np.cos(9 * t), -0.5, 0.8)])
    lo, hi = np.array([-1, -0.5]), np.array([1, 0.8])
    s = box_spline(t, q, lo, hi)
    fine = s(np.linspace(0, 2, 20001))
    assert np.all(fine >= lo - 1e-12) and np.all(fine <= hi + 1e-12)
    assert np.allclose(s(t[[0, -1]]), q[[0, -1]])
    err = np.abs(s(t) - q)
    assert np.median(err) < 1e-4  # interpolating where the samples are smooth
    assert np.max(err) < 0.05  # and close at the corners the clipping made
    from scipy.interpolate import make_interp_spline

    overshoot = make_interp_spline(t, q, k=3)(np.linspace(0, 2, 20001))
    assert np.max(overshoot[:, 0]) > 1.0 + 1e-4  # the plain interpolant would leave the box


def test_active_set_shortcut_agrees_with_clarabel_on_random_box_qps():
    rng = np.random.default_rng(7)
    qp = BoxQP(8)
    used_clarabel_answer = 0
    for _ in range(60):
        A = rng.normal(size=(8, 8))
        H = A @ A.T + 0.05 * np.eye(8)
        g = rng.normal(size=8) * rng.uniform(0.1, 5)
        lb, ub = -rng.uniform(0.05, 1, 8), rng.uniform(0.05, 1, 8)
        terms = StepTerms(H, g, lb, ub)
        fast = gauss_newton_step(qp, terms)
        exact = gauss_newton_step(qp, terms, shortcut=False)
        assert np.allclose(fast, exact, atol=1e-6)
        used_clarabel_answer += not np.allclose(fast, np.clip(unconstrained_step(terms), lb, ub))
    assert used_clarabel_answer > 10  # the cases where clipping the free step would be wrong
