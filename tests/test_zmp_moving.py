"""Contact CoP = rigid-body ZMP while the robot moves (the standing test checks it at rest): at 19
instants of a swing of both arms, the CoP of MuJoCo's floor contact forces equals the ZMP of
pinocchio's RNEA of the free-flyer model at the simulated q, v and a, to 1 mm, where the centre
of mass's ground projection is a centimetre off (the dynamics matter)."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from test_replay_robots import pin_state

from bench import metrics as mt
from bench.motion import Motion
from bench.replay import floor_wrench, replay, replay_model
from bench.robots import load_robot


def arm_swing(robot, duration: float = 1.0) -> Motion:
    """The first joint of each arm chain (a shoulder) swung 0.8 rad and back."""
    names = robot.upper_joint_names
    times = np.linspace(0.0, duration, 61)
    q = np.tile(np.asarray(robot.upper_rest_q, dtype=float), (len(times), 1))
    arms = [c["joints"][0] for c in robot.spec.retarget.get("chain", []) if "arm" in c.get("name", "")]
    for j in arms:
        q[:, names.index(j)] += 0.8 * np.sin(np.pi * times / duration) ** 2
    return Motion.from_samples(times, q, names, robot=robot.name)


@pytest.mark.parametrize("name", ["g1"])
def test_cop_equals_rnea_zmp_through_a_swing(name):
    robot = load_robot(name)
    motion = arm_swing(robot)
    res = replay(robot, motion, settle_s=0.5, hold_s=0.0)
    assert not res.metrics["fell"]
    s = res.series
    rm = replay_model(robot)
    d = mujoco.MjData(rm.model)
    full = robot.full_model
    data = full.createData()
    off_com, speed = [], []
    for k in np.searchsorted(s.times, s.settle_s + np.linspace(0.05, 0.95, 19) * s.motion_s):
        d.qpos[:], d.qvel[:], d.ctrl[:] = s.qpos[k], s.qvel[k], s.ctrl[k]
        mujoco.mj_forward(rm.model, d)
        f, t = floor_wrench(rm.model, d)
        cop = mt.zmp_from_base_wrench(f, t)
        q, v, a = pin_state(robot, d.qpos, d.qvel, d.qacc)
        tau = pin.rnea(full, data, q, v, a)
        pin.forwardKinematics(full, data, q)
        base = data.oMi[1].act(pin.Force(tau[:6]))  # the wrench the floor supplies, world, about 0
        zmp = mt.zmp_from_base_wrench(base.linear, base.angular)
        np.testing.assert_allclose(cop, zmp, atol=1e-3)
        off_com.append(np.linalg.norm(zmp - pin.centerOfMass(full, data, q)[:2]))
        speed.append(np.abs(d.qvel[6:]).max())
    assert max(speed) > 1.0  # moving
    assert max(off_com) > 0.01  # where the static answer (the CoM's projection) is a centimetre off
