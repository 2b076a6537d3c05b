"""The replay's MuJoCo model: the robot standing free on a floor, with the sensors the metrics
need (robot-floor contact wrench, foot contacts, sole corners, applied joint torques) and the
addresses of the actuators a controller drives.

Actuators follow the robot convention: `<joint>_pos` (position, kp), `<joint>_vel` (velocity,
kv) for every joint, and `<joint>_ff` (motor) for feed-forward torque. The three actuators of a
joint add up and MuJoCo clamps the sum at the joint's effort limit (`actuatorfrcrange`), so
saturation is physical. 1 kHz.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import mujoco
import numpy as np

RATE_HZ = 1000.0

_CON_FOUND = 1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND)
_CON_FORCE = 1 << int(mujoco.mjtConDataField.mjCONDATA_FORCE)
_CON_TORQUE = 1 << int(mujoco.mjtConDataField.mjCONDATA_TORQUE)
_CON_POS = 1 << int(mujoco.mjtConDataField.mjCONDATA_POS)
_CON_DIST = 1 << int(mujoco.mjtConDataField.mjCONDATA_DIST)
_REDUCE_MINDIST = 1
_REDUCE_NETFORCE = 3  # contact sensor reduce="netforce": net wrench about the force-weighted centroid
STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


@dataclass(frozen=True)
class SimLayout:
    """What the replay needs to know about a MuJoCo robot model, by name.

    Actuators follow the robot convention: `<joint>_pos` (position, kp), `<joint>_vel`
    (velocity, kv) for every joint, and `<joint>_ff` (motor, feed-forward) for tracked joints.
    `sole_corners[i]` [C, 3] are foot i's sole corners in its body frame.
    """

    tracked_joints: tuple[str, ...]  # upper body: PD + feed-forward, follow the motion
    held_joints: tuple[str, ...]  # legs: PD to `held_q`
    held_q: tuple[float, ...]
    foot_bodies: tuple[str, ...]
    sole_corners: tuple[np.ndarray, ...]
    root_body: str  # the free-floating pelvis
    floor_geom: str = "floor"
    adjacent_bodies: frozenset[tuple[str, str]] = frozenset()  # pairs not counted as self-collisions


class _Sensors(NamedTuple):
    floor_wrench: slice  # found, force[3], torque[3], pos[3] of every robot-floor contact
    foot_found: list[int]  # sensordata column: contacts of foot i with the floor
    all_found: int  # every contact in the model
    self_contact: slice  # found, dist of the deepest robot-robot contact
    corners: slice  # [F * C * 3] sole corner positions (world)
    joint_frc: slice  # applied actuator torque of every tracked joint (after the clamp)


class ReplayModel:
    """A compiled robot model with the replay sensors, and the addresses the replay uses."""

    def __init__(self, spec: mujoco.MjSpec, layout: SimLayout):
        self.layout = layout
        self._add_sensors(spec, layout)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.dt = float(m.opt.timestep)

        def jid(name: str) -> int:
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)

        def aid(name: str) -> int:
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
            if i < 0:
                raise ValueError(f"the model has no actuator {name!r}")
            return i

        tj = [jid(j) for j in layout.tracked_joints]
        hj = [jid(j) for j in layout.held_joints]
        self.tracked_qadr = m.jnt_qposadr[tj].copy()
        self.tracked_dadr = m.jnt_dofadr[tj].copy()
        self.held_qadr = m.jnt_qposadr[hj].copy()
        self.act_pos = np.array([aid(f"{j}_pos") for j in layout.tracked_joints], dtype=int)
        self.act_vel = np.array([aid(f"{j}_vel") for j in layout.tracked_joints], dtype=int)
        self.act_ff = np.array([aid(f"{j}_ff") for j in layout.tracked_joints], dtype=int)
        self.held_pos = np.array([aid(f"{j}_pos") for j in layout.held_joints], dtype=int)
        self.held_vel = np.array([aid(f"{j}_vel") for j in layout.held_joints], dtype=int)
        ff_id = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{j}_ff") for j in layout.held_joints]
        self.held_ff = np.array(ff_id if all(i >= 0 for i in ff_id) else [], dtype=int)
        self.held_dadr = m.jnt_dofadr[hj].copy()
        # effort limit of each joint = its actuatorfrcrange (MuJoCo clamps the sum there)
        self.tracked_limit = np.abs(m.jnt_actfrcrange[tj]).max(axis=1)
        self.held_limit = np.abs(m.jnt_actfrcrange[hj]).max(axis=1)
        if not np.all(m.jnt_actfrclimited[tj]):
            raise ValueError("tracked joints need actuatorfrcrange (the effort limit)")
        self.gear = m.actuator_gear[:, 0].copy()
        self._check_actuators()
        self.root_qadr = int(
            m.jnt_qposadr[m.body_jntadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, layout.root_body)]]
        )
        self.root_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, layout.root_body)
        self.foot_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in layout.foot_bodies]
        self.n_corners = [len(c) for c in layout.sole_corners]

        def cols(name: str) -> slice:
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
            return slice(int(m.sensor_adr[i]), int(m.sensor_adr[i] + m.sensor_dim[i]))

        F = len(layout.foot_bodies)
        c0 = cols(_corner_name(0, 0)).start
        self.sensors = _Sensors(
            floor_wrench=cols("replay_floor"),
            foot_found=[cols(f"replay_foot{i}").start for i in range(F)],
            all_found=cols("replay_all").start,
            self_contact=cols("replay_self"),
            corners=slice(c0, c0 + 3 * sum(self.n_corners)),
            joint_frc=slice(cols("replay_jfrc0").start, cols(f"replay_jfrc{len(layout.tracked_joints) - 1}").stop),
        )
        self.state_size = mujoco.mj_stateSize(m, STATE)
        self.qpos_in_state = slice(1, 1 + m.nq)  # FULLPHYSICS: time, qpos, qvel, act, ...
        self.qvel_in_state = slice(1 + m.nq, 1 + m.nq + m.nv)

    def _check_actuators(self) -> None:
        m = self.model
        used = np.concatenate([self.act_pos, self.act_vel, self.act_ff, self.held_pos, self.held_vel, self.held_ff])
        ok = (
            (m.actuator_trntype[used] == mujoco.mjtTrn.mjTRN_JOINT)
            & (m.actuator_dyntype[used] == mujoco.mjtDyn.mjDYN_NONE)
            & (m.actuator_gaintype[used] == mujoco.mjtGain.mjGAIN_FIXED)
            & np.isin(m.actuator_biastype[used], [mujoco.mjtBias.mjBIAS_NONE, mujoco.mjtBias.mjBIAS_AFFINE])
        )
        if not ok.all():
            raise ValueError("replay actuators must be joint actuators with fixed gain and affine bias")
        self.act_qadr = m.jnt_qposadr[m.actuator_trnid[:, 0]]
        self.act_dadr = m.jnt_dofadr[m.actuator_trnid[:, 0]]

    def demanded_torque(self, acts: np.ndarray, ctrl: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """Joint torque [T, len(acts)] of actuators `acts` from their force law
        gear (gain ctrl + b0 + b1 gear q + b2 gear qd), with ctrl clamped to its ctrlrange as
        MuJoCo does, but WITHOUT the actuator's force clamp: the demand before any clamp."""
        m = self.model
        u = ctrl[:, acts]
        lim = m.actuator_ctrllimited[acts].astype(bool)
        lo, hi = m.actuator_ctrlrange[acts, 0], m.actuator_ctrlrange[acts, 1]
        u = np.where(lim, np.clip(u, lo, hi), u)
        g = self.gear[acts]
        length = g * qpos[:, self.act_qadr[acts]]
        velocity = g * qvel[:, self.act_dadr[acts]]
        b = m.actuator_biasprm[acts]
        force = m.actuator_gainprm[acts, 0] * u + b[:, 0] + b[:, 1] * length + b[:, 2] * velocity
        return g * force

    @staticmethod
    def _add_sensors(spec: mujoco.MjSpec, layout: SimLayout) -> None:
        S, O = mujoco.mjtSensor, mujoco.mjtObj
        spec.add_sensor(
            name="replay_floor",
            type=S.mjSENS_CONTACT,
            objtype=O.mjOBJ_XBODY,  # the robot's whole subtree
            objname=layout.root_body,
            reftype=O.mjOBJ_GEOM,
            refname=layout.floor_geom,
            intprm=[_CON_FOUND | _CON_FORCE | _CON_TORQUE | _CON_POS, _REDUCE_NETFORCE, 1],
        )
        for i, body in enumerate(layout.foot_bodies):
            spec.add_sensor(
                name=f"replay_foot{i}",
                type=S.mjSENS_CONTACT,
                objtype=O.mjOBJ_XBODY,
                objname=body,
                reftype=O.mjOBJ_GEOM,
                refname=layout.floor_geom,
                intprm=[_CON_FOUND, 0, 1],
            )
        spec.add_sensor(name="replay_all", type=S.mjSENS_CONTACT, intprm=[_CON_FOUND, 0, 1])
        spec.add_sensor(  # robot against robot (subtree vs subtree: the floor is not in it)
            name="replay_self",
            type=S.mjSENS_CONTACT,
            objtype=O.mjOBJ_XBODY,
            objname=layout.root_body,
            reftype=O.mjOBJ_XBODY,
            refname=layout.root_body,
            intprm=[_CON_FOUND | _CON_DIST, _REDUCE_MINDIST, 1],
        )
        for i, (body, corners) in enumerate(zip(layout.foot_bodies, layout.sole_corners, strict=True)):
            b = spec.body(body)
            for k, c in enumerate(np.asarray(corners, dtype=float)):
                site = b.add_site(name=f"replay_sole{i}_{k}", pos=c, size=[0.002, 0, 0], group=5)
                spec.add_sensor(
                    name=_corner_name(i, k), type=S.mjSENS_FRAMEPOS, objtype=O.mjOBJ_SITE, objname=site.name
                )
        for k, j in enumerate(layout.tracked_joints):
            spec.add_sensor(name=f"replay_jfrc{k}", type=S.mjSENS_JOINTACTFRC, objtype=O.mjOBJ_JOINT, objname=j)

    def controls(
        self,
        q_ref: np.ndarray,
        qd_ref: np.ndarray,
        tau_ff: np.ndarray,
        held_ff: np.ndarray | None = None,
        held_ref: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """The open-loop control sequence [T, nu] for tracked-joint references [T, J] (and the
        held joints' feed-forward [T, L], zero if None; their targets `held_ref` = (q, qd) [T, L],
        the layout's `held_q` at rest if None)."""
        T = len(q_ref)
        ctrl = np.zeros((T, self.model.nu))
        ctrl[:, self.act_pos] = q_ref
        ctrl[:, self.act_vel] = qd_ref
        ctrl[:, self.act_ff] = tau_ff
        ctrl[:, self.held_pos] = np.asarray(self.layout.held_q, dtype=float)
        ctrl[:, self.held_vel] = 0.0
        if held_ref is not None:
            ctrl[:, self.held_pos], ctrl[:, self.held_vel] = held_ref
        if held_ff is not None:
            if len(self.held_ff) != len(self.held_vel):
                raise ValueError("held-joint feed-forward needs a `<joint>_ff` motor on every held joint")
            ctrl[:, self.held_ff] = held_ff
        return ctrl

    def initial_state(self, qpos0: np.ndarray, qvel0: np.ndarray | None = None) -> np.ndarray:
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[:] = qpos0
        if qvel0 is not None:
            d.qvel[:] = qvel0
        mujoco.mj_forward(self.model, d)
        state = np.empty(self.state_size)
        mujoco.mj_getState(self.model, d, state, STATE)
        return state


def _corner_name(foot: int, k: int) -> str:
    return f"replay_corner{foot}_{k}"


def robot_layout(robot: Any) -> SimLayout:
    """The SimLayout of a bench.robots.Robot (tracked = upper body, held = legs at standing)."""
    mj = robot.mj
    standing = np.asarray(mj.standing_qpos, dtype=float)
    legs = tuple(robot.leg_joint_names)
    return SimLayout(
        tracked_joints=tuple(robot.upper_joint_names),
        held_joints=legs,
        held_q=tuple(float(standing[mj.qpos_adr[j]]) for j in legs),
        foot_bodies=tuple(s.body for s in robot.soles),
        sole_corners=tuple(np.array(s.corners, dtype=float) for s in robot.soles),
        root_body=robot.pelvis,
        floor_geom="floor",
    )


def robot_spec(robot: Any) -> mujoco.MjSpec:
    """The robot's MjSpec before compilation (a fresh copy: the replay adds its sensors to it)."""
    return robot.mj_spec()


_MODELS: dict[tuple[str, int], ReplayModel] = {}


def replay_model(robot: Any) -> ReplayModel:
    """The robot's replay model (compiled once per process and robot)."""
    key = (robot.name, id(robot))
    if key not in _MODELS:
        rm = ReplayModel(robot_spec(robot), robot_layout(robot))
        if rm.model.nq != robot.mj_model().nq:
            raise RuntimeError("replay model differs from the robot's MuJoCo model")
        _MODELS[key] = rm
    return _MODELS[key]
