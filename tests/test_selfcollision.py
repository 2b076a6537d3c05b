"""Self-collision: signed distances and their gradients, the pair list both judges share, the
plan check's figures, and alm's constraint on a two-link arm built to hit an obstacle."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

from bench import selfcollision as sc
from bench.plancheck import check_plan
from bench.robots import load_robot
from bench.robots.mjcf import body_distance
from methods import alm
from tests.test_alm import pendulum_problem


@pytest.fixture(scope="module")
def g1():
    robot = load_robot("g1")
    return robot, sc.for_robot(robot)


def _near_posture(robot, rng):
    """The rest posture with the arms swung in towards the body and the thighs."""
    q = robot.upper_rest_q.copy()
    names = list(robot.upper_joint_names)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        q[names.index(f"{side}_shoulder_roll_joint")] = sign * -0.05
        q[names.index(f"{side}_elbow_joint")] = 0.3
        q[names.index(f"{side}_shoulder_pitch_joint")] = 0.1
    return q + 0.05 * rng.standard_normal(len(q))


def test_distance_gradient_matches_finite_differences(g1):
    """Witness points x frame Jacobians against central differences of the signed distance, on the
    G1's convex hulls: pairs apart (GJK) and penetrating (EPA)."""
    robot, col = g1
    rng = np.random.default_rng(1)
    q = _near_posture(robot, rng)
    d = col.distances(q).distance
    pairs = np.argsort(d)[:8]
    assert d[pairs[0]] < 0 < d[pairs[-1]]  # both kinds in the set
    res = col.distances(q, pairs, gradient=True)
    h = 1e-5
    fd = np.empty_like(res.gradient)
    for j in range(len(q)):
        e = np.zeros_like(q)
        e[j] = h
        fd[:, j] = (col.distances(q + e, pairs).distance - col.distances(q - e, pairs).distance) / (2 * h)
    scale = np.abs(fd).max(axis=1, keepdims=True)
    assert (scale > 0.05).sum() >= 5  # most pairs move with the arms (two wrist pairs hardly do)
    assert np.all(np.abs(res.gradient - fd) <= 1e-6 + 2e-3 * scale)


def test_pair_list_agrees_with_mujoco(g1):
    """Pinocchio's geometry pairs, by body, are exactly MuJoCo's colliding body pairs; and where a
    pair comes close, both compute the same distance (both collide convex hulls)."""
    robot, col = g1
    pin_pairs = {tuple(sorted((col.body[a], col.body[b]))) for a in range(len(col.body)) for b in range(a)}
    pin_pairs = {p for p in pin_pairs if p[0] != p[1]} & col.all_pairs
    assert pin_pairs == sc.mujoco_pairs(robot) == col.all_pairs
    excluded = {tuple(sorted(p)) for p in robot.spec.mujoco.exclude_unreachable + robot.spec.mujoco.exclude_held}
    assert excluded and not excluded & col.all_pairs  # the TOML's exclusions are out of both
    moving = {col.pair_names[k] for k in range(col.n_pairs)}
    assert "left_hip_roll_link|left_wrist_yaw_link" in moving and "pelvis|right_wrist_yaw_link" in moving
    # distances: pinocchio (least over the pair's geometries) against mj_geomDistance
    import mujoco

    q = _near_posture(robot, np.random.default_rng(2))
    d = col.distances(q).distance
    model = robot.mj_model()
    data = mujoco.MjData(model)
    data.qpos[:] = robot.mj.standing_qpos
    for j, v in zip(robot.upper_joint_names, q, strict=True):
        data.qpos[robot.mj.qpos_adr[j]] = v
    mujoco.mj_kinematics(model, data)
    by_body: dict[str, float] = {}
    for k, name in enumerate(col.pair_names):
        by_body[name] = min(by_body.get(name, np.inf), d[k])
    close = [n for n, v in by_body.items() if v < 0.02]
    assert len(close) >= 3
    for name in close:
        a, b = (model.body(x).id for x in name.split("|"))
        assert body_distance(model, data, a, b) == pytest.approx(by_body[name], abs=1.5e-3), name


def test_check_is_the_brute_force_answer(g1):
    """The bounded walk finds the same least distance and penetrating share as every pair at every
    sample, with far fewer exact distances."""
    robot, col = g1
    t = np.linspace(0.0, 1.0, 160)
    q0, q1 = robot.upper_rest_q, _near_posture(robot, np.random.default_rng(3))
    q = q0 + (q1 - q0) * (0.5 - 0.5 * np.cos(2 * np.pi * t))[:, None]
    brute = np.array([col.distances(x).distance for x in q])
    got = col.check(q)
    assert brute.min() <= got.min_distance_m <= brute.min() + 2e-3  # within the check's tolerance
    assert got.colliding_fraction == pytest.approx(np.mean(brute.min(axis=1) < 0), abs=1e-9)
    assert 0 < got.colliding_fraction < 1 and got.narrow_calls < 0.25 * brute.size
    assert got.pair == col.pair_names[int(np.argmin(brute.min(axis=0)))]


def test_start_postures_are_separated(g1):
    """`separate` moves a colliding posture out to the clearance, within the joint bounds."""
    robot, col = g1
    q = _near_posture(robot, np.random.default_rng(1))
    assert col.distances(q).distance.min() < 0
    lim = robot.limits
    out = col.separate(q, 0.01, lim.q_min, lim.q_max)
    d = col.distances(out).distance
    assert np.all(d >= col.clearance(0.01) - 1e-4)
    assert np.all((out >= lim.q_min) & (out <= lim.q_max)) and np.abs(out - q).max() < 0.5


# --- a two-link arm swung through an obstacle --------------------------------------------------
def _arm_problem():
    """Two links (0.5 m each, hanging along -z, hinges about y); a 5 cm ball on the tip; a 10 cm
    ball fixed to the base on the tip's arc at q0 = 0.6 rad. The reference swings q0 to 1.2 rad
    and back with the elbow straight: the tip goes through the ball."""
    fps = 50.0
    r = np.arange(int(1.5 * fps)) / (1.5 * fps)
    swing = 1.2 * (10 * r**3 - 15 * r**4 + 6 * r**5)
    q0 = np.concatenate([swing, swing[::-1]])
    q_ref = np.stack([q0, np.zeros_like(q0)], axis=1)
    p = pendulum_problem(q_ref, fps, tau_max=300.0, qd_max=6.0, n_links=2, q_bounds=(-2.5, 2.5))
    model = p.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.array([0.6, 0.0]))
    obstacle = data.oMf[model.getFrameId("tip")].translation.copy()
    gm = pin.GeometryModel()
    gm.addGeometryObject(pin.GeometryObject("ball", 0, pin.SE3(np.eye(3), obstacle), coal.Sphere(0.10)))
    tip = pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.5]))
    gm.addGeometryObject(pin.GeometryObject("tip", model.getJointId("j1"), tip, coal.Sphere(0.05)))
    col = sc.SelfCollision(model, gm, ["base", "l1"], {("base", "l1")}, rest=np.zeros(2))
    return p, col


def test_alm_constraint_avoids_the_obstacle():
    """Unconstrained, the plan drives the tip 15 cm into the ball; with the constraint it keeps
    d_min from it (checked at 1 kHz), the run is `ok`, and the tip still swings past the ball."""
    import dataclasses

    p, col = _arm_problem()
    free = alm.retarget(p, alm.Config(knot_dt=0.08))
    assert check_plan(p.model, p.limits, free.motion, collision=col).min_self_distance_m < -0.1
    p = dataclasses.replace(p, collision=col)
    # the constraint itself: the reference not separated first (it would jump across the ball's
    # centre here, bench/selfseparate.py's limit)
    res = alm.retarget(p, alm.Config(knot_dt=0.08, self_collision=True, separate_reference=False))
    assert res.status == "ok", res.message
    plan = check_plan(p.model, p.limits, res.motion, collision=col)
    assert plan.min_self_distance_m >= 0.0 and plan.self_collision_fraction == 0.0
    assert plan.min_self_distance_m < 0.012  # at the bound (d_min at the samples), not far off
    q = res.motion.sample(np.linspace(res.motion.t_start, res.motion.t_end, 400)).q
    assert q[:, 0].max() > 1.0 and np.abs(q[:, 1]).max() > 0.2  # past the ball, the elbow bent
    assert res.log["collision_rows"] > 0 and res.log["certification"]["min_self_distance_m"] >= 0.0


# --- a collision-free reference (bench.selfseparate) ---------------------------------------------
def test_separated_frames_clear_every_pair_without_a_step(g1):
    """Frames sliding from the rest posture into the thighs and torso: every pair ends at least its
    target apart, frames that were clear stay as they were, the joints stay in their bounds, and the
    correction grows continuously (frame-to-frame steps like the input's, but for one)."""
    from bench.selfseparate import separate_frames

    robot, col = g1
    lim = robot.limits
    q0, q1 = robot.upper_rest_q, _near_posture(robot, np.random.default_rng(4))
    s = np.linspace(0.0, 1.0, 30)
    q = q0 + (q1 - q0) * s[:, None]
    target = np.minimum(col.clearance(0.01) + 0.005, 0.75 * np.maximum(col.rest_distance, 0.0))
    before = np.array([col.distances(x).distance for x in q])
    assert before.min() < -0.01  # the last frames collide
    out = separate_frames(col, q, target, lim.q_min, lim.q_max, np.ones(len(q0)))
    after = np.array([col.distances(x).distance for x in out.q])
    assert np.all(after >= target - 2e-4)
    clear = np.all(before >= target, axis=1)
    assert clear.any() and np.array_equal(out.q[clear], q[clear])
    assert np.all((out.q >= lim.q_min - 1e-12) & (out.q <= lim.q_max + 1e-12))
    step_in, step_out = np.abs(np.diff(q, axis=0)).max(), np.abs(np.diff(out.q, axis=0)).max()
    # the correction grows with the penetration; where another pair comes in with another normal it
    # can turn (one step of up to the 0.2 rad step clip: bench.selfseparate's known limit)
    steps = np.abs(np.diff(out.q, axis=0)).max(axis=1)
    assert np.sum(steps > 1.5 * step_in) <= 1 and step_out <= step_in + 0.2 + 1e-9, steps
    assert out.moved_frames == int((~clear).sum()) and out.worst_m >= -1e-4


def test_alm_plan_of_a_walking_clip_is_collision_free(clips_dir):
    """The first 3 s of a walk on the G1: the arms swing into the thighs in q_c and in alm's plan
    without the constraint; with it (q_c separated first, then the rows) the plan is `ok` and clear
    at 1 kHz by the independent check, the rest postures too, and it still follows the clip."""
    from bench.clips import load_clip
    from bench.plancheck import fidelity
    from bench.reference import build_problem

    robot = load_robot("g1")
    human = load_clip(clips_dir / "cmu_09_12_walk_fwd_back_sideways.bvh").window(0.0, 3.0)
    p = build_problem(human, robot)
    free = alm.retarget(p, alm.Config())
    assert check_plan(p.model, p.limits, free.motion, collision=p.collision).min_self_distance_m < -0.01
    res = alm.retarget(p, alm.Config(self_collision=True))
    assert res.status == "ok", res.message
    plan = check_plan(p.model, p.limits, res.motion, collision=p.collision)
    assert plan.min_self_distance_m >= 0.0 and plan.self_collision_fraction == 0.0
    sep = res.log["separated_reference"]
    assert sep["moved_frames"] > 0 and sep["worst_left_m"] >= -1e-4
    q = res.motion.sample(np.array([res.motion.t_start, res.motion.t_end])).q
    assert p.collision.distances(q[0]).distance.min() >= 0 and p.collision.distances(q[1]).distance.min() >= 0
    # the bound on fidelity (<= 1.1x unconstrained alm's joint RMSE): 0.76x when written
    # (1.67x with the inertia-weighted, 5 mm separation before it)
    assert fidelity(p, res.motion).joint_rmse_rad <= 1.1 * fidelity(p, free.motion).joint_rmse_rad


# --- the bounds that spare exact distances ---------------------------------------------------------
def test_segment_distance_is_the_sampled_minimum():
    """Closest points of two segments (batched, zero-length and parallel ones too) against the least
    distance over a fine sampling of both."""
    rng = np.random.default_rng(5)
    a0, a1, b0, b1 = (rng.standard_normal((60, 3)) for _ in range(4))
    a1[:20] = a0[:20]  # points
    b1[10:30] = b0[10:30]
    b1[30:50] = b0[30:50] + 0.7 * (a1[30:50] - a0[30:50])  # parallel
    got = sc.segment_distance(a0, a1, b0, b1)
    s = np.linspace(0.0, 1.0, 201)[:, None]
    sampled = np.array(
        [
            np.linalg.norm((p + s * (q - p))[:, None] - (u + s * (v - u))[None], axis=-1).min()
            for p, q, u, v in zip(a0, a1, b0, b1, strict=True)
        ]
    )
    assert np.all(got <= sampled + 1e-12) and np.all(got >= sampled - 2e-2) and np.mean(sampled - got) < 3e-3


def test_bounds_are_below_the_exact_distance(g1):
    """The bounding spheres and capsules never claim more room than the convex hulls have: every
    pair's bound is at most its exact distance where apart, and negative where the hulls overlap;
    the capsules are tighter than the spheres."""
    robot, col = g1
    rng = np.random.default_rng(6)
    q = np.stack([_near_posture(robot, rng) for _ in range(12)])
    exact = np.array([col.distances(x).distance for x in q])
    lb = col.lower_bounds(q, capsules_below=np.inf)
    rb = col.row_bounds(np.repeat(q, col.n_pairs, axis=0), np.tile(np.arange(col.n_pairs), len(q))).reshape(lb.shape)
    for bound in (lb, rb):
        apart = exact >= 0
        assert np.all(bound[apart] <= exact[apart] + 1e-6)
        assert np.all(bound[~apart] < 1e-9) and (~apart).sum() > 5
    near = exact < 0.05
    sphere = col.lower_bounds(q, capsules_below=-np.inf)  # the spheres alone
    assert np.mean(exact[near] - lb[near]) < 0.6 * np.mean(exact[near] - sphere[near])


def test_pair_levers_bound_how_far_a_distance_moves(g1):
    """|d(q + dq) - d(q)| <= |dq| . levers for every pair, steps in the joints both bodies hang from
    (left out of the levers) included: they move the pair rigidly."""
    robot, col = g1
    rng = np.random.default_rng(7)
    L = col.pair_levers()
    q = _near_posture(robot, rng)
    d0 = col.distances(q).distance
    apart = d0 > 0.005  # EPA's depths are not a smooth function: the bound is for distances
    for _ in range(6):
        dq = 0.03 * rng.standard_normal(len(q))
        d1 = col.distances(q + dq).distance
        assert np.all(np.abs(d1 - d0)[apart] <= np.abs(dq) @ L.T[:, apart] + 1e-7)
    waist = [i for i, n in enumerate(robot.upper_joint_names) if "waist" in n or "torso" in n]
    assert waist and np.any(L[:, waist] == 0.0)  # e.g. hand against torso: the waist carries both


def test_sign_only_check_and_moving_bounds(g1):
    """check(tol=inf) finds the same penetrating share as every pair at every sample; DistanceBounds
    after a move returns exactly the pairs closer than the threshold (exact)."""
    robot, col = g1
    t = np.linspace(0.0, 1.0, 120)
    q0, q1 = robot.upper_rest_q, _near_posture(robot, np.random.default_rng(3))
    q = q0 + (q1 - q0) * (0.5 - 0.5 * np.cos(2 * np.pi * t))[:, None]
    brute = np.array([col.distances(x).distance for x in q])
    got = col.check(q, tol=np.inf)
    assert got.colliding_fraction == pytest.approx(np.mean(brute.min(axis=1) < 0), abs=1e-9)
    assert got.min_distance_m < 0 and got.narrow_calls < 0.1 * brute.size
    bounds = sc.DistanceBounds(col, q[::10])
    bounds.below(np.arange(len(q[::10])), 0.02)
    bounds.move(np.arange(len(q[5::10])), q[5::10])
    rows, pairs, d = bounds.below(np.arange(len(q[5::10])), 0.02)
    want = np.argwhere(brute[5::10] < 0.02)
    assert sorted(zip(rows.tolist(), pairs.tolist(), strict=True)) == sorted(map(tuple, want.tolist()))
    assert np.allclose(d, brute[5::10][rows, pairs], atol=1e-9)
