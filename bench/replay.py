"""Physics validation: replay a planned motion on the MuJoCo robot standing on the floor.

Protocol (issue 5): the robot floats freely on the floor, legs held at the standing posture by
their position + velocity actuators plus the feed-forward of the leg torques that hold that
posture while the upper body moves (`leg_feed_forward`: free-flyer inverse dynamics, pelvis and
feet still, the floor wrench shared between the sole corners as the soles can carry it), or, with
`balance="cart-table"`, along the leg trajectories that move the pelvis so that the plan's ZMP
stays in the soles (bench.balance, the seed's section VII), upper-body joints tracking the
plan with PD (the robot's gains) plus the feed-forward of the plan's torque (RNEA of the
fixed-base upper-body model). A robot whose plan keeps the rigid-body ZMP inside the soles then
sees that ZMP; PD alone let the legs sag and the robot lean until it tipped over a toe. The
three actuators of a joint add up and MuJoCo clamps the sum at the joint's effort limit
(`actuatorfrcrange`), so saturation is physical. 1 kHz. The robot starts standing at rest, moves
to the motion's start posture (within half its velocity limits) and settles there (`settle_s`),
plays the motion, comes to rest if it ends moving (`stop_s`), then holds the end posture `hold_s`.
The plan's own rigid-body ZMP (bench.planzmp) is reported beside the measured one: where it
leaves the soles, the command itself tips a robot whose legs are held.

Scoring windows (`score`): `fell` and self-collisions over the whole replay; ZMP and torque from
the end of the settling to the end; joint and hand tracking during the motion. Demanded torque is
the actuators' force law before any clamp; the ZMP is the centre of pressure of every
robot-floor contact; with no foot on the floor the margin is `bench.metrics.NO_SUPPORT_MARGIN_M`.

Everything runs open loop in C (`mujoco.rollout`): every control is known in advance, and the
sensors added here record what the metrics need at every step. MuJoCo computes sensors inside
`mj_step` before it integrates, so `sensordata[k]` belongs to the state *before* step k; the
recorded states are therefore shifted by one so that row k of every array is one instant.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import mujoco
import numpy as np
from mujoco import rollout

from bench import metrics as mt
from bench.footforce import CornerForces, pyramid_edges
from bench.plancheck import torques
from bench.planzmp import PlanZmp, WholeBody, hull_margin, plan_zmp

if TYPE_CHECKING:
    from bench.balance import LegMotion
    from bench.motion import Motion

RATE_HZ = 1000.0

_CON_FOUND = 1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND)
_CON_FORCE = 1 << int(mujoco.mjtConDataField.mjCONDATA_FORCE)
_CON_TORQUE = 1 << int(mujoco.mjtConDataField.mjCONDATA_TORQUE)
_CON_POS = 1 << int(mujoco.mjtConDataField.mjCONDATA_POS)
_CON_DIST = 1 << int(mujoco.mjtConDataField.mjCONDATA_DIST)
_REDUCE_MINDIST = 1
_REDUCE_NETFORCE = 3  # contact sensor reduce="netforce": net wrench about the force-weighted centroid
_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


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
        self.state_size = mujoco.mj_stateSize(m, _STATE)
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
        mujoco.mj_getState(self.model, d, state, _STATE)
        return state


class Trace(NamedTuple):
    """Row k of every array is the instant t_k = k dt, before step k (sensors and state agree)."""

    times: np.ndarray  # [T]
    qpos: np.ndarray  # [T, nq]
    qvel: np.ndarray  # [T, nv]
    ctrl: np.ndarray  # [T, nu]
    q_ref: np.ndarray  # [T, J]
    tau_demand: np.ndarray  # [T, J] PD + feed-forward, before any clamp (ReplayModel.demanded_torque)
    tau_applied: np.ndarray  # [T, J] after the clamp at the effort limit
    tau_held_demand: np.ndarray  # [T, L] legs
    floor_found: np.ndarray  # [T] robot-floor contacts
    floor_force: np.ndarray  # [T, 3] net robot-floor contact force (world)
    floor_torque: np.ndarray  # [T, 3] about floor_point
    floor_point: np.ndarray  # [T, 3]
    foot_found: np.ndarray  # [T, F]
    all_found: np.ndarray  # [T] every contact
    corners: np.ndarray  # [T, F, C, 3] sole corners in the world
    wall_time_s: float  # the rollout alone
    self_found: np.ndarray | None = None  # [T] robot-robot contacts
    self_dist: np.ndarray | None = None  # [T] signed distance of the deepest one (0 if none)


def simulate(
    rm: ReplayModel,
    qpos0: np.ndarray,
    q_ref: np.ndarray,
    qd_ref: np.ndarray,
    tau_ff: np.ndarray,
    qvel0: np.ndarray | None = None,
    held_ff: np.ndarray | None = None,
    held_ref: tuple[np.ndarray, np.ndarray] | None = None,
) -> Trace:
    """Run the open-loop controls from `qpos0` (at rest unless `qvel0`), one step per row."""
    m = rm.model
    ctrl = rm.controls(q_ref, qd_ref, tau_ff, held_ff, held_ref)
    s0 = rm.initial_state(qpos0, qvel0)
    t0 = time.perf_counter()
    state, sensordata = rollout.rollout(m, rm.data, s0[None], ctrl[None], skip_checks=False)
    wall = time.perf_counter() - t0
    states = np.concatenate([s0[None], state[0, :-1]], axis=0)
    sd = sensordata[0]
    s = rm.sensors
    qpos, qvel = states[:, rm.qpos_in_state], states[:, rm.qvel_in_state]
    tau_demand = sum(rm.demanded_torque(a, ctrl, qpos, qvel) for a in (rm.act_pos, rm.act_vel, rm.act_ff))
    held_acts = (rm.held_pos, rm.held_vel) + ((rm.held_ff,) if len(rm.held_ff) else ())
    held = sum(rm.demanded_torque(a, ctrl, qpos, qvel) for a in held_acts)
    w = sd[:, s.floor_wrench]
    F = len(rm.foot_ids)
    C = max(rm.n_corners) if rm.n_corners else 0
    if len(set(rm.n_corners)) > 1:
        raise ValueError("every sole needs the same number of corners")
    return Trace(
        times=np.arange(len(ctrl)) * rm.dt,
        qpos=qpos,
        qvel=qvel,
        ctrl=ctrl,
        q_ref=np.asarray(q_ref, dtype=float),
        tau_demand=tau_demand,
        tau_applied=sd[:, s.joint_frc],
        tau_held_demand=held,
        floor_found=w[:, 0].astype(int),
        floor_force=w[:, 1:4],
        floor_torque=w[:, 4:7],
        floor_point=w[:, 7:10],
        foot_found=sd[:, s.foot_found].astype(int),
        all_found=sd[:, s.all_found].astype(int),
        corners=sd[:, s.corners].reshape(len(sd), F, C, 3),
        wall_time_s=wall,
        self_found=sd[:, s.self_contact.start].astype(int),
        self_dist=sd[:, s.self_contact.start + 1].copy(),
    )


def _corner_name(foot: int, k: int) -> str:
    return f"replay_corner{foot}_{k}"


class ReplaySeries(NamedTuple):
    """Time series for logs and plots (1 kHz unless said)."""

    times: np.ndarray  # [T] s from the start of the replay (the motion starts at settle_s)
    joint_names: tuple[str, ...]
    q: np.ndarray  # [T, J] simulated upper-body joints
    q_ref: np.ndarray  # [T, J] the plan
    tau_demand: np.ndarray  # [T, J]
    tau_applied: np.ndarray  # [T, J]
    tau_limit: np.ndarray  # [J]
    zmp_xy: np.ndarray  # [T, 2]
    zmp_margin_m: np.ndarray  # [T]
    qpos: np.ndarray  # [T, nq] the whole MuJoCo state, for the 3-D log
    qvel: np.ndarray  # [T, nv]
    ctrl: np.ndarray  # [T, nu] the open-loop controls
    corners_xy: np.ndarray  # [T, F, C, 2]
    foot_contact: np.ndarray  # [T, F] bool
    settle_s: float
    motion_s: float
    plan_zmp_times: np.ndarray | None = None  # [P] s, the plan's rigid-body ZMP (bench.planzmp), 100 Hz
    plan_zmp_xy: np.ndarray | None = None  # [P, 2]
    plan_zmp_margin_m: np.ndarray | None = None  # [P]


def score(
    rm: ReplayModel,
    tr: Trace,
    settle_steps: int,
    motion_steps: int,
    hands_sim: np.ndarray | None = None,
    hands_plan: np.ndarray | None = None,
    max_drop_m: float = 0.15,
) -> tuple[dict[str, Any], ReplaySeries]:
    """The CONTRACT `replay --json` metrics (plus extras) from a trace.

    Windows: `fell` and self-collisions over the whole replay; ZMP and torque from the end of
    the settling (so the first touch-down is not scored) to the end; joint and hand tracking
    during the motion only. `hands_*` [S, H, 3] are hand positions sampled in the motion window.
    """
    T = len(tr.times)
    after = slice(min(settle_steps, T - 1), T)
    during = slice(settle_steps, min(settle_steps + motion_steps + 1, T))
    q_sim = tr.qpos[:, rm.tracked_qadr]
    feet = tr.foot_found > 0
    z = mt.zmp_margins(
        tr.floor_force[after], tr.floor_torque[after], tr.floor_point[after], tr.corners[after, ..., :2], feet[after]
    )
    zmp = np.full((T, 2), np.nan)
    margin = np.full(T, np.nan)
    zmp[after], margin[after] = z.zmp_xy, z.margin_m
    torque = mt.torque_stats(tr.tau_demand[after], rm.tracked_limit)
    legs = mt.torque_stats(tr.tau_held_demand[after], rm.held_limit)
    non_foot = tr.floor_found - tr.foot_found.sum(axis=1)
    fall = mt.fall_check(tr.times, tr.qpos[:, rm.root_qadr + 2], non_foot, max_drop_m=max_drop_m)
    com_end = _end_com_margin(rm, tr)
    if not fall.fell and com_end < 0.0:  # tipping over at the end: a longer hold would see it fall
        fall = fall._replace(fell=True, first_fall_time_s=float(tr.times[-1]))
    self_contacts = tr.all_found - tr.floor_found
    hands = mt.hand_error(hands_sim, hands_plan) if hands_sim is not None else mt.HandError(float("nan"), float("nan"))
    names = rm.layout.tracked_joints
    m = rm.model
    passive = bool(np.any(m.dof_damping[rm.tracked_dadr] > 0) or np.any(m.dof_frictionloss[rm.tracked_dadr] > 0))
    metrics: dict[str, Any] = {
        "fell": fall.fell,
        "min_zmp_margin_m": float(z.margin_m.min()),
        "zmp_outside_fraction": float(np.mean(z.margin_m < 0.0)),
        "max_torque_demand_ratio": torque.max_ratio,
        "torque_saturation_fraction": torque.saturation_fraction,
        "joint_rmse_rad": mt.joint_rmse(q_sim[during], tr.q_ref[during]),
        "hand_error_m": hands.rms_m,
        "self_collision_steps": int(np.count_nonzero(self_contacts > 0)),
        **_self_contact(rm, tr),
        "sim_time_s": float(T * rm.dt),
        "wall_time_s": tr.wall_time_s,
        # extras
        "hand_error_max_m": hands.max_m,
        "hand_error_is": "RMS over the motion's 1 kHz samples and both hands of |p_sim - p_plan|, pelvis frame",
        "pelvis_drop_m": fall.pelvis_drop_m,
        "end_com_margin_m": com_end,
        "fell_is": (
            f"the pelvis drops more than {max_drop_m:g} m, a body other than a foot touches the floor, or "
            "the replay ends with the centre of mass outside the support polygon (tipping over)"
        ),
        "fall_time_s": fall.first_fall_time_s,
        "non_foot_floor_contact": fall.non_foot_floor_contact,
        "median_zmp_margin_m": float(np.median(z.margin_m)),
        "max_torque_demand_ratio_per_joint": dict(zip(names, map(float, torque.max_ratio_per_joint), strict=True)),
        "torque_saturation_fraction_per_joint": dict(
            zip(names, map(float, torque.saturation_fraction_per_joint), strict=True)
        ),
        "leg_max_torque_demand_ratio": legs.max_ratio,
        "leg_torque_saturation_fraction": legs.saturation_fraction,
        "torque_demand_is": (
            "sum of the joint's position (kp), velocity (kv) and feed-forward (plan RNEA) actuators before "
            "MuJoCo's clamp at the effort limit; upper-body joints; "
            + ("passive joint damping/friction kept in the model" if passive else "no passive joint damping/friction")
        ),
        "self_collision_is": (
            "1 kHz steps with any contact between two robot bodies; MuJoCo excludes bodies welded "
            "together, one joint apart, or touching at the standing posture, and the robot TOML's "
            "[mujoco] exclude_unreachable / exclude_held pairs (robots/README.md)"
        ),
        "rate_hz": 1.0 / rm.dt,
        "settle_s": settle_steps * rm.dt,  # rest -> start posture, then held (not scored but for falls)
        "motion_s": motion_steps * rm.dt,
        "hold_s": (T - settle_steps - motion_steps) * rm.dt,
        "no_support_margin_m": mt.NO_SUPPORT_MARGIN_M,
    }
    series = ReplaySeries(
        times=tr.times,
        joint_names=names,
        q=q_sim,
        q_ref=tr.q_ref,
        tau_demand=tr.tau_demand,
        tau_applied=tr.tau_applied,
        tau_limit=rm.tracked_limit,
        zmp_xy=zmp,
        zmp_margin_m=margin,
        qpos=tr.qpos,
        qvel=tr.qvel,
        ctrl=tr.ctrl,
        corners_xy=tr.corners[..., :2],
        foot_contact=feet,
        settle_s=settle_steps * rm.dt,
        motion_s=motion_steps * rm.dt,
    )
    return metrics, series


def _self_contact(rm: ReplayModel, tr: Trace) -> dict[str, Any]:
    """Robot-robot contact figures (bench.selfcollision.replay_self_contact) of a trace."""
    from bench.selfcollision import replay_self_contact

    if tr.self_found is None:
        return {}
    return replay_self_contact(rm.model, tr.qpos, tr.self_found, tr.self_dist, rm.layout.floor_geom)


def _end_com_margin(rm: ReplayModel, tr: Trace) -> float:
    """Signed distance of the robot's centre of mass (floor projection) at the last sample to the
    support polygon of the feet then on the floor (no foot: NO_SUPPORT_MARGIN_M)."""
    d = mujoco.MjData(rm.model)
    d.qpos[:] = tr.qpos[-1]
    mujoco.mj_kinematics(rm.model, d)
    mujoco.mj_comPos(rm.model, d)
    com = d.subtree_com[rm.root_id, :2]
    feet = tr.foot_found[-1] > 0
    corners = tr.corners[-1, ..., :2].reshape(1, -1, 2)
    active = np.repeat(feet, tr.corners.shape[2])[None]
    return float(mt.signed_distance_batch(com[None], corners, active)[0])


def floor_wrench(
    model: mujoco.MjModel, data: mujoco.MjData, floor_geom: str = "floor"
) -> tuple[np.ndarray, np.ndarray]:
    """Net force and moment about the world origin that the floor exerts on the robot, summed
    over `data.contact` with `mj_contactForce` (the per-contact route; the replay's contact
    sensor is the same sum done in C)."""
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, floor_geom)
    force, torque = np.zeros(3), np.zeros(3)
    f6 = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        if floor not in (c.geom1, c.geom2) or c.efc_address < 0:
            continue
        mujoco.mj_contactForce(model, data, i, f6)
        frame = c.frame.reshape(3, 3)  # rows: normal, tangents (world)
        f = frame.T @ f6[:3]  # force of geom1 on geom2, world
        t = frame.T @ f6[3:]
        if c.geom2 == floor:  # we want the floor on the robot
            f, t = -f, -t
        force += f
        torque += t + np.cross(c.pos, f)
    return force, torque


# --- the benchmark protocol on a Robot ----------------------------------------------------------
class ReplayResult(NamedTuple):
    metrics: dict[str, Any]  # the CONTRACT `replay --json` fields, plus extras
    series: ReplaySeries
    robot: str
    rrd_path: str | None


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


def leg_feed_forward(
    robot: Any,
    q_up: np.ndarray,
    qd_up: np.ndarray,
    qdd_up: np.ndarray,
    every: int = 10,
    legs: LegMotion | None = None,
) -> np.ndarray:
    """Leg torques [T, L] (`robot.leg_joint_names` order) that hold the standing posture while the
    upper body plays q_up, qd_up, qdd_up [T, J] (`robot.upper_joint_names` order): inverse dynamics
    of the free-flyer model with the pelvis and the feet still,
        M(q) a + h(q, v) = S^T tau + sum_corners J_k^T f_k,
    the floor's forces f_k at the sole corners chosen so that they supply the wrench the base rows
    ask for as the soles can (bench.footforce: each f_k in the friction pyramid, the closest
    realisable wrench, evenly spread), tau_legs = the leg rows minus sum J_k^T f_k.
    `legs` (bench.balance.LegMotion: pelvis translation [T, 3] and leg joints [T, L], with their
    derivatives) moves the pelvis and the legs instead, the feet still.
    Without it the legs' PD sags under gravity and under the upper body's reaction (Talos
    leans back 0.024 rad standing still, the centre of pressure moves with the lean) and the
    robot no longer sees the plan's ZMP. A least-norm split of the wrench between two foot
    wrenches instead asks the ankles for moments the soles cannot carry and rocks the robot
    (G1: 0.6-1.2 rad/s at the pelvis on a slow clip). Computed every `every` samples, linear in
    between."""
    import pinocchio as pin

    wb = WholeBody(robot)
    full, data = wb.model, wb.data
    R = wb.base0.rotation
    edges = pyramid_edges(0.8 * float(robot.spec.mujoco.friction[0]))
    corners = [(f, np.asarray(s.corners, dtype=float)) for f, s in zip(wb.foot_frames, robot.soles, strict=True)]

    def corner_jacobians(q: np.ndarray) -> np.ndarray:
        pin.computeJointJacobians(full, data, q)
        pin.updateFramePlacements(full, data)
        Jk = []
        for f, cs in corners:
            J = pin.getFrameJacobian(full, data, f, pin.LOCAL_WORLD_ALIGNED)
            for c in cs:
                Jk.append(J[:3] - pin.skew(data.oMf[f].rotation @ c) @ J[3:])  # the corner point, world axes
        return np.array(Jk)  # [K, 3, nv]

    Jk = corner_jacobians(wb.q0)  # the pelvis and feet still: the standing posture's
    T = len(q_up)
    rows = np.unique(np.r_[np.arange(0, T, max(1, every)), T - 1])
    tau = np.empty((len(rows), full.nv))
    q, v, a = wb.q0.copy(), np.zeros(full.nv), np.zeros(full.nv)
    if legs is None:
        for n, k in enumerate(rows):
            q[wb.upper_q], v[wb.upper_v], a[wb.upper_v] = q_up[k], qd_up[k], qdd_up[k]
            tau[n] = pin.rnea(full, data, q, v, a)
        fk = CornerForces(Jk[:, :, :6], edges).solve(tau[:, :6])  # [N, K, 3]
        out = tau[:, wb.legs_v] - np.einsum("kil,nki->nl", Jk[:, :, wb.legs_v], fk)
    else:
        out = np.empty((len(rows), len(wb.legs_v)))
        for n, k in enumerate(rows):
            q[wb.upper_q], v[wb.upper_v], a[wb.upper_v] = q_up[k], qd_up[k], qdd_up[k]
            off, vel, acc, ql, qdl, qddl = (x[k] for x in legs)
            q[:3], v[:3], a[:3] = wb.q0[:3] + off, R.T @ vel, R.T @ acc
            q[wb.legs_q], v[wb.legs_v], a[wb.legs_v] = ql, qdl, qddl
            Jk = corner_jacobians(q)
            t = pin.rnea(full, data, q, v, a)
            fk = CornerForces(Jk[:, :, :6], edges).solve(t[:6])[0]
            out[n] = t[wb.legs_v] - np.einsum("kil,ki->l", Jk[:, :, wb.legs_v], fk)
    if len(rows) == T:
        return out
    k = np.arange(T)
    return np.stack([np.interp(k, rows, out[:, i]) for i in range(out.shape[1])], axis=1)


def _quintic_to_rest(
    q0: np.ndarray, v0: np.ndarray, a0: np.ndarray, q1: np.ndarray, duration: float, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q, qd, qdd [n + 1, J] of the quintic from (q0, v0, a0) to (q1, 0, 0) over `duration`,
    sampled every dt from 0 to duration."""
    Tq = float(duration)
    t = np.linspace(0.0, Tq, int(round(Tq / dt)) + 1)[:, None]
    d = q1 - q0 - v0 * Tq - 0.5 * a0 * Tq**2  # what the cubic-and-up terms must add
    # c3, c4, c5 from q(T) = q1, q'(T) = 0, q''(T) = 0
    M = np.array([[Tq**3, Tq**4, Tq**5], [3 * Tq**2, 4 * Tq**3, 5 * Tq**4], [6 * Tq, 12 * Tq**2, 20 * Tq**3]])
    rhs = np.stack([d, -v0 - a0 * Tq, -a0])  # [3, J]
    c3, c4, c5 = np.linalg.solve(M, rhs)
    q = q0 + v0 * t + 0.5 * a0 * t**2 + c3 * t**3 + c4 * t**4 + c5 * t**5
    qd = v0 + a0 * t + 3 * c3 * t**2 + 4 * c4 * t**3 + 5 * c5 * t**4
    qdd = a0 + 6 * c3 * t + 12 * c4 * t**2 + 20 * c5 * t**3
    return q, qd, qdd


def _hands(model: Any, frames: list[int], q: np.ndarray) -> np.ndarray:
    """Positions [T, H, 3] of frames in the fixed-base (pelvis) model at each row of q."""
    import pinocchio as pin

    data = model.createData()
    out = np.empty((len(q), len(frames), 3))
    for t, qt in enumerate(q):
        pin.forwardKinematics(model, data, qt)
        for h, f in enumerate(frames):
            out[t, h] = pin.updateFramePlacement(model, data, f).translation
    return out


def replay(
    robot: Any,
    motion: Motion,
    *,
    human: Any = None,
    rrd_path: str | None = None,
    settle_s: float = 1.0,
    hold_s: float = 1.0,
    hand_rate_hz: float = 100.0,
    blend_s: float = 0.6,
    blend_speed: float = 0.5,
    stop_s: float = 0.3,
    qvel0: np.ndarray | None = None,
    model: ReplayModel | None = None,
    leg_feedforward: bool = True,
    balance: str | None = None,
) -> ReplayResult:
    """Replay `motion` (joints: the robot's upper body, any order) on `robot` and score it.

    The robot starts standing in its rest posture (`robot.standing_q`: a posture its model is
    known to stand in, free of self-contacts), moves to the motion's start posture during the
    first `blend_s` of the settling (quintic, rest to rest: starting inside a self-colliding start
    posture would kick the robot; longer, and the settling with it, where a joint would pass
    `blend_speed` of its velocity limit), holds it for the rest of `settle_s`, then plays the motion and
    holds its end posture `hold_s`. `human` (a HumanMotion) is drawn beside the robot in the rerun log at `rrd_path`.
    Hand error is sampled at `hand_rate_hz` (pinocchio FK of the upper-body model, pelvis frame).
    `qvel0` [nv] starts the robot moving (a push); `model` replaces the robot's replay model
    (e.g. one with other limits, built with `ReplayModel(robot.mj_spec(), robot_layout(robot))`).
    """
    t_build = time.perf_counter()
    rm = model if model is not None else replay_model(robot)  # compiled once per process: not timed
    wall0 = time.perf_counter()
    build_s = wall0 - t_build
    names = rm.layout.tracked_joints
    missing = [j for j in names if j not in motion.joint_names]
    if missing:
        from bench.errors import BadInput

        raise BadInput(f"the motion lacks upper-body joints of {robot.name}: {', '.join(missing)}")
    cols = [motion.joint_names.index(j) for j in names]
    dt = rm.dt
    rest = np.asarray(robot.upper_rest_q, dtype=float)
    lim = robot.limits
    order = [list(robot.upper_joint_names).index(j) for j in names]
    start = motion.sample(np.array([motion.t_start])).q[0, cols]
    # the move to the start posture (a quintic peaks at 1.875 x its mean speed) at most at
    # `blend_speed` of each joint's velocity limit: a large posture change made in a fixed 0.6 s
    # kicked Talos over before its motion began
    needed = float(np.max(1.875 * np.abs(start - rest[order]) / (blend_speed * np.asarray(lim.qd_max)[order])))
    if settle_s > blend_s and needed > blend_s:
        settle_s, blend_s = settle_s + needed - blend_s, needed
    n_settle = int(round(settle_s / dt))
    n_motion = int(np.ceil(motion.duration_s / dt - 1e-9))
    n_hold = int(round(hold_s / dt))
    T = n_settle + n_motion + n_hold
    k = np.arange(T)
    s = motion.sample(motion.t_start + (k - n_settle) * dt)
    q_ref, qd_ref, qdd_ref = (np.array(a[:, cols]) for a in s)
    n_blend = int(round(blend_s / dt)) if n_settle > 1 else 0
    n_blend = min(n_blend, n_settle - 1)
    if n_blend > 0 and np.abs(q_ref[0] - rest).max() > 1e-9:
        # from the standing rest posture to the motion's start posture (quintic, rest to rest)
        tau = np.arange(n_blend + 1) / n_blend
        sb = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        sd = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / (n_blend * dt)
        sdd = (60 * tau - 180 * tau**2 + 120 * tau**3) / (n_blend * dt) ** 2
        delta = q_ref[0] - rest
        q_ref[: n_blend + 1] = rest + sb[:, None] * delta
        qd_ref[: n_blend + 1] = sd[:, None] * delta
        qdd_ref[: n_blend + 1] = sdd[:, None] * delta
    end_speed = np.abs(qd_ref[min(n_settle + n_motion, T - 1)]) if n_motion > 0 else np.zeros(len(names))
    n_stop = min(int(round(stop_s / dt)), n_hold)
    if n_stop > 1 and n_motion > 0 and end_speed.max() > 1e-6:
        # a plan that ends moving comes to rest (a quintic from its end state, stopping where a
        # constant deceleration would, within the position limits) instead of stopping dead
        k0 = n_settle + n_motion
        span = slice(k0, k0 + n_stop + 1)
        q_stop = np.clip(
            q_ref[k0] + 0.5 * stop_s * qd_ref[k0], np.asarray(lim.q_min)[order], np.asarray(lim.q_max)[order]
        )
        stop = _quintic_to_rest(q_ref[k0], qd_ref[k0], qdd_ref[k0], q_stop, n_stop * dt, dt)
        q_ref[span], qd_ref[span], qdd_ref[span] = stop
        q_ref[k0 + n_stop + 1 :] = q_stop
    upper = robot.upper_model
    # the fixed-base upper model orders joints as upper_joint_names (== names)
    tau_ff = torques(upper, q_ref, qd_ref, qdd_ref)
    held_order = [robot.leg_joint_names.index(j) for j in rm.layout.held_joints]
    every = max(1, int(round(0.01 / dt)))  # the plan's ZMP and the balance: every 10 ms
    coarse = np.unique(np.r_[np.arange(0, T, every), T - 1])
    legs = held_ref = bp = None
    if balance not in (None, "none"):
        if balance != "cart-table":
            from bench.errors import BadInput

            raise BadInput(f"unknown balance {balance!r} (known: none, cart-table)")
        from bench.balance import cart_table

        if len(coarse) >= 4:
            bp = cart_table(robot, coarse * dt, q_ref[coarse], qd_ref[coarse], qdd_ref[coarse])
            legs = bp.sample(k * dt)
            held_ref = (legs.q[:, held_order], legs.qd[:, held_order])
    held_ff = None
    if leg_feedforward:
        held_ff = leg_feed_forward(robot, q_ref, qd_ref, qdd_ref, legs=legs)[:, held_order]
    qpos0 = np.asarray(robot.mj.standing_qpos, dtype=float).copy()
    qpos0[rm.tracked_qadr] = q_ref[0]
    tr = simulate(rm, qpos0, q_ref, qd_ref, tau_ff, qvel0, held_ff, held_ref)

    step = max(1, int(round(1.0 / (hand_rate_hz * dt))))
    rows = np.arange(n_settle, min(n_settle + n_motion + 1, T), step)
    frames = [upper.getFrameId(robot.keypoint_frames[h]) for h in ("right_hand", "left_hand")]
    hands_sim = _hands(upper, frames, tr.qpos[rows][:, rm.tracked_qadr])
    hands_plan = _hands(upper, frames, q_ref[rows])
    metrics, series = score(rm, tr, n_settle, n_motion, hands_sim, hands_plan)
    metrics["hand_error_is"] = (
        f"RMS over the motion sampled at {1.0 / (step * dt):g} Hz and both hands of |p_sim - p_plan|, "
        "pelvis frame (fixed-base upper-body kinematics)"
    )
    metrics["robot"] = robot.name
    scored = coarse[coarse >= min(n_settle, T - 1)]
    metrics["balance"] = "none" if bp is None else "cart-table"
    if bp is None:
        pz = plan_zmp(robot, scored * dt, q_ref[scored], qd_ref[scored], qdd_ref[scored])
    else:
        inside = coarse >= min(n_settle, T - 1)
        before = hull_margin(bp.zmp_plan[inside], bp.support_hull)
        metrics["plan_zmp_before_balance_min_margin_m"] = float(before.min())
        after = bp.zmp_after[inside]
        pz = PlanZmp(scored * dt, after, hull_margin(after, bp.support_hull))
        metrics["pelvis_shift_max_m"] = float(np.abs(bp.base_offset).max())
    series = series._replace(plan_zmp_times=pz.times, plan_zmp_xy=pz.zmp_xy, plan_zmp_margin_m=pz.margin_m)
    metrics["plan_zmp_min_margin_m"] = pz.min_margin_m
    metrics["plan_zmp_outside_fraction"] = float(np.mean(pz.margin_m < 0.0))
    metrics["plan_zmp_is"] = (
        "rigid-body ZMP of the commanded motion (the upper body's, with the pelvis and legs at "
        "standing, or moved by the balance) "
        f"(pinocchio RNEA, every {every * dt * 1e3:g} ms of the scored window): < 0, the command itself "
        "asks the floor for a moment outside the soles"
    )
    metrics["blend_s"] = n_blend * dt
    metrics["end_speed_rad_s"] = float(end_speed.max()) if len(end_speed) else 0.0
    metrics["stop_s"] = n_stop * dt if end_speed.max(initial=0.0) > 1e-6 else 0.0
    metrics["leg_control_is"] = (
        "PD to the standing posture" if bp is None else "PD to the cart-table legs (bench.balance)"
    ) + (" + inverse-dynamics feed-forward (bench.replay.leg_feed_forward)" if held_ff is not None else "")
    metrics["rollout_wall_time_s"] = tr.wall_time_s
    metrics["model_build_s"] = build_s
    written = None
    if rrd_path is not None:
        from bench import rrlog

        t_log = time.perf_counter()
        written = str(rrlog.write_replay(rrd_path, robot, rm, series, human=human, motion=motion))
        metrics["log_wall_time_s"] = time.perf_counter() - t_log
    metrics["wall_time_s"] = time.perf_counter() - wall0  # control, simulation, metrics, log
    metrics["real_time_factor"] = metrics["sim_time_s"] / metrics["wall_time_s"]
    return ReplayResult(metrics, series, robot.name, written)
