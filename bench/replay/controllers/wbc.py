"""`wbc`: closed-loop whole-body control, a task-space inverse-dynamics QP every control step
(bench.replay.controllers.wbc_qp) on the Pinocchio free-flyer model of the robot's URDF.

Each control step (every `period_steps` 1 kHz simulation steps, the torque held in between) reads
the simulated state (perfect state estimation: the MuJoCo qpos, qvel converted to Pinocchio's
conventions) and solves for the joint torques that keep both feet flat and still (where they
stood when the controller started; a foot that slipped is held where it is, not pulled back),
track the centre-of-mass reference (bench.replay.controllers.wbc_reference: the plan's centre of
mass moved so that its ZMP stays inside the soles, carried along by the feet's slide, with PD
feedback on the measured centre of mass), keep the pelvis upright, track the plan's upper-body joints (q, qd,
qdd with PD) and regularise the legs toward standing, within the effort limits and with
unilateral contact forces inside the friction pyramids at the sole corners (a corner more than
5 mm off the floor carries nothing). The torque goes to the
`<joint>_ff` motors; at every 1 kHz step the legs' position actuators are given the measured position
(no force) and the velocity actuators the velocity the QP's acceleration reaches by the next step
(a joint velocity loop that adds nothing when the joint follows the QP); MuJoCo still clamps the
sum at the effort limit. A QP that fails keeps the
previous torque.

The upper body's own actuators (the robot's PD, at 1 kHz) track a governed reference: the plan
plus an offset that integrates what the QP's upper-body acceleration gives up of the plan's (and
returns to the plan at kp_governor once it can). The trunk's tracking (torso, waist: the joints on
the way to both hands) ranks below the balance tasks, the arms' above: where the soles or the hips
cannot carry the plan the QP slows the trunk, and the actuators follow, instead of the pelvis and
the centre of mass giving way.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from bench import metrics as mt
from bench.footforce import pyramid_edges
from bench.planzmp import WholeBody, plan_zmp
from bench.replay.controllers.base import Command, ControlSetup, register
from bench.replay.controllers.wbc_qp import Gains, Polygon, TaskSpaceId
from bench.replay.controllers.wbc_reference import com_reference
from bench.wholebody import whole_body_plan_zmp


@dataclass(frozen=True)
class WbcConfig:
    control_hz: float = 250.0
    friction_share: float = 0.8  # of the model's friction coefficient, for the pyramids
    zmp_margin_m: float = 0.01  # the ZMP the balance feedback asks for stays this far inside the soles
    reference_margin_m: float = 0.02  # the centre-of-mass reference's ZMP, inside the soles
    max_com_shift_m: float = 0.08
    zmp_clamp: bool = False  # limit the centre of mass's acceleration to a ZMP inside the soles (off: it tipped
    # Talos on a wave and G1 on a jump clip that stand without it)
    upper_pd: bool = True  # the upper body's position / velocity actuators track the plan (as in held)
    # the reference governor: the upper body's actuators track the plan as governed by the QP (its
    # upper-body acceleration integrated), so that the QP can give up upper-body tracking where the soles
    # cannot carry the plan (the feet's task far above the upper body's) and the arms come back to
    # the plan at kp_governor (1/s^2, critically damped) once they can; False: the plan itself
    governor: bool = True
    kp_governor: float = 100.0
    max_offset_rad: float = 0.5  # the governed reference stays this close to the plan
    # balance first: once a sole tilts this far (rad) the upper body's actuators stop tracking
    # the plan and the QP owns every joint's torque, the upper body a task below the feet and the
    # centre of mass (kp_upper_balance, w_upper_balance); None: never. Off: at 0.05 it rescued
    # Talos punch and G1 expressive-arms but three walks that stand without it fell (soles tilt
    # 0.05 rad in normal walking; 12 of the 24 alm plans fell, against 8 without it)
    balance_first_tilt_rad: float | None = None
    kp_upper_balance: float = 400.0
    w_upper_balance: float = 10.0
    gains: Gains = field(default_factory=Gains)


class Wbc:
    name = "wbc"
    description = (
        "closed-loop whole-body inverse-dynamics QP (pinocchio + DAQP) with centre-of-mass feedback; "
        "perfect state estimation (the simulated state)"
    )

    def __init__(self, config: WbcConfig | None = None):
        self.config = config or WbcConfig()

    def prepare(self, setup: ControlSetup) -> Command:
        tl, scored = setup.timeline, setup.scored
        if setup.legs is None:
            pz = plan_zmp(setup.robot, scored * tl.dt, tl.q[scored], tl.qd[scored], tl.qdd[scored])
        else:  # a whole-body plan (bench.wholebody): its own ZMP
            pz = whole_body_plan_zmp(setup.robot, scored * tl.dt, tl, setup.legs, scored)
        policy = WbcPolicy(setup, self.config)
        metrics = {"state_estimation": "perfect: the simulated MuJoCo state", "control_rate_hz": policy.rate_hz}
        return Command(None, policy, pz, metrics)


class WbcPolicy:
    """The closed loop of one replay (see the module docstring)."""

    def __init__(self, setup: ControlSetup, config: WbcConfig):
        robot, rm, tl = setup.robot, setup.rm, setup.timeline
        self.rm, self.tl, self.cfg = rm, tl, config
        self.period_steps = max(1, int(round(1.0 / (config.control_hz * tl.dt))))
        self.rate_hz = 1.0 / (self.period_steps * tl.dt)
        wb = WholeBody(robot)
        model = wb.model
        self.model = model
        mj_layout = robot.mj
        names = list(robot.joint_names)  # pinocchio's joint order after the free flyer
        m = rm.model
        jid = [m.joint(n).id for n in names]
        self.mj_qadr = m.jnt_qposadr[jid]
        self.mj_dadr = m.jnt_dofadr[jid]
        self.root_qadr = rm.root_qadr
        self.root_dadr = int(m.jnt_dofadr[m.body_jntadr[rm.root_id]])
        idx_v = np.array([model.joints[model.getJointId(n)].idx_v for n in names])
        if not np.array_equal(idx_v, 6 + np.arange(len(names))):
            raise ValueError("the whole-body controller needs one-dof joints in robot.joint_names order")
        tracked = [names.index(j) for j in rm.layout.tracked_joints]
        held = [names.index(j) for j in rm.layout.held_joints]
        self.tracked, self.held = np.array(tracked), np.array(held)
        effort = np.empty(len(names))
        effort[self.tracked], effort[self.held] = rm.tracked_limit, rm.held_limit
        corners = [np.asarray(s.corners, float) for s in robot.soles]
        edges = pyramid_edges(config.friction_share * float(robot.spec.mujoco.friction[0]))
        gains = config.gains
        self.governor = config.governor and config.upper_pd
        if self.governor:  # the upper-body task's PD acts on the governed reference's offset
            gains = dataclasses.replace(gains, kp_upper=config.kp_governor)
        trunk = 6 + np.intersect1d(self.tracked, trunk_joints(model, robot))
        self.qp = TaskSpaceId(
            model, wb.foot_frames, corners, edges, effort, 6 + self.tracked, 6 + self.held, gains, trunk
        )
        # the governed reference minus the plan (upper joints): offset, its rate and acceleration
        self.offset = np.zeros((3, len(self.tracked)))
        self.offset_max = 0.0
        self.offset_dv = np.zeros(len(self.tracked))
        self.legs_ref = np.asarray(mj_layout.standing_qpos, float)[self.mj_qadr[self.held]]
        self.pelvis_ref = wb.base0.rotation.copy()
        coarse = setup.coarse
        self.com = com_reference(
            robot,
            coarse * tl.dt,
            tl.q[coarse],
            tl.qd[coarse],
            tl.qdd[coarse],
            margin_m=config.reference_margin_m,
            max_shift_m=config.max_com_shift_m,
        )
        self.plan_legs = None  # a whole-body plan: the leg posture task follows its legs
        if setup.legs is not None:
            self.plan_legs = setup.legs.q[:, [robot.leg_joint_names.index(names[i]) for i in held]]
        times = np.arange(tl.steps) * tl.dt
        self.com_ref = self.com.sample(times)
        self.feet_ref: list[pin.SE3] | None = None
        self.tau = np.zeros(len(names))
        self.accel = np.zeros(len(names))
        self.ctrl = np.zeros(m.nu)
        # the actuators set at every step, and the joints they read (upper body, then legs)
        both = np.r_[self.tracked, self.held]
        self.pos_acts, self.vel_acts = np.r_[rm.act_pos, rm.held_pos], np.r_[rm.act_vel, rm.held_vel]
        self.pos_qadr, self.vel_dadr, self.both = self.mj_qadr[both], self.mj_dadr[both], both
        self.accel_dt = np.zeros(len(both))  # the QP's acceleration x dt, in that order
        self.solve_s: list[float] = []
        self.failures = self.torque_active = self.friction_active = 0
        self.upper_pd = config.upper_pd
        self.balance_first_s: float | None = None

    def state(self, qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pinocchio q (xyzw quaternion), v (base velocity in the base frame) of a MuJoCo state."""
        r, d = self.root_qadr, self.root_dadr
        q = np.empty(self.model.nq)
        q[:3] = qpos[r : r + 3]
        w, x, y, z = qpos[r + 3 : r + 7]
        q[3:7] = (x, y, z, w)
        q[7:] = qpos[self.mj_qadr]
        R = pin.Quaternion(w, x, y, z).toRotationMatrix()
        v = np.empty(self.model.nv)
        v[:3] = R.T @ qvel[d : d + 3]  # MuJoCo: world linear velocity; pinocchio: base frame
        v[3:6] = qvel[d + 3 : d + 6]  # both: angular velocity in the base frame
        v[6:] = qvel[self.mj_dadr]
        return q, v

    def __call__(self, k: int, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        if k % self.period_steps == 0:
            self._solve(k, qpos, qvel)
        u = self.ctrl
        # position actuators at the measured position (no force); velocity actuators at the
        # velocity the QP's acceleration reaches by the next step: MuJoCo integrates their
        # damping implicitly (an added inertia kv dt, 100x a G1 wrist's), which then adds nothing
        # when the joint accelerates as planned and holds it to that acceleration between solves
        # (the legs only while the upper body's actuators track the plan: they are set below)
        n = len(self.held) if self.upper_pd else len(self.both)
        u[self.pos_acts[-n:]] = qpos[self.pos_qadr[-n:]]
        u[self.vel_acts[-n:]] = qvel[self.vel_dadr[-n:]] + self.accel_dt[-n:]
        if self.upper_pd:
            off = self.offset
            u[self.rm.act_pos], u[self.rm.act_vel] = self.tl.q[k] + off[0], self.tl.qd[k] + off[1]
            if self.governor:  # on to the next step (semi-implicit Euler; offset_dv: off[2] dt)
                off[1] += self.offset_dv
                off[0] += off[1] * self.tl.dt
                if np.abs(off[0]).max() > self.cfg.max_offset_rad:
                    self._bound_offset()
        return u.copy()

    def _bound_offset(self) -> None:
        """The governed reference within max_offset_rad of the plan, stopped where it reaches it
        (no wind-up: a joint held at its limit or an arm the QP keeps giving up stays bounded)."""
        off, m = self.offset, self.cfg.max_offset_rad
        out = np.abs(off[0]) > m
        off[0, out] = np.sign(off[0, out]) * m
        off[1, out] = 0.0

    def _solve(self, k: int, qpos: np.ndarray, qvel: np.ndarray) -> None:
        q, v = self.state(qpos, qvel)
        if self.feet_ref is None:  # the contacts are where the feet stand when control starts
            pin.framesForwardKinematics(self.model, self.qp.data, q)
            self.feet_ref = [pin.SE3(self.qp.data.oMf[f]) for f in self.qp.feet]
            corners = np.concatenate(
                [c @ f.rotation.T + f.translation for c, f in zip(self.qp.corners, self.feet_ref, strict=True)]
            )
            if self.cfg.zmp_clamp:
                self.qp.support = Polygon(mt.support_polygon(corners[:, :2]), self.cfg.zmp_margin_m)
        tl = self.tl
        com = tuple(c[k] for c in self.com_ref)
        upper = (tl.q[k], tl.qd[k], tl.qdd[k])
        legs_ref = self.legs_ref if self.plan_legs is None else self.plan_legs[k]
        governed = (tl.q[k] + self.offset[0], tl.qd[k] + self.offset[1]) if self.governor else None
        sol = self.qp.solve(q, v, self.feet_ref, com, self.pelvis_ref, upper, legs_ref, governed)
        if self.upper_pd and self.cfg.balance_first_tilt_rad is not None:
            self._balance_first(k)
        self.solve_s.append(sol.solve_s)
        if sol.ok:
            self.tau, self.accel = sol.tau, sol.a[6:]
            self.accel_dt = self.accel[self.both] * self.tl.dt
            if self.governor:
                self.offset[2] = self.accel[self.tracked] - tl.qdd[k]
                self.offset_dv = self.offset[2] * tl.dt
                self.offset_max = max(self.offset_max, float(np.abs(self.offset[0]).max()))
            self.torque_active += sol.torque_bound_active
            self.friction_active += sol.friction_bound_active
        else:
            self.failures += 1
        rm, u = self.rm, self.ctrl
        u[rm.act_ff], u[rm.held_ff] = self.tau[self.tracked], self.tau[self.held]

    def _balance_first(self, k: int) -> None:
        """Switch to balance first (for the rest of the replay) once a sole tilts past the threshold."""
        data = self.qp.data
        tilt = max(
            float(np.arccos(np.clip(data.oMf[f].rotation[:, 2] @ ref.rotation[:, 2], -1.0, 1.0)))
            for f, ref in zip(self.qp.feet, self.feet_ref, strict=True)
        )
        if tilt > self.cfg.balance_first_tilt_rad:
            self.upper_pd = self.governor = False
            self.balance_first_s = k * self.tl.dt
            self.qp.set_upper_task(self.cfg.kp_upper_balance, self.cfg.w_upper_balance)

    def figures(self) -> dict[str, Any]:
        n = max(1, len(self.solve_s))
        t = np.asarray(self.solve_s) * 1e6
        return {
            "wbc_qp_solves": len(self.solve_s),
            "wbc_qp_failures": self.failures,
            "wbc_qp_solve_us_median": float(np.median(t)) if len(t) else float("nan"),
            "wbc_qp_solve_us_p95": float(np.percentile(t, 95)) if len(t) else float("nan"),
            "wbc_qp_solve_us_max": float(t.max()) if len(t) else float("nan"),
            "wbc_torque_bound_active_fraction": self.torque_active / n,
            "wbc_friction_bound_active_fraction": self.friction_active / n,
            "wbc_com_shift_max_m": float(np.abs(self.com.shift).max()) if len(self.com.shift) else 0.0,
            # when the controller put balance before upper-body tracking (s from the replay's start; None: never)
            "wbc_balance_first_s": self.balance_first_s,
            # the most the governed upper-body reference departed from the plan (rad, any joint)
            "wbc_governor_offset_max_rad": self.offset_max,
        }


def trunk_joints(model: pin.Model, robot) -> np.ndarray:
    """The joints (indices after the free flyer) on the way from the pelvis to both hands: the
    torso / waist joints that carry the whole upper body."""
    chains = []
    for key in ("left_hand", "right_hand"):
        joint = model.frames[model.getFrameId(robot.keypoint_frames[key])].parentJoint
        chains.append(set(model.supports[joint]))
    common = sorted(j for j in set.intersection(*chains) if j > 1)  # 0: the universe, 1: the free flyer
    return np.array([model.joints[j].idx_v - 6 for j in common], dtype=int)


register(Wbc())
