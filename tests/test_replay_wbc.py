"""The replay's controller seam and the closed-loop whole-body controller (`wbc`): standing, a
push that tips the open-loop legs, determinism, one QP against the rigid-body dynamics, and a
controller registered from outside."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from bench.errors import BadInput
from bench.motion import Motion
from bench.replay import controllers, replay, replay_model, resolve_controller
from bench.replay.controllers import Command, ControlSetup
from bench.replay.controllers.held import Held
from bench.replay.controllers.wbc import Wbc, WbcConfig, WbcPolicy
from bench.replay.controllers.wbc_qp import Gains
from bench.robots import load_robot


def still(robot, duration: float) -> Motion:
    times = np.linspace(0.0, duration, 5)
    return Motion.from_samples(times, np.tile(robot.upper_rest_q, (5, 1)), robot.upper_joint_names, robot=robot.name)


def wave(robot, duration: float = 1.5) -> Motion:
    """Both shoulders swing 0.3 rad (a motion with accelerations the upper body must track)."""
    times = np.linspace(0.0, duration, 61)
    q = np.tile(robot.upper_rest_q, (len(times), 1))
    for j, name in enumerate(robot.upper_joint_names):
        if "shoulder_pitch" in name or name in ("arm_left_1_joint", "arm_right_1_joint"):
            q[:, j] += 0.3 * np.sin(np.pi * times / duration) ** 2
    return Motion.from_samples(times, q, robot.upper_joint_names, robot=robot.name)


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_wbc_stands_10_s(name):
    robot = load_robot(name)
    m = replay(robot, still(robot, 9.0), settle_s=0.5, hold_s=0.5, controller="wbc").metrics
    assert m["sim_time_s"] == pytest.approx(10.0)
    assert not m["fell"]
    assert m["pelvis_drop_m"] < 0.005
    assert m["min_zmp_margin_m"] > 0.03  # the centre of pressure stays well inside the soles
    assert m["wbc_qp_failures"] == 0
    assert m["joint_rmse_rad"] < 0.005
    assert m["controller"] == "wbc" and "perfect" in m["state_estimation"]


def test_push_that_tips_held_is_recovered_by_wbc():
    robot = load_robot("g1")
    push = np.zeros(replay_model(robot).model.nv)
    push[0] = 0.3  # m/s forward at the pelvis (the whole robot): 0.3 x 33.3 kg = 10 N s of impulse
    assert robot.mass_kg * push[0] == pytest.approx(10.0, rel=0.01)
    kw = dict(settle_s=0.0, blend_s=0.0, hold_s=1.0, qvel0=push)
    held = replay(robot, still(robot, 0.5), controller="held", **kw).metrics
    wbc = replay(robot, still(robot, 0.5), controller="wbc", **kw).metrics
    assert held["fell"]
    assert not wbc["fell"]
    assert wbc["end_com_margin_m"] > 0.01 and wbc["pelvis_drop_m"] < 0.02


def test_wbc_is_deterministic_and_tracks_a_wave():
    robot = load_robot("g1")
    a = replay(robot, wave(robot), settle_s=0.3, hold_s=0.3, controller="wbc").metrics
    b = replay(robot, wave(robot), settle_s=0.3, hold_s=0.3, controller="wbc").metrics
    timing = ("wall_time_s", "rollout_wall_time_s", "model_build_s", "real_time_factor")
    keep = [k for k in a if k not in timing and not k.startswith("wbc_qp_solve_us")]
    assert {k: a[k] for k in keep} == {k: b[k] for k in keep}
    assert not a["fell"] and a["joint_rmse_rad"] < 0.01


def test_one_qp_balances_gravity_at_standing():
    """At rest at the standing posture the QP's corner forces carry the weight, the base does not
    accelerate, and its torques satisfy M a + h = S^T tau + sum J_k^T f_k (pinocchio RNEA)."""
    robot = load_robot("talos")
    rm = replay_model(robot)
    motion = still(robot, 0.2)
    from bench.plancheck import torques
    from bench.replay import timeline

    tl = timeline(robot, rm.layout.tracked_joints, motion, rm.dt, 0.0, 0.0, 0.0, 0.5, 0.0)
    setup = ControlSetup(robot, rm, tl, torques(robot.upper_model, tl.q, tl.qd, tl.qdd), np.arange(0, tl.steps, 10))
    pol = WbcPolicy(setup, WbcConfig())
    qpos = np.asarray(robot.mj.standing_qpos, float)
    q, v = pol.state(qpos, np.zeros(rm.model.nv))
    np.testing.assert_allclose(q, robot.standing_q, atol=1e-12)
    model, data = pol.model, pol.qp.data
    pin.framesForwardKinematics(model, data, q)
    feet = [pin.SE3(data.oMf[f]) for f in pol.qp.feet]
    com = tuple(c[0] for c in pol.com_ref)
    upper = (tl.q[0], tl.qd[0], tl.qdd[0])
    sol = pol.qp.solve(q, v, feet, com, pol.pelvis_ref, upper, pol.legs_ref)
    assert sol.ok
    weight = robot.mass_kg * 9.81
    assert sol.forces[:, 2].sum() == pytest.approx(weight, rel=1e-3)
    assert np.abs(sol.a).max() < 1e-3
    # the same equation from RNEA and the corner Jacobians
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    gen = np.zeros(model.nv)
    k = 0
    for f, corners in zip(pol.qp.feet, pol.qp.corners, strict=True):
        J = pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED)
        for c in corners:
            Jc = J[:3] - pin.skew(data.oMf[f].rotation @ c) @ J[3:]
            gen += Jc.T @ sol.forces[k]
            k += 1
    rnea = pin.rnea(model, data, q, v, sol.a)
    np.testing.assert_allclose(rnea[:6], gen[:6], atol=1e-6 * weight)
    np.testing.assert_allclose(rnea[6:] - gen[6:], sol.tau, atol=1e-6 * weight)


class _HeldClosedLoop:
    """A test controller: held's own controls, replayed step by step through the closed loop."""

    name = "test-held-closed-loop"
    description = "held's controls, one step at a time"

    def prepare(self, setup: ControlSetup) -> Command:
        cmd = Held().prepare(setup)

        class Replayed:
            period_steps = 1

            def __call__(self, k, qpos, qvel):
                return cmd.ctrl[k]

            def figures(self):
                return {"test_steps": len(cmd.ctrl)}

        return Command(None, Replayed(), cmd.plan_zmp, cmd.metrics)


def test_a_registered_controller_runs_through_the_seam():
    robot = load_robot("g1")
    controllers.register(_HeldClosedLoop())
    assert "test-held-closed-loop" in controllers.names()
    open_loop = replay(robot, wave(robot, 0.5), settle_s=0.2, hold_s=0.2).metrics
    stepped = replay(robot, wave(robot, 0.5), settle_s=0.2, hold_s=0.2, controller="test-held-closed-loop").metrics
    assert stepped["controller"] == "test-held-closed-loop" and stepped["test_steps"] == 900
    # stepping MuJoCo from Python gives the same physics as mujoco.rollout
    for key in ("joint_rmse_rad", "min_zmp_margin_m", "max_torque_demand_ratio", "hand_error_m", "pelvis_drop_m"):
        assert stepped[key] == pytest.approx(open_loop[key], rel=1e-9, abs=1e-12), key


def test_controller_names_and_the_balance_alias():
    assert {"held", "cart-table", "wbc"} <= set(controllers.names())
    assert resolve_controller(None, "cart-table", True).name == "cart-table"
    assert resolve_controller(None, None, True).name == "held"
    assert isinstance(resolve_controller("wbc", None, True), Wbc)
    with pytest.raises(BadInput, match="unknown controller"):
        resolve_controller("nope", None, True)
    with pytest.raises(BadInput, match="contradicts"):
        resolve_controller("wbc", "cart-table", True)


def _policy(name: str, config: WbcConfig | None = None) -> tuple[WbcPolicy, object, np.ndarray]:
    from bench.plancheck import torques
    from bench.replay import timeline

    robot = load_robot(name)
    rm = replay_model(robot)
    tl = timeline(robot, rm.layout.tracked_joints, still(robot, 0.2), rm.dt, 0.0, 0.0, 0.0, 0.5, 0.0)
    setup = ControlSetup(robot, rm, tl, torques(robot.upper_model, tl.q, tl.qd, tl.qdd), np.arange(0, tl.steps, 10))
    pol = WbcPolicy(setup, config or WbcConfig())
    q, _ = pol.state(np.asarray(robot.mj.standing_qpos, float), np.zeros(rm.model.nv))
    return pol, tl, q


def test_corner_jacobians_match_finite_differences():
    """The QP's sole-corner Jacobians (one product per foot) against finite differences of the
    corners' world positions, at a perturbed posture."""
    pol, tl, q0 = _policy("g1")
    model, data, qp = pol.model, pol.qp.data, pol.qp
    q = pin.integrate(model, q0, 0.05 * np.random.default_rng(3).standard_normal(model.nv))
    pin.framesForwardKinematics(model, data, q)
    feet = [pin.SE3(data.oMf[f]) for f in qp.feet]
    com = tuple(c[0] for c in pol.com_ref)
    assert qp.solve(q, np.zeros(model.nv), feet, com, pol.pelvis_ref, (tl.q[0], tl.qd[0], tl.qdd[0]), pol.legs_ref).ok

    def corners(qq: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(model, data, qq)
        return np.concatenate(
            [c @ data.oMf[f].rotation.T + data.oMf[f].translation for f, c in zip(qp.feet, qp.corners, strict=True)]
        )

    eps = 1e-6
    fd = np.stack(
        [
            (corners(pin.integrate(model, q, eps * e)) - corners(pin.integrate(model, q, -eps * e))) / (2 * eps)
            for e in np.eye(model.nv)
        ],
        axis=-1,
    )  # [K, 3, nv]
    np.testing.assert_allclose(qp.Jc, fd, atol=1e-6)


def test_warm_started_solves_equal_cold_ones():
    """DAQP started from the previous solve's active set gives the cold solver's solution."""
    import daqp

    pol, tl, q0 = _policy("talos")
    model, qp = pol.model, pol.qp
    pin.framesForwardKinematics(model, qp.data, q0)
    feet = [pin.SE3(qp.data.oMf[f]) for f in qp.feet]
    rng = np.random.default_rng(5)
    q = pin.integrate(model, q0, 0.02 * rng.standard_normal(model.nv))
    v = 0.2 * rng.standard_normal(model.nv)
    com = tuple(c[0] for c in pol.com_ref)
    upper = (tl.q[0], tl.qd[0], tl.qdd[0])
    warm_started = 0
    for _ in range(8):
        v = v + 0.02 * rng.standard_normal(model.nv)
        warm_started += int(np.any(qp.warm != qp.sense))
        sol = qp.solve(q, v, feet, com, pol.pelvis_ref, upper, pol.legs_ref)
        cold, _, flag, _ = daqp.solve(qp.H, qp.f, qp.dyn, qp.hi, qp.lo, qp.sense.copy())
        assert sol.ok and flag >= 1
        np.testing.assert_allclose(sol.a, cold[qp.nb :], atol=1e-8)
    assert warm_started >= 7  # every solve after the first started from an active set


def test_slipped_feet_are_not_pulled_back_and_the_com_reference_follows_them():
    """Both feet 3 cm from where they stood (they slid): the QP's solution is the one with the
    feet where they stood (no tangential force asked to pull them back, the centre-of-mass
    reference moved with them); the sole's tilt is still corrected."""
    pol, tl, q = _policy("g1")
    model, qp = pol.model, pol.qp
    pin.framesForwardKinematics(model, qp.data, q)
    here = [pin.SE3(qp.data.oMf[f]) for f in qp.feet]
    slid = [pin.SE3(f.rotation, f.translation - np.array([0.03, -0.01, 0.0])) for f in here]
    com = tuple(c[0] for c in pol.com_ref)
    com_slid = (com[0] - np.array([0.03, -0.01, 0.0]), *com[1:])
    args = (pol.pelvis_ref, (tl.q[0], tl.qd[0], tl.qdd[0]), pol.legs_ref)
    v = np.zeros(model.nv)
    a = qp.solve(q, v, here, com, *args)
    b = qp.solve(q, v, slid, com_slid, *args)
    np.testing.assert_allclose(b.a, a.a, atol=1e-7)
    np.testing.assert_allclose(b.tau, a.tau, atol=1e-6)
    tilted = [pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.05, 0.0) @ f.rotation, f.translation) for f in here]
    c = qp.solve(q, v, tilted, com, *args)
    assert np.abs(c.a - a.a).max() > 0.1  # a tilt is corrected


def test_balance_first_switch():
    """A sole tilted past the threshold hands the upper body to the QP (actuators no longer at the
    plan, the upper-body task's weight and gain the balance-first ones); below it nothing changes."""
    pol, tl, q = _policy("g1", WbcConfig(balance_first_tilt_rad=0.05))
    model, qp = pol.model, pol.qp
    v = np.zeros(model.nv)
    pin.framesForwardKinematics(model, qp.data, q)
    pol.feet_ref = [pin.SE3(qp.data.oMf[f]) for f in qp.feet]
    w_before = qp.diag_w[qp.upper_v].copy()
    pol.feet_ref[0] = pin.SE3(
        pin.rpy.rpyToMatrix(0.0, 0.03, 0.0) @ pol.feet_ref[0].rotation, pol.feet_ref[0].translation
    )
    pol._balance_first(10)
    assert pol.upper_pd and pol.balance_first_s is None
    pol.feet_ref[0] = pin.SE3(
        pin.rpy.rpyToMatrix(0.0, 0.06, 0.0) @ pol.feet_ref[0].rotation, pol.feet_ref[0].translation
    )
    pol._balance_first(10)
    assert not pol.upper_pd and pol.balance_first_s == pytest.approx(10 * tl.dt)
    cfg = pol.cfg
    np.testing.assert_allclose(qp.diag_w[qp.upper_v], w_before - Gains().w_upper + cfg.w_upper_balance)
    assert qp.g.kp_upper == cfg.kp_upper_balance
    qpos = np.asarray(load_robot("g1").mj.standing_qpos, float).copy()
    qpos[pol.mj_qadr[pol.tracked]] += 0.1  # the arms away from the plan: the actuators follow them
    u = pol(1, qpos, np.zeros(pol.rm.model.nv))
    np.testing.assert_allclose(u[pol.rm.act_pos], qpos[pol.mj_qadr[pol.tracked]])
    assert np.abs(u[pol.rm.act_pos] - tl.q[1]).min() > 0.05
    assert sol_ok(pol, q, v)


def sol_ok(pol, q, v) -> bool:
    upper = (pol.tl.q[0], pol.tl.qd[0], pol.tl.qdd[0])
    com = tuple(c[0] for c in pol.com_ref)
    return pol.qp.solve(q, v, pol.feet_ref, com, pol.pelvis_ref, upper, pol.legs_ref).ok


def test_the_governor_gives_up_arm_tracking_only_where_the_soles_cannot_carry_it():
    """Both shoulders asked to accelerate: at 20 rad/s^2 the QP gives the plan's acceleration (the
    governed reference stays the plan); at 2000 rad/s^2 (far beyond what the soles' centre of
    pressure can balance) it gives up most of it and keeps the feet; the policy integrates what it
    gave up into the reference its actuators track."""
    pol, tl, q = _policy("g1")
    model, qp = pol.model, pol.qp
    pin.framesForwardKinematics(model, qp.data, q)
    feet = [pin.SE3(qp.data.oMf[f]) for f in qp.feet]
    com = tuple(c[0] for c in pol.com_ref)
    shoulders = [i for i, n in enumerate(pol.rm.layout.tracked_joints) if "shoulder_pitch" in n]
    v = np.zeros(model.nv)
    got = {}
    for demand in (20.0, 2000.0):
        qdd = tl.qdd[0].copy()
        qdd[shoulders] = demand
        sol = qp.solve(q, v, feet, com, pol.pelvis_ref, (tl.q[0], tl.qd[0], qdd), pol.legs_ref, (tl.q[0], tl.qd[0]))
        assert sol.ok and np.all(sol.forces[:, 2] >= -1e-9)
        got[demand] = sol.a[qp.upper_v][shoulders]
        feet_residual = np.linalg.norm(qp.D[:12] @ sol.a - qp.bd[:12])
        assert feet_residual < 0.2  # the feet held (rad/s^2, m/s^2)
    np.testing.assert_allclose(got[20.0], 20.0, rtol=1e-3)
    assert np.all(got[2000.0] < 0.9 * 2000.0)  # part given up (at w_upper 100, the arms above the centre of mass)
    # the policy: what the QP gave up becomes the governed reference's offset from the plan
    qpos = np.asarray(load_robot("g1").mj.standing_qpos, float)
    u0 = pol(0, qpos, np.zeros(pol.rm.model.nv))
    np.testing.assert_allclose(u0[pol.rm.act_pos], tl.q[0])  # no offset yet
    np.testing.assert_allclose(pol.offset[2], pol.accel[pol.tracked] - tl.qdd[0])
    dt, off = tl.dt, pol.offset.copy()
    u1 = pol(1, qpos, np.zeros(pol.rm.model.nv))  # between solves: the offset moves on
    np.testing.assert_allclose(u1[pol.rm.act_pos], tl.q[1] + off[0])
    np.testing.assert_allclose(pol.offset[1], off[1] + off[2] * dt)
    pol.offset[:2, 0] = (0.7, 1.0)  # past the bound: held at it, stopped
    pol(2, qpos, np.zeros(pol.rm.model.nv))
    assert pol.offset[0, 0] == pytest.approx(pol.cfg.max_offset_rad) and pol.offset[1, 0] == 0.0


def test_corners_off_the_floor_carry_no_force():
    """A sole whose reference is pitched 0.1 rad: the corners that stand more than 5 mm above the
    reference's carry nothing, the others the weight; without the check every corner carries."""
    pol, tl, q = _policy("g1")
    model, qp = pol.model, pol.qp
    pin.framesForwardKinematics(model, qp.data, q)
    here = [pin.SE3(qp.data.oMf[f]) for f in qp.feet]
    pitched = [pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.1, 0.0) @ here[0].rotation, here[0].translation), here[1]]
    com = tuple(c[0] for c in pol.com_ref)
    args = (q, np.zeros(model.nv), pitched, com, pol.pelvis_ref, (tl.q[0], tl.qd[0], tl.qdd[0]), pol.legs_ref)
    sol = qp.solve(*args)
    corners = qp.corners[0] @ here[0].rotation.T + here[0].translation
    ref = qp.corners[0] @ pitched[0].rotation.T + pitched[0].translation
    lifted = corners[:, 2] - ref[:, 2] > Gains().corner_lift_m
    assert 0 < lifted.sum() < len(lifted)
    np.testing.assert_array_equal(qp.lifted[: len(lifted)], lifted)
    assert sol.ok and np.all(np.abs(sol.forces[: len(lifted)][lifted]) < 1e-9)
    assert sol.forces[:, 2].sum() == pytest.approx(load_robot("g1").mass_kg * 9.81, rel=0.05)
    qp.g = dataclasses.replace(qp.g, corner_lift_m=None)
    qp.lifted[:] = False
    free = qp.solve(*args)
    assert free.ok and free.forces[: len(lifted)][lifted, 2].max() > 1.0


@pytest.mark.parametrize(
    "name, trunk",
    [
        ("talos", ["torso_1_joint", "torso_2_joint"]),
        ("g1", ["waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint"]),
    ],
)
def test_the_trunk_is_the_joints_on_the_way_to_both_hands(name, trunk):
    """The trunk's joints (found from the hands' kinematic chains) get the trunk's weight in the
    upper-body task, the arms the upper body's."""
    from bench.replay.controllers.wbc import trunk_joints

    pol, _, _ = _policy(name)
    names = list(load_robot(name).joint_names)
    assert [names[i] for i in trunk_joints(pol.model, load_robot(name))] == trunk
    g, w = pol.qp.g, pol.qp.diag_w
    np.testing.assert_allclose(w[pol.qp.trunk_v], g.w_trunk + g.w_accel)
    arms = np.setdiff1d(pol.qp.upper_v, pol.qp.trunk_v)
    assert len(arms) > 8
    np.testing.assert_allclose(w[arms], g.w_upper + g.w_accel)
