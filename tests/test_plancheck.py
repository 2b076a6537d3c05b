"""bench.plancheck against a pendulum whose torque is computed by hand."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from bench.motion import Motion
from bench.plancheck import check_plan, fidelity
from bench.problem import Limits, Problem
from bench.rnea import torques

M, L, IYY, G = 2.0, 0.5, 0.01, 9.81
PENDULUM = f"""<?xml version="1.0"?>
<robot name="pendulum">
  <link name="base"/>
  <link name="bob"><inertial><mass value="{M}"/><origin xyz="{L} 0 0"/>
    <inertia ixx="0.01" iyy="{IYY}" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="tip"/>
  <joint name="swing" type="revolute"><parent link="base"/><child link="bob"/><axis xyz="0 1 0"/>
    <limit lower="-0.5" upper="0.5" effort="15" velocity="2"/></joint>
  <joint name="tipj" type="fixed"><parent link="bob"/><child link="tip"/><origin xyz="{L} 0 0"/></joint>
</robot>
"""
A, W = 0.6, 3.0  # q(t) = A sin(W t)


def hand_torque(q, qdd):
    # bob at L (cos q, 0, -sin q): gravity pulls q positive with m g L cos q; tau = I qdd - m g L cos q
    return (M * L**2 + IYY) * qdd - M * G * L * np.cos(q)


@pytest.fixture(scope="module")
def pendulum() -> pin.Model:
    model = pin.buildModelFromXML(PENDULUM)
    model.gravity = pin.Motion(np.array([0, 0, -G, 0, 0, 0]))
    return model


def limits(model):
    return Limits(model.lowerPositionLimit.copy(), model.upperPositionLimit.copy(), np.array([2.0]), np.array([15.0]))


def test_rnea_torque_matches_the_hand_computed_pendulum(pendulum):
    t = np.linspace(0, 2, 50)
    q, qd, qdd = A * np.sin(W * t), A * W * np.cos(W * t), -A * W**2 * np.sin(W * t)
    tau = torques(pendulum, q[:, None], qd[:, None], qdd[:, None])
    assert np.allclose(tau[:, 0], hand_torque(q, qdd), atol=1e-9)


def test_plan_check_ratios_and_worst_joint(pendulum):
    t = np.linspace(0, 2 * np.pi / W, 2001)
    motion = Motion.from_samples(t, (A * np.sin(W * t))[:, None], ("swing",))
    pc = check_plan(pendulum, limits(pendulum), motion)
    fine = np.linspace(t[0], t[-1], 200001)
    expected_tau = np.max(np.abs(hand_torque(A * np.sin(W * fine), -A * W**2 * np.sin(W * fine))))
    assert pc.max_torque_ratio == pytest.approx(expected_tau / 15.0, rel=1e-3)
    assert pc.max_velocity_ratio == pytest.approx(A * W / 2.0, rel=1e-4)
    assert pc.max_position_violation_rad == pytest.approx(A - 0.5, abs=1e-4)
    assert pc.worst_torque_joint == "swing" and pc.rate_hz == 1000.0
    assert pc.samples == int(np.ceil((t[-1] - t[0]) * 1000)) + 1
    assert pc.worst_position_time_s == pytest.approx(np.pi / (2 * W), abs=2e-3)  # at the crest


def test_plan_check_inside_limits_reports_no_violation(pendulum):
    t = np.linspace(0, 1, 101)
    motion = Motion.from_samples(t, (0.2 * np.sin(t))[:, None], ("swing",))
    pc = check_plan(pendulum, limits(pendulum), motion)
    assert pc.max_position_violation_rad == 0.0 and pc.worst_position_joint == ""
    assert pc.max_torque_ratio == pytest.approx(M * G * L / 15.0, rel=2e-3)  # gravity at q = 0 dominates


def test_fidelity_on_the_time_normalised_axis(pendulum):
    t = np.linspace(0, 1, 41)
    q = 0.3 * np.sin(4 * t)[:, None]
    tip = np.stack([L * np.cos(q[:, 0]), 0 * t, -L * np.sin(q[:, 0])], axis=1)  # the tip frame, L out
    problem = Problem(
        robot="pendulum", clip="sine", model=pendulum, joint_names=("swing",), limits=limits(pendulum),
        times=t, q_ref=q, keypoint_frames=("tip",), keypoints_ref=tip[:, None, :], sigma=1.0,
        q_start=q[0], q_end=q[-1],
    )  # fmt: skip
    same = Motion.from_samples(t, q, ("swing",))
    f = fidelity(problem, same)
    assert f.joint_rmse_rad < 1e-12 and f.keypoint_rmse_m < 1e-12
    shifted = Motion.from_samples(t, q + 0.1, ("swing",))
    f = fidelity(problem, shifted)
    assert f.joint_rmse_rad == pytest.approx(0.1, abs=1e-9)
    assert f.keypoint_rmse_m == pytest.approx(2 * L * np.sin(0.05), abs=1e-9)  # chord of 0.1 rad
    # a motion played twice as slowly, frame n at 2 t_n, is compared frame by frame: still exact
    slow = Motion.from_samples(2 * t, q, ("swing",))
    assert fidelity(problem, slow).joint_rmse_rad < 1e-12
