"""`held`: the legs held at the standing posture by PD plus the inverse-dynamics feed-forward that
keeps them there while the upper body moves; the upper body PD (the robot's gains) plus the plan's
RNEA torque. Open loop: every control is computed in advance and run by mujoco.rollout.
A whole-body plan (ControlSetup.legs: methods/alm_zmp.py's pelvis and legs) is followed instead:
the legs PD to the plan's legs plus the inverse-dynamics torque of the plan's whole body, the
pelvis free (it goes where the legs take it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from bench.footforce import CornerForces, pyramid_edges
from bench.planzmp import WholeBody, plan_zmp
from bench.replay.controllers.base import Command, ControlSetup, register
from bench.wholebody import whole_body_plan_zmp

if TYPE_CHECKING:
    from bench.balance import LegMotion


class Held:
    name = "held"
    description = "legs held at the standing posture (PD + inverse-dynamics feed-forward), open loop"

    def __init__(self, leg_feedforward: bool = True):
        self.leg_feedforward = leg_feedforward

    def prepare(self, setup: ControlSetup) -> Command:
        """Legs held at standing, or, for a whole-body plan (setup.legs), PD to the plan's legs
        plus their feed-forward, the pelvis free (it goes where the legs take it)."""
        tl, scored, legs = setup.timeline, setup.scored, setup.legs
        if legs is None:
            pz = plan_zmp(setup.robot, scored * tl.dt, tl.q[scored], tl.qd[scored], tl.qdd[scored])
        else:
            pz = whole_body_plan_zmp(setup.robot, scored * tl.dt, tl, legs, scored)
        ctrl, held_ff = open_loop_controls(setup, legs, self.leg_feedforward)
        balance = None if legs is None else "plan"
        metrics = {"balance": balance or "none", "leg_control_is": leg_control_is(balance, held_ff is not None)}
        return Command(ctrl, None, pz, metrics)


def open_loop_controls(
    setup: ControlSetup, legs: LegMotion | None, leg_feedforward: bool
) -> tuple[np.ndarray, np.ndarray | None]:
    """The controls [T, nu] (and the legs' feed-forward [T, L] or None): upper body PD + the plan's
    torque, legs PD to the standing posture (or to `legs`) + their inverse-dynamics feed-forward."""
    robot, rm, tl = setup.robot, setup.rm, setup.timeline
    held_order = [robot.leg_joint_names.index(j) for j in rm.layout.held_joints]
    held_ref = None if legs is None else (legs.q[:, held_order], legs.qd[:, held_order])
    held_ff = None
    if leg_feedforward:
        held_ff = leg_feed_forward(robot, tl.q, tl.qd, tl.qdd, legs=legs)[:, held_order]
    return rm.controls(tl.q, tl.qd, setup.tau_ff, held_ff, held_ref), held_ff


def leg_control_is(balance: str | None, feed_forward: bool) -> str:
    target = {None: "the standing posture", "plan": "the plan's legs (a whole-body plan)"}
    return (
        "PD to "
        + target.get(balance, "the cart-table legs (bench.balance)")
        + (" + inverse-dynamics feed-forward (bench.replay.leg_feed_forward)" if feed_forward else "")
    )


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


register(Held())
