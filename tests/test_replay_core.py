"""The replay core on a tiny MJCF robot: sensors line up with states, CoP = ZMP, saturation, falls."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from bench import metrics as mt
from bench.replay import ReplayModel, floor_wrench, score, simulate
from tests.replay_models import box_layout, box_robot_pin, box_robot_spec, standing_qpos

G = 9.81
ARM_MASS = 2.0


def _hold(rm: ReplayModel, arm_q: float, T: int, ff: float):
    q_ref = np.full((T, 1), arm_q)
    return simulate(rm, standing_qpos(arm_q), q_ref, np.zeros((T, 1)), np.full((T, 1), ff))


def _gravity_torque(arm_q: float, arm_len: float = 0.5) -> float:
    # hinge about +y: a positive angle lowers the tip; holding it up needs -m g L cos(q)
    return -ARM_MASS * G * arm_len * np.cos(arm_q)


def test_sensors_belong_to_the_pre_step_state():
    """Row k's demanded torque is the PD law at row k's state: the one-step shift is right."""
    rm = ReplayModel(box_robot_spec(arm_effort=5.0, kp=500.0, kv=20.0), box_layout())
    T = 400
    t = np.arange(T) * rm.dt
    q_ref = (0.3 * np.sin(2 * np.pi * t))[:, None]
    qd_ref = (0.3 * 2 * np.pi * np.cos(2 * np.pi * t))[:, None]
    ff = np.full((T, 1), -3.0)
    tr = simulate(rm, standing_qpos(0.0), q_ref, qd_ref, ff)
    q = tr.qpos[:, rm.tracked_qadr]
    qd = tr.qvel[:, rm.tracked_dadr]
    expected = 500.0 * (q_ref - q) + 20.0 * (qd_ref - qd) + ff
    np.testing.assert_allclose(tr.tau_demand, expected, atol=1e-9)
    np.testing.assert_allclose(tr.tau_applied, np.clip(expected, -5.0, 5.0), atol=1e-9)
    # the first row is the initial state itself
    np.testing.assert_allclose(tr.qpos[0], standing_qpos(0.0))


def test_cop_from_contacts_equals_com_projection_and_rnea_zmp():
    """Standing still with the arm out: CoP (contact sensor) = CoM ground projection = ZMP from
    pinocchio RNEA's base wrench = CoP from mj_contactForce, to 1 mm."""
    arm_q = -0.2
    rm = ReplayModel(box_robot_spec(arm_effort=50.0, arm_len=0.25), box_layout())
    tr = _hold(rm, arm_q, 2000, _gravity_torque(arm_q, 0.25))
    k = len(tr.times) - 1
    cop = mt.cop_from_wrench(tr.floor_force[k], tr.floor_torque[k], tr.floor_point[k])
    assert np.abs(tr.qvel[k]).max() < 1e-3  # static

    model = box_robot_pin(arm_len=0.25)
    data = model.createData()
    qm = tr.qpos[k]
    q = np.concatenate([qm[:3], qm[4:7], qm[3:4], qm[7:]])  # MuJoCo wxyz -> pinocchio xyzw
    com = pin.centerOfMass(model, data, q)
    tau = pin.rnea(model, data, q, np.zeros(model.nv), np.zeros(model.nv))
    pin.forwardKinematics(model, data, q)  # rnea does not update oMi
    base = data.oMi[1].act(pin.Force(tau[:6]))  # wrench the floor must supply, world, about origin
    zmp = mt.zmp_from_base_wrench(base.linear, base.angular)

    d = mujoco.MjData(rm.model)
    d.qpos[:], d.qvel[:], d.ctrl[:] = qm, tr.qvel[k], tr.ctrl[k]
    mujoco.mj_forward(rm.model, d)
    f, t = floor_wrench(rm.model, d)
    cop_c = mt.zmp_from_base_wrench(f, t)

    assert np.linalg.norm(com[:2]) > 0.04  # the arm moved the CoM well off the foot centre
    np.testing.assert_allclose(cop, com[:2], atol=1e-3)
    np.testing.assert_allclose(cop, zmp, atol=1e-3)
    np.testing.assert_allclose(cop, cop_c, atol=1e-3)
    assert f[2] == pytest.approx(pin.computeTotalMass(model) * G, rel=1e-3)


def test_margin_against_hand_computation():
    """Static: margin = distance from the CoM projection to the nearest sole edge, by hand.

    CoM x: the 2 kg hand at x = 0.25 m of 10 kg in all -> 0.05 m; the sole spans x in
    [-0.10, 0.10] and y in [-0.06, 0.06], so the nearest edge is y = +-0.06 (0.06 away) and the
    margin is min(0.10 - 0.05, 0.06) = 0.05 m."""
    arm_q = 0.0
    rm = ReplayModel(box_robot_spec(arm_effort=50.0, arm_len=0.25), box_layout())
    tr = _hold(rm, arm_q, 1500, _gravity_torque(arm_q, 0.25))
    metrics, series = score(rm, tr, settle_steps=1000, motion_steps=400)
    com_x = ARM_MASS * 0.25 / 10.0
    assert series.zmp_xy[-1, 0] == pytest.approx(com_x, abs=1e-3)
    assert metrics["min_zmp_margin_m"] == pytest.approx(0.10 - com_x, abs=1e-3)
    assert metrics["zmp_outside_fraction"] == 0.0


def test_arm_held_horizontal_beyond_its_limit_saturates():
    """Holding the arm horizontal needs 9.81 N.m; with the limit scaled down to 5 N.m the
    demand exceeds it and the joint saturates; with 50 N.m it does not."""
    need = _gravity_torque(0.0, arm_len=0.25)  # shorter arm: the CoM stays over the sole
    weak = ReplayModel(box_robot_spec(arm_effort=0.5 * abs(need), arm_len=0.25), box_layout())
    strong = ReplayModel(box_robot_spec(arm_effort=10 * abs(need), arm_len=0.25), box_layout())
    T = 1500
    m_weak, _ = score(weak, _hold(weak, 0.0, T, need), 200, 1000)
    m_strong, _ = score(strong, _hold(strong, 0.0, T, need), 200, 1000)
    assert m_weak["max_torque_demand_ratio"] > 1.0
    assert m_weak["torque_saturation_fraction"] > 0.5
    assert m_weak["torque_saturation_fraction_per_joint"]["arm_j"] == m_weak["torque_saturation_fraction"]
    assert m_weak["joint_rmse_rad"] > 0.1  # it sagged
    assert m_strong["max_torque_demand_ratio"] < 1.0
    assert m_strong["torque_saturation_fraction"] == 0.0
    assert m_strong["joint_rmse_rad"] < 0.01
    assert not m_strong["fell"]


def test_pushed_over_robot_fell():
    rm = ReplayModel(box_robot_spec(arm_effort=50.0, arm_len=0.25), box_layout())
    T = 2000
    ff = _gravity_torque(0.0, 0.25)
    calm, _ = score(rm, _hold(rm, 0.0, T, ff), 10, 1000)
    assert not calm["fell"]
    assert calm["pelvis_drop_m"] < 0.01
    qvel0 = np.zeros(rm.model.nv)
    qvel0[1] = 2.0  # a sideways push of the pelvis, m/s
    tr = simulate(rm, standing_qpos(0.0), np.zeros((T, 1)), np.zeros((T, 1)), np.full((T, 1), ff), qvel0)
    metrics, _ = score(rm, tr, 10, 1000)
    assert metrics["fell"]
    assert metrics["non_foot_floor_contact"]  # the pelvis hit the floor
    assert metrics["fall_time_s"] is not None and metrics["fall_time_s"] < 1.0
