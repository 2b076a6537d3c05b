"""The seed paper's method on small pendulums with known answers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from bench import bspline
from bench.plancheck import check_plan
from bench.problem import Limits, Problem
from methods import alm, get, make_config

G = 9.81


def pendulum_urdf(n_links: int, mass: float = 2.0, length: float = 0.5, axis: str = "0 1 0") -> str:
    """A chain of n links hanging along -z, revolute about y (or `axis`); point-like tip masses.
    With axis z (a link along x) gravity does no work: tau = I qdd exactly."""
    along = "0 0 -1" if axis != "0 0 1" else "1 0 0"
    ox, oy, oz = (float(c) * length for c in along.split())
    links, joints = [], []
    parent = "base"
    for i in range(n_links):
        links.append(
            f"""<link name="l{i}"><inertial><origin xyz="{ox} {oy} {oz}"/><mass value="{mass}"/>
            <inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial></link>"""
        )
        o = "0 0 0" if i == 0 else f"{ox} {oy} {oz}"
        joints.append(
            f"""<joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="l{i}"/>
            <origin xyz="{o}"/><axis xyz="{axis}"/>
            <limit lower="-3" upper="3" effort="100" velocity="10"/></joint>"""
        )
        parent = f"l{i}"
    tip = f"""<link name="tip"/><joint name="tip_fixed" type="fixed"><parent link="{parent}"/>
        <child link="tip"/><origin xyz="{ox} {oy} {oz}"/></joint>"""
    body = "".join(links) + "".join(joints) + tip
    return f'<robot name="pendulum"><link name="base"/>{body}</robot>'


def pendulum_problem(
    q_ref, fps, tau_max, qd_max=10.0, n_links=1, q_bounds=(-3.0, 3.0), sigma=0.0, q_rest=None, axis="0 1 0"
):
    model = pin.buildModelFromXML(pendulum_urdf(n_links, axis=axis))
    data = model.createData()
    J = model.nq
    q_ref = np.asarray(q_ref, float).reshape(len(q_ref), J)
    fid = model.getFrameId("tip")
    P = np.empty((len(q_ref), 1, 3))
    for i, q in enumerate(q_ref):
        pin.framesForwardKinematics(model, data, q)
        P[i, 0] = data.oMf[fid].translation
    lim = Limits(
        np.full(J, q_bounds[0]), np.full(J, q_bounds[1]), np.full(J, float(qd_max)), np.full(J, float(tau_max))
    )
    rest = np.zeros(J) if q_rest is None else np.asarray(q_rest, float)
    times = np.arange(len(q_ref)) / fps
    names = tuple(model.names[1:])
    return Problem("pendulum", "synthetic", model, names, lim, times, q_ref, ("tip",), P, sigma, rest, rest)


def hold_profile(q_hold, fps=100.0, ramp_s=1.0, hold_s=2.0):
    """0 -> q_hold (smooth ramp), hold, back to 0."""
    r = np.arange(int(ramp_s * fps)) / (ramp_s * fps)
    up = q_hold * (10 * r**3 - 15 * r**4 + 6 * r**5)
    return np.concatenate([up, np.full(int(hold_s * fps), q_hold), up[::-1]])


def test_registered_and_configurable():
    method = get("alm")
    assert method.name == "alm"
    cfg = make_config(method, ["gradient=fd", "knot_dt=0.05", "sigma_growth=stall"])
    assert cfg.gradient == "fd" and cfg.knot_dt == 0.05 and cfg.sigma_growth == "stall"


def test_bad_settings_are_bad_input():
    from bench.errors import BadInput

    p = pendulum_problem(hold_profile(0.4), 100.0, tau_max=100.0)
    for bad in ({"knot_dt": 0.0}, {"alpha": 0.5}, {"margin": 1.5}):
        with pytest.raises(BadInput):
            alm.retarget(p, alm.Config(**bad))


def test_unconstrained_pendulum_tracks_the_reference():
    q_ref = hold_profile(0.4)
    p = pendulum_problem(q_ref, 100.0, tau_max=100.0)
    r = alm.retarget(p, alm.Config())
    assert r.status == "ok", r.message
    q = r.motion.sample(r.motion.frame_times).q[:, 0]
    assert np.sqrt(np.mean((q - q_ref) ** 2)) < 5e-3
    assert r.log["algorithm1_stretch"] == 1.0
    assert r.motion.frame_times[0] == pytest.approx(r.log["lead_in_s"])


def test_torque_limited_optimum_equals_an_independent_qp():
    """A pendulum turning about the vertical: tau = I qdd, linear in the spline coefficients, so
    problem (12) is a convex QP with the torque rows active. The ALM answer must be clarabel's."""
    import clarabel
    import scipy.sparse as sp

    q_ref = hold_profile(1.0, ramp_s=0.3, hold_s=0.5)  # needs ~ +-50 rad/s^2: 25 N m at I = 0.5
    p = pendulum_problem(q_ref, 100.0, tau_max=6.0, axis="0 0 1")
    # the defaults (near_active=0.02, inner_rtol=1e-4) stop 3-20 % above this optimum: they trade
    # optimality for speed. The exact GN model with tight inner solves reaches it (within 2 %).
    cfg = alm.Config(
        knot_dt=0.05, constraint_per_knot=4, max_refinements=0, near_active=0.0, max_inner=60, inner_rtol=1e-7
    )
    r = alm.retarget(p, cfg)
    assert r.log["outer"][-1]["psi"] <= cfg.feas_tol
    inertia = float(pin.crba(p.model, p.model.createData(), np.zeros(1))[0, 0])
    assert inertia == pytest.approx(0.5, rel=1e-3)
    # the same discretisation, written out densely
    t_end = r.motion.t_end
    knots = bspline.uniform_knots(t_end, cfg.knot_dt)
    m = bspline.n_intervals(knots)
    cons = bspline.basis(knots, np.linspace(0, t_end, m * cfg.constraint_per_knot + 1))
    frames = bspline.basis(knots, r.motion.frame_times)
    nc, nfix = bspline.n_coefficients(knots), bspline.N_FIXED
    Bf, Bdd = frames.matrices[0].toarray(), cons.matrices[2].toarray()
    w_t, w_a = 1.0 / p.n_frames, cfg.accel_weight / len(cons.times)
    free = slice(nfix, nc - nfix)  # the fixed coefficients are all 0 (rest at 0)
    P = 2 * (w_t * Bf[:, free].T @ Bf[:, free] + w_a * Bdd[:, free].T @ Bdd[:, free])
    qv = -2 * w_t * Bf[:, free].T @ q_ref
    a, _ = bspline.derivative_coefficients(knots)
    D = np.zeros((nc - 1, nc))
    D[np.arange(nc - 1), np.arange(nc - 1)] = -a
    D[np.arange(nc - 1), np.arange(1, nc)] = a
    T = inertia * Bdd[:, free]
    V = D[:, free]
    nf = nc - 2 * nfix
    lo = -3.0 + cfg.q_margin_rad
    A = np.vstack([T, -T, V, -V, np.eye(nf), -np.eye(nf)])
    tl, vl = cfg.margin * 6.0, cfg.margin * 10.0
    b = np.concatenate([np.full(2 * len(T), tl), np.full(2 * len(V), vl), np.full(2 * nf, -lo)])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    sol = clarabel.DefaultSolver(
        sp.csc_matrix(np.triu(P)), qv, sp.csc_matrix(A), b, [clarabel.NonnegativeConeT(len(b))], settings
    ).solve()
    x_qp = np.array(sol.x)
    x_alm = r.motion.spline.c[free, 0]

    def objective(x):
        return float(0.5 * x @ P @ x + qv @ x + w_t * q_ref @ q_ref)

    assert np.max(np.abs(T @ x_qp)) == pytest.approx(tl, rel=1e-6)  # the torque limit is active
    assert objective(x_alm) == pytest.approx(objective(x_qp), rel=2e-2)
    t = np.linspace(0, t_end, 2001)
    q_qp = bspline.spline(knots, np.concatenate([np.zeros(nfix), x_qp, np.zeros(nfix)])[:, None])(t)
    assert np.abs(r.motion.sample(t).q[:, 0] - q_qp[:, 0]).max() < 2e-2


def test_gravity_bound_hold_presses_against_the_torque_limit():
    """Holding 1.0 rad needs m g l sin(1.0) = 8.25 N m against a 6 N m motor: no re-timing helps,
    the motion stays below the pose, at the torque limit, and says the reference is out of reach."""
    p = pendulum_problem(hold_profile(1.0), 100.0, tau_max=6.0)
    r = alm.retarget(p, alm.Config())
    assert r.status == "ok", r.message
    assert "static torque" in r.message and "j0" in r.message
    assert r.log["static_reference"]["max_gravity_torque_ratio"] == pytest.approx(8.2548 / 6.0, rel=1e-3)
    plan = check_plan(p.model, p.limits, r.motion)
    assert 0.98 <= plan.max_torque_ratio <= 1.005 and plan.max_position_violation_rad <= 1e-6
    hold = r.motion.sample(r.motion.frame_times[100:300]).q[:, 0]
    assert hold.max() < 0.9  # far from 1.0: asin(6 / 9.81) = 0.66 plus what swinging buys
    outer = r.log["outer"]
    assert outer[-1]["psi"] <= alm.Config().feas_tol
    first = [o["sigma"] for o in outer if o["refinement"] == 0]  # eq. (16) within the first solve
    assert first[0] == alm.Config().sigma0
    assert all(b == min(a * 10, alm.Config().sigma_bar) for a, b in zip(first, first[1:], strict=False))


def test_speed_limit_retimes_and_holds_everywhere():
    q_ref = hold_profile(1.5, ramp_s=0.5, hold_s=0.5)  # peaks at 5.6 rad/s
    p = pendulum_problem(q_ref, 100.0, tau_max=100.0, qd_max=2.0)
    r = alm.retarget(p, alm.Config())
    assert r.status == "ok", r.message
    assert r.log["algorithm1_stretch"] > 1.5
    assert r.log["time_stretch"] > r.log["algorithm1_stretch"]  # plus the lead-in/out
    plan = check_plan(p.model, p.limits, r.motion)
    assert plan.max_velocity_ratio <= 0.995 + 1e-9  # exact: the derivative's control polygon


def test_position_bounds_hold_between_samples():
    q_ref = hold_profile(1.2)
    p = pendulum_problem(q_ref, 100.0, tau_max=100.0, q_bounds=(-1.0, 0.8))
    r = alm.retarget(p, alm.Config())
    assert r.status == "ok", r.message
    t = np.linspace(r.motion.t_start, r.motion.t_end, 20001)
    q = r.motion.sample(t).q
    assert q.max() <= 0.8 + 1e-9 and q.max() > 0.79


def _solver(problem, cfg, rng):
    t_end = problem.duration_s + 1.0
    knots = bspline.uniform_knots(t_end, cfg.knot_dt)
    m = bspline.n_intervals(knots)
    lim = problem.limits
    s = alm._Solver(problem, cfg, knots, 0.5 + problem.times, np.linspace(0, t_end, 3 * m + 1), lim.q_min, lim.q_max)
    s.set_bounds_x()
    nf = s.nc - 2 * bspline.N_FIXED
    x = np.tile(problem.q_start, nf) + 0.6 * rng.standard_normal(nf * problem.n_joints)
    nc, J = len(s.cons.times), problem.n_joints
    lam = (rng.uniform(0, 1, (2, nc, J)), rng.uniform(0, 1, (2, s.nc - 1, J)), rng.uniform(0, 1, (2, len(x))))
    return s, x, lam


def test_analytic_gradient_equals_finite_differences():
    """Two-link pendulum, keypoint term on, torque/speed/position rows active: the chained analytic
    gradient (RNEA derivatives x basis, eq. 24) against central differences of the merit, and
    against the same chain fed by finite-difference derivatives (gradient="fd")."""
    rng = np.random.default_rng(0)
    t = np.arange(120) / 60.0
    q_ref = np.stack([0.8 * np.sin(2 * t), 0.6 * np.cos(3 * t) - 0.6], axis=1)
    p = pendulum_problem(q_ref, 60.0, tau_max=8.0, qd_max=3.0, n_links=2, sigma=2.0, q_bounds=(-1.0, 1.0))
    cfg = alm.Config(knot_dt=0.1)
    s, x, lam = _solver(p, cfg, rng)
    rho = 30.0
    merit, _, g, grad, _ = s.evaluate(x, lam, rho, True)
    # every family active (the fourth, self-collision, has no rows: the pendulum has no geometry)
    assert all(((gi + li / rho) > 0).sum() > 0 for gi, li in zip(g[:3], lam, strict=True)) and g[3].size == 0
    h = 1e-6
    idx = rng.choice(len(x), 30, replace=False)
    fd = []
    for i in idx:
        e = np.zeros_like(x)
        e[i] = h
        fd.append((s.evaluate(x + e, lam, rho, False)[0] - s.evaluate(x - e, lam, rho, False)[0]) / (2 * h))
    fd = np.array(fd)
    assert np.abs(grad[idx] - fd).max() <= 1e-5 * np.abs(fd).max()
    s_fd = alm._Solver(p, dataclasses.replace(cfg, gradient="fd"), s.knots, s.frames.times, s.cons.times, s.lo, s.hi)
    s_fd.set_bounds_x()
    grad_fd = s_fd.evaluate(x, lam, rho, True)[3]
    assert np.abs(grad_fd - grad).max() <= 1e-5 * np.abs(grad).max()
    assert s_fd.stats["fd_rnea"] > 0 and s.stats["rnea_derivatives"] > 0


def test_fd_gradient_mode_solves_the_same_problem():
    p = pendulum_problem(hold_profile(1.0, hold_s=1.0), 100.0, tau_max=6.0)
    ra = alm.retarget(p, alm.Config())
    rf = alm.retarget(p, alm.Config(gradient="fd"))
    assert ra.status == rf.status == "ok"
    assert rf.log["gradient"] == "fd" and rf.log["pinocchio_calls"]["fd_rnea"] > 0
    assert rf.log["objective"] == pytest.approx(ra.log["objective"], rel=1e-3)


def test_certification_catches_a_planted_inter_sample_violation():
    """One torque sample per knot interval and no refinement: the solver meets the limit at its
    samples, the 1 kHz check finds the overshoot between them, and the result is not ok. With
    refinement the violating instants join the grid and the re-solve is certified."""
    q_ref = hold_profile(1.0, ramp_s=0.4, hold_s=0.6)
    p = pendulum_problem(q_ref, 100.0, tau_max=6.0)
    coarse = alm.Config(knot_dt=0.1, constraint_per_knot=1, max_refinements=0)
    r0 = alm.retarget(p, coarse)
    assert r0.log["outer"][-1]["psi"] <= coarse.feas_tol  # converged on its own samples...
    assert r0.log["refinements"][0]["dense_torque_ratio"] > 1.005  # ...yet over the limit between them
    assert r0.status != "ok"
    r1 = alm.retarget(p, dataclasses.replace(coarse, max_refinements=6))
    assert r1.status == "ok", r1.message
    assert len(r1.log["refinements"]) > 1
    assert r1.log["constraint_samples"] > r0.log["constraint_samples"]
    independent = check_plan(p.model, p.limits, r1.motion)
    assert independent.max_torque_ratio <= 1.005
    # certified by the independent plan check itself (no fall-back to the solver's own check)
    cert = r1.log["certification"]
    assert cert["checker"] == "bench.plancheck.check_plan" and cert["passed"]
    assert cert["max_torque_ratio"] == independent.max_torque_ratio


def test_rest_posture_beyond_the_motor_is_infeasible_with_the_joint_named():
    p = pendulum_problem(hold_profile(0.2), 100.0, tau_max=3.0, q_rest=[1.2])  # needs 9.2 N m at rest
    r = alm.retarget(p, alm.Config())
    assert r.status == "infeasible"
    assert "j0" in r.message


@pytest.mark.parametrize("robot_name", ["talos", "g1"])
def test_batch_kinematics_equals_pinocchio(robot_name):
    """The batched keypoint kinematics against pinocchio's FK and frame Jacobians, real robots."""
    from bench.robots import load_robot

    robot = load_robot(robot_name)
    m = robot.upper_model
    d = m.createData()
    fids = [m.getFrameId(f) for f in robot.keypoint_frames.values()]
    kin = alm.BatchKinematics.make(m, fids)
    assert kin is not None
    q = np.random.default_rng(3).uniform(m.lowerPositionLimit, m.upperPositionLimit, (7, m.nq))
    P, Jp = kin(q, True)
    P0, _ = kin(q, False)
    np.testing.assert_array_equal(P, P0)
    for i in range(len(q)):
        pin.computeJointJacobians(m, d, q[i])
        for k, fid in enumerate(fids):
            np.testing.assert_allclose(P[i, k], pin.updateFramePlacement(m, d, fid).translation, atol=1e-12)
            jac = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
            np.testing.assert_allclose(Jp[i, 3 * k : 3 * k + 3], jac, atol=1e-12)
