"""methods/alm_zmp.py and bench/wholebody*.py: the whole-body ZMP rows' derivatives against finite
differences, and a lean the upper body alone would tip over on, which alm_zmp keeps inside."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BSpline

import methods
from bench.errors import BadInput
from bench.ik import Keypoints
from bench.motion import load_motion, save_motion
from bench.planzmp import plan_zmp
from bench.problem import Problem
from bench.robots import load_robot
from bench.wholebody import legs_from_file
from bench.wholebodycheck import check_whole_body, pelvis_spline, plan_check
from methods import alm_zmp


def leaning_problem(robot, lean=0.45, arms=-1.4, hold_s=1.0, fps=30.0) -> Problem:
    """G1 bends forward at the waist with both arms reaching forward (in 0.4 s, then holds)."""
    names = robot.upper_joint_names
    rest = np.asarray(robot.upper_rest_q, float)
    target = rest.copy()
    target[names.index("waist_pitch_joint")] = lean
    for side in ("left", "right"):
        target[names.index(f"{side}_shoulder_pitch_joint")] = arms
        target[names.index(f"{side}_elbow_joint")] = 0.2
    t = np.arange(0, hold_s + 1e-9, 1 / fps)
    s = np.clip(t / (0.4 * hold_s), 0, 1)
    q = rest + (s * s * (3 - 2 * s))[:, None] * (target - rest)
    frames = tuple(robot.keypoint_frames[k] for k in ("head", "right_hand", "left_hand"))
    return Problem(
        robot=robot.name,
        clip="lean",
        model=robot.upper_model,
        joint_names=tuple(names),
        limits=robot.limits,
        times=t,
        q_ref=q,
        keypoint_frames=frames,
        keypoints_ref=Keypoints(robot.upper_model, frames).trajectory(q),
        sigma=10.0,
        q_start=q[0],
        q_end=q[-1],
    )


@pytest.fixture(scope="module")
def g1():
    return load_robot("g1")


@pytest.fixture(scope="module")
def solved(g1):
    problem = leaning_problem(g1)
    out = {}
    for name in ("alm", "alm_zmp"):
        m = methods.get(name)
        out[name] = m.retarget(problem, methods.make_config(m, ["knot_dt=0.1"]))
    return problem, out


def _solver(g1):
    problem = leaning_problem(g1)
    cfg = alm_zmp.Config(knot_dt=0.1)
    q_clip, _, frame_times, _, lead_out = alm_zmp._time_axis(problem, cfg)
    solver, x, _, _ = alm_zmp._setup(problem, g1, cfg, q_clip, frame_times, lead_out)
    return solver, x


def test_zmp_rows_derivatives_equal_finite_differences(g1):
    """d(ZMP rows, floor force, upper torques)/d(spline value, rate, acceleration) at samples with
    the pelvis displaced and the upper body moving, against central differences of the same rows
    computed from scratch (legs by inverse kinematics), the pelvis at rest and moving."""
    solver, _ = _solver(g1)
    rng = np.random.default_rng(4)
    J, n = solver.J, 3
    z0 = np.tile(np.r_[g1.upper_rest_q, 0.0, 0.0, 0.0], (n, 1))
    z0[:, :J] += 0.2 * rng.standard_normal((n, J))
    z0[:, J:] = 0.03 * rng.standard_normal((n, 3))
    z1 = np.c_[2.0 * rng.standard_normal((n, J)), np.zeros((n, 3))]
    z2 = np.c_[10.0 * rng.standard_normal((n, J)), np.zeros((n, 3))]
    rows = solver.rows.R
    nJ = solver.nJ

    def analytic(z0, z1, z2):
        body = solver.body
        legs = body.legs(z0[:, J:], z1[:, J:], z2[:, J:])
        Q, V, A = body.states((z0[:, :J], z1[:, :J], z2[:, :J]), (z0[:, J:], z1[:, J:], z2[:, J:]), legs)
        tau, _ = body.inverse_dynamics(Q, V, A)
        D = solver.h_derivatives(np.arange(n), Q, V, A, tau, legs, None)
        return [np.einsum("rh,nhj->nrj", rows, d) for d in D]

    def numeric(z0, z1, z2, eps=1e-6):
        out = []
        for nu in range(3):
            d = np.empty((n, len(rows), nJ))
            for j in range(nJ):
                zp, zm = [z.copy() for z in (z0, z1, z2)], [z.copy() for z in (z0, z1, z2)]
                zp[nu][:, j] += eps
                zm[nu][:, j] -= eps
                d[:, :, j] = (solver.h_at(*zp) - solver.h_at(*zm)) @ rows.T / (2 * eps)
            out.append(d)
        return out

    E, L = len(solver.rows.zrows.b), solver.rows.L
    zmp = slice(J, J + E + 1)  # the ZMP edge rows and the floor force row
    legs_tau = slice(J + E + 1 + 2 * L, None)  # the leg torques (corner split included)
    for a, b in zip(analytic(z0, z1, z2), numeric(z0, z1, z2), strict=True):
        scale = np.abs(b).max()
        assert np.abs(a - b).max() <= 1e-5 * scale
        assert np.abs(a[:, zmp] - b[:, zmp]).max() <= 1e-5 * np.abs(b[:, zmp]).max()
        assert np.abs(a[:, legs_tau] - b[:, legs_tau]).max() <= 1e-5 * np.abs(b[:, legs_tau]).max()
    z1[:, J:] = 0.05 * rng.standard_normal((n, 3))  # the pelvis moving at 5 cm/s, 0.5 m/s^2
    z2[:, J:] = 0.5 * rng.standard_normal((n, 3))
    for a, b in zip(analytic(z0, z1, z2), numeric(z0, z1, z2), strict=True):
        assert np.abs(a - b).max() <= 1e-5 * np.abs(b).max()
        assert np.abs(a[:, zmp] - b[:, zmp]).max() <= 1e-5 * np.abs(b[:, zmp]).max()
        assert np.abs(a[:, legs_tau] - b[:, legs_tau]).max() <= 1e-5 * np.abs(b[:, legs_tau]).max()
    # the floor's split left out at a sample (`split`): every other row there, and every row of the
    # other samples, unchanged
    body = solver.body
    legs = body.legs(z0[:, J:], z1[:, J:], z2[:, J:])
    st = body.states((z0[:, :J], z1[:, :J], z2[:, :J]), (z0[:, J:], z1[:, J:], z2[:, J:]), legs)
    tau, _ = body.inverse_dynamics(*st)
    full = solver.h_derivatives(np.arange(n), *st, tau, legs, None)
    part = solver.h_derivatives(np.arange(n), *st, tau, legs, None, split=np.array([True, False, True]))
    for f, q in zip(full, part, strict=True):
        np.testing.assert_allclose(q[[0, 2]], f[[0, 2]], rtol=0, atol=1e-9 * np.abs(f).max())
        np.testing.assert_allclose(q[1, : J + 6 + 2 * L], f[1, : J + 6 + 2 * L], rtol=0, atol=1e-9 * np.abs(f).max())


def test_merit_gradient_equals_finite_differences(g1):
    """The whole merit (tracking, pelvis terms, active ZMP / torque / leg rows through the spline
    basis) at the initial guess, whose pelvis is at rest, along random directions."""
    solver, x = _solver(g1)
    rho = 1e3
    g = solver.evaluate(x, [0] * (len(solver.rows.sizes) + 2), rho, False)[2]
    lam = [np.abs(gi) * 0 + 1.0 for gi in g]  # every row active
    _, _, _, grad, _ = solver.evaluate(x, lam, rho, True)
    rng = np.random.default_rng(1)
    for _ in range(2):
        d = rng.standard_normal(len(x)) * 1e-3
        eps = 1e-4
        fp = solver.evaluate(x + eps * d, lam, rho, False)[0]
        fm = solver.evaluate(x - eps * d, lam, rho, False)[0]
        fd = (fp - fm) / (2 * eps)
        assert abs(fd - grad @ d) <= 1e-4 * abs(fd) + 1e-9


def test_a_lean_that_tips_alm_stays_inside_with_alm_zmp(g1, solved):
    problem, res = solved
    plan = res["alm"].motion
    t = np.linspace(plan.t_start, plan.t_end, 800)
    s = plan.sample(t)
    assert res["alm"].status == "ok"  # within every joint limit ...
    assert plan_zmp(g1, t, s.q, s.qd, s.qdd).min_margin_m < -0.05  # ... and its ZMP leaves the soles
    r = res["alm_zmp"]
    assert r.status == "ok", r.message
    pelvis = BSpline(r.motion.extras["pelvis_spline_knots"], r.motion.extras["pelvis_spline_coefs"], 4)
    chk, _ = check_whole_body(g1, r.motion, pelvis, 1000.0)  # independent of the solver's rows
    assert chk.zmp_min_margin_m >= 0.010
    assert chk.max_torque_ratio <= 1.005 and chk.max_velocity_ratio <= 1.005
    assert chk.max_position_violation_rad <= 1e-6 and chk.foot_error_max <= 1e-6
    assert np.abs(r.motion.extras["pelvis_offset"][:, 0]).max() > 0.01  # it balanced by moving the pelvis


def test_motion_file_holds_the_legs_and_the_pelvis(g1, solved, tmp_path):
    _, res = solved
    motion = res["alm_zmp"].motion
    s = motion.sample(motion.frame_times)
    path = save_motion(tmp_path / "m.npz", motion, np.zeros_like(s.q))
    _, raw = load_motion(path)
    L = len(g1.leg_joint_names)
    T = len(raw["times"])
    assert tuple(raw["leg_joint_names"]) == g1.leg_joint_names
    for key, shape in (("legs_q", (T, L)), ("legs_tau", (T, L)), ("pelvis_pos", (T, 3)), ("pelvis_quat_wxyz", (T, 4))):
        assert raw[key].shape == shape
    legs = legs_from_file(g1, raw)(raw["times"])
    np.testing.assert_allclose(legs.q, raw["legs_q"], atol=1e-8)
    np.testing.assert_allclose(legs.offset, raw["pelvis_offset"], atol=1e-12)
    np.testing.assert_allclose(raw["pelvis_quat_wxyz"][0], [1, 0, 0, 0], atol=1e-9)  # upright
    loaded, _ = load_motion(path)  # the plan check of the pipeline sees a reloaded file as whole-body too
    pc = plan_check(g1, loaded, 1000.0)  # the check never runs below 1 kHz
    assert pc is not None and pc.max_torque_ratio <= 1.005 and pc.worst_torque_joint in g1.joint_names
    assert plan_check(g1, res["alm"].motion) is None  # an upper-body plan: bench.plancheck's job
    from bench.importers import load_motion_file  # the check and replay commands' reader keeps them too

    imported = load_motion_file(path, robot="g1").motion
    np.testing.assert_array_equal(pelvis_spline(imported).c, pelvis_spline(motion).c)


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_leg_torques_equal_the_replays_feed_forward(name):
    """bench.wholebody's leg torques (corner Jacobians from the feet's, batched split) against the
    replay's leg feed-forward for the same moving pelvis and legs (pinocchio corner Jacobians)."""
    replay = pytest.importorskip("bench.replay")
    from bench.balance import LegMotion
    from bench.wholebody import StandingBody

    robot = load_robot(name)
    body = StandingBody(robot)
    J, T = len(robot.upper_joint_names), 4
    rng = np.random.default_rng(2)
    up = (
        np.asarray(robot.upper_rest_q) + 0.2 * rng.standard_normal((T, J)),
        rng.standard_normal((T, J)),
        5 * rng.standard_normal((T, J)),
    )
    pel = (0.01 * rng.standard_normal((T, 3)), 0.1 * rng.standard_normal((T, 3)), rng.standard_normal((T, 3)))
    legs = body.legs(*pel)
    assert legs.foot_error.max() < 1e-10
    tau, _ = body.inverse_dynamics(*body.states(up, pel, legs))
    ref = replay.leg_feed_forward(robot, *up, every=1, legs=LegMotion(*pel, legs.q, legs.qd, legs.qdd))
    np.testing.assert_allclose(body.leg_torques(tau, legs), ref, atol=1e-6 * np.abs(ref).max())
    # the NNLS warm-started from any edge set (all, none, a random one) ends at the same split
    for free in (np.ones((T, 8 * len(body.edges)), bool), np.zeros((T, 8 * len(body.edges)), bool)):
        for f in (free, rng.random(free.shape) < 0.5):
            warm, _ = body.leg_torques_warm(tau, legs, f)
            np.testing.assert_allclose(warm, ref, atol=1e-6 * np.abs(ref).max())


def test_bad_settings_and_an_unbalanced_rest_posture(g1):
    with pytest.raises(BadInput):
        alm_zmp._check_config(alm_zmp.Config(zmp_margin_m=0.005))  # under the certified 10 mm
    problem = leaning_problem(g1, lean=0.5, arms=-1.4)  # ends 12 mm from the soles' edge, pelvis at standing
    r = methods.get("alm_zmp").retarget(problem, alm_zmp.Config(knot_dt=0.1, pelvis_box_m=0.002))
    assert r.status == "infeasible" and "end rest posture's ZMP" in r.message and r.motion is not None


def test_a_rest_posture_past_the_margin_is_balanced_by_the_pelvis(g1, solved):
    """bench.wholebody.balanced_rest: the lean that ends 12 mm from the soles' edge gets a pelvis
    offset that puts its centre of mass (pinocchio, full model, the legs' IK checked) 20 mm inside;
    a posture already inside keeps the pelvis home. The replay's timeline blends the pelvis from
    standing to that offset (rest to rest) while the upper body moves to its start posture."""
    import dataclasses

    import pinocchio as pin

    from bench.planzmp import hull_margin
    from bench.replay import replay_model, timeline
    from bench.wholebody import StandingBody, balanced_rest, timeline_legs

    body = StandingBody(g1)
    problem = leaning_problem(g1, lean=0.5, arms=-1.4)
    rb = balanced_rest(body, problem.q_end, 0.02, 0.15)
    assert rb.offset[0] < -0.005 and rb.offset[2] == 0.0  # the hips go back
    zero = np.zeros((1, 3))
    legs = body.legs(rb.offset[None], zero, zero)
    assert legs.foot_error.max() < 1e-9
    still = np.zeros((1, len(problem.q_end)))
    Q, _, _ = body.states((problem.q_end[None], still, still), (rb.offset[None], zero, zero), legs)
    com = pin.centerOfMass(body.model, body.model.createData(), Q[0])
    assert hull_margin(com[None, :2], body.hull)[0] == pytest.approx(0.02, abs=1e-5) == pytest.approx(rb.margin_m)
    home = balanced_rest(body, np.asarray(g1.upper_rest_q, float), 0.02, 0.15)
    assert not home.offset.any() and home.margin_m > 0.02
    # a plan starting at that offset: the replay's legs start at standing and reach it, smoothly
    spline = BSpline(np.r_[np.zeros(5), np.ones(5)], np.tile(rb.offset, (5, 1)), 4)
    motion = dataclasses.replace(
        solved[1]["alm"].motion, extras={"pelvis_spline_knots": spline.t, "pelvis_spline_coefs": spline.c}
    )
    rm = replay_model(g1)
    tl = timeline(g1, rm.layout.tracked_joints, motion, rm.dt, 1.0, 1.0, 0.6, 0.5, 0.3)
    lm = timeline_legs(g1, motion, tl)
    assert tl.n_blend > 10 and not lm.offset[0].any()
    np.testing.assert_allclose(lm.offset[tl.n_blend :], np.tile(rb.offset, (tl.steps - tl.n_blend, 1)), atol=1e-12)
    np.testing.assert_allclose(
        np.diff(lm.offset[: tl.n_blend + 1], axis=0) / tl.dt,
        lm.offset_d[1 : tl.n_blend + 1],
        atol=0.02 * np.abs(lm.offset_d).max(),
    )


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_legs_keep_both_feet_still_by_pinocchio(name):
    """bench.wholebody's legs (batched inverse kinematics, K, Jdot v from bench.legkin) checked by
    pinocchio on the full model: each foot at its standing placement, with zero velocity and zero
    (spatial) acceleration, and the batched LOCAL Jacobians equal pinocchio's."""
    import pinocchio as pin

    from bench.wholebody import StandingBody

    robot = load_robot(name)
    body = StandingBody(robot)
    T = 5
    rng = np.random.default_rng(5)
    pel = (0.02 * rng.standard_normal((T, 3)), 0.2 * rng.standard_normal((T, 3)), 2.0 * rng.standard_normal((T, 3)))
    legs = body.legs(*pel)
    J = len(robot.upper_joint_names)
    up = (np.tile(robot.upper_rest_q, (T, 1)), rng.standard_normal((T, J)), rng.standard_normal((T, J)))
    Q, V, A = body.states(up, pel, legs)
    m, d = body.model, body.model.createData()
    for k in range(T):
        pin.forwardKinematics(m, d, Q[k], V[k], A[k])
        pin.computeJointJacobians(m, d, Q[k])
        for f, target, foot in zip(body.wb.foot_frames, body.targets, body.feet, strict=True):
            M = pin.updateFramePlacement(m, d, f)
            assert np.abs(pin.log6(M.actInv(target)).vector).max() < 1e-9
            assert np.abs(pin.getFrameVelocity(m, d, f, pin.LOCAL).vector).max() < 1e-9
            assert np.abs(pin.getFrameAcceleration(m, d, f, pin.LOCAL).vector).max() < 1e-8
            Jp = pin.getFrameJacobian(m, d, f, pin.LOCAL)
            Jb = foot.placement(np.r_[Q[k, :7], legs.q[k]][None], body.R).J[0]
            np.testing.assert_allclose(Jb[:, :6], Jp[:, :6], atol=1e-12)
            np.testing.assert_allclose(Jb[:, 6:], Jp[:, body.wb.legs_v[foot.idx_v - 6]], atol=1e-12)


def test_the_replay_follows_a_whole_body_plan(g1, solved):
    """held and wbc take the plan's pelvis and legs (bench.wholebody.timeline_legs), and the
    replay's plan ZMP is the whole body's (the 1 kHz check's), not the upper body's alone."""
    from bench.replay import replay, replay_model, timeline
    from bench.wholebody import timeline_legs

    _, res = solved
    motion = res["alm_zmp"].motion
    rm = replay_model(g1)
    tl = timeline(g1, rm.layout.tracked_joints, motion, rm.dt, 1.0, 1.0, 0.6, 0.5, 0.3)
    legs = timeline_legs(g1, motion, tl)
    k = tl.n_settle + np.arange(0, tl.n_motion, 97)
    np.testing.assert_allclose(legs.offset[k], _pelvis_at(motion, k, tl), atol=1e-12)
    assert timeline_legs(g1, res["alm"].motion, tl) is None
    chk, _ = check_whole_body(g1, motion, pelvis_spline(motion))
    held = replay(g1, motion, controller="held").metrics
    assert held["leg_control_is"].startswith("PD to the plan's legs")
    assert chk.zmp_min_margin_m - 1e-9 <= held["plan_zmp_min_margin_m"] <= chk.zmp_min_margin_m + 0.005
    assert replay(g1, res["alm"].motion, controller="held").metrics["plan_zmp_min_margin_m"] < -0.05
    wbc = replay(g1, motion, controller="wbc").metrics
    assert wbc["plan_zmp_min_margin_m"] == pytest.approx(held["plan_zmp_min_margin_m"])
    assert not wbc["fell"]


def _pelvis_at(motion, k, tl):
    return pelvis_spline(motion)(motion.t_start + (k - tl.n_settle) * tl.dt)


def test_the_pelvis_box_is_cut_to_the_legs_reach():
    """bench.wholebody.reachable_box: Talos reaches every corner of the default 0.15 m box; G1's
    legs do not (its corners (0.15, 0.15, 0) leave the feet), so its box shrinks until they do."""
    from bench.wholebody import StandingBody, reachable_box

    talos, g1 = (StandingBody(load_robot(n)) for n in ("talos", "g1"))
    assert reachable_box(talos, 0.15, 0.02) == 0.15
    b = reachable_box(g1, 0.15, 0.02)
    assert 0.05 < b < 0.15
    zero = np.zeros((2, 3))
    assert g1.legs(np.array([[b, b, 0.02], [-b, -b, -b]]), zero, zero).foot_error.max() < 1e-8
    assert g1.legs(np.array([[0.15, 0.15, 0.0], [0.15, 0.15, 0.0]]), zero, zero).foot_error.max() > 1e-3
