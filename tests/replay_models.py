"""Tiny MuJoCo robots for the replay and metrics tests (no URDF, compile in milliseconds).

`box_robot()`: a free-floating pelvis on one box foot (a held 'leg' hinge), with a one-link
arm (hinge about y, a 2 kg point mass at `arm_len` m) tracked by position + velocity + motor
actuators summed and clamped at `arm_effort` N.m by the joint's actuatorfrcrange.
"""

from __future__ import annotations

import mujoco
import numpy as np

from bench.replay import SimLayout

FOOT_HALF = (0.10, 0.06)  # sole half-lengths (x, y), m
FOOT_H = 0.02  # sole box half-height


def box_robot_xml(arm_effort: float = 50.0, arm_len: float = 0.5, kp: float = 500.0, kv: float = 20.0) -> str:
    hx, hy = FOOT_HALF
    return f"""
<mujoco model="box_robot">
  <option timestep="0.001" integrator="implicitfast"/>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="pelvis" pos="0 0 0.30">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="5" diaginertia="0.01 0.01 0.01"/>
      <geom name="pelvis_geom" type="box" size="0.05 0.05 0.05"/>
      <body name="foot" pos="0 0 -0.25">
        <joint name="leg_j" type="hinge" axis="0 1 0" actuatorfrcrange="-500 500"/>
        <inertial pos="0 0 0" mass="3" diaginertia="0.05 0.05 0.05"/>
        <geom name="sole" type="box" pos="0 0 {-0.03 + FOOT_H}" size="{hx} {hy} {FOOT_H}"/>
        <geom name="shin" type="capsule" fromto="0 0 0 0 0 0.2" size="0.02" contype="0" conaffinity="0"/>
      </body>
      <body name="arm" pos="0 0 0.05">
        <joint name="arm_j" type="hinge" axis="0 1 0" actuatorfrcrange="{-arm_effort} {arm_effort}"/>
        <inertial pos="{arm_len} 0 0" mass="2" diaginertia="1e-4 1e-4 1e-4"/>
        <geom name="arm_link" type="capsule" fromto="0 0 0 {arm_len} 0 0" size="0.01" contype="0" conaffinity="0"/>
        <geom name="hand" type="sphere" pos="{arm_len} 0 0" size="0.03" contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="leg_j_pos" joint="leg_j" kp="2000"/>
    <velocity name="leg_j_vel" joint="leg_j" kv="50"/>
    <position name="arm_j_pos" joint="arm_j" kp="{kp}"/>
    <velocity name="arm_j_vel" joint="arm_j" kv="{kv}"/>
    <motor name="arm_j_ff" joint="arm_j"/>
  </actuator>
</mujoco>
"""


def box_robot_pin(**kwargs):
    """The same robot in Pinocchio (free flyer 'root'), from the same MJCF text."""
    import tempfile

    import pinocchio as pin

    with tempfile.NamedTemporaryFile("w", suffix=".xml", delete=False) as f:
        f.write(box_robot_xml(**kwargs))
    return pin.buildModelFromMJCF(f.name)


def box_robot_spec(**kwargs) -> mujoco.MjSpec:
    return mujoco.MjSpec.from_string(box_robot_xml(**kwargs))


def box_layout() -> SimLayout:
    hx, hy = FOOT_HALF
    z = -0.03
    corners = np.array([[hx, hy, z], [-hx, hy, z], [-hx, -hy, z], [hx, -hy, z]])
    return SimLayout(
        tracked_joints=("arm_j",),
        held_joints=("leg_j",),
        held_q=(0.0,),
        foot_bodies=("foot",),
        sole_corners=(corners,),
        root_body="pelvis",
    )


def standing_qpos(arm_q: float = 0.0) -> np.ndarray:
    """Pelvis at rest with the sole bottom on the floor (z = 0.30 - 0.25 - 0.03 - 0.02 + 0.02)."""
    q = np.zeros(8 + 1)
    q[:3] = [0.0, 0.0, 0.28]
    q[3] = 1.0
    q[8] = arm_q
    return q
