"""Balance by the pelvis: the seed paper's ZMP compensation (section VII, after Kajita's cart-table
model), as an option of the replay.

1. The plan's ZMP with the robot standing still (bench.planzmp).
2. That ZMP moved into the support polygon, `margin_m` inside its edges (towards the polygon's
   centroid): the target.
3. The cart-table model (a point mass at the centre of mass height z_c over the ZMP) says
   p = c - (z_c / g) c''. The centre-of-mass correction dc whose cart-table ZMP adds the
   difference dp = target - p solves dc - (z_c / g) dc'' = dp with dc = 0 at both ends (the
   robot starts and ends standing): one banded linear solve per axis (the non-causal limit of
   Kajita's preview control).
4. The pelvis moves horizontally by dc scaled by how much of the centre of mass moves with it
   (the legs' inverse kinematics keep both feet where they stand, the pelvis upright), and the
   whole-body ZMP with the pelvis moving is corrected again the same way (`passes` in all: the
   share and the legs' own dynamics make one pass fall short).

The legs then track the joint trajectories of that inverse kinematics (PD + inverse-dynamics
feed-forward of the moving whole body), the upper body plays the plan unchanged. Where the plan
asks for more than moving the pelvis can give (a ZMP metres outside the soles) the ZMP change asked
of one pass is bounded by `max_zmp_step_m`, the pelvis shift saturates smoothly at `max_shift_m`
(tanh), and the robot may still tip.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin
from scipy.interpolate import make_interp_spline
from scipy.linalg import solve_banded

from bench.planzmp import WholeBody, hull_margin


class LegMotion(NamedTuple):
    """A balance plan sampled at the replay's rate: the pelvis translation and the leg joints."""

    offset: np.ndarray  # [T, 3] pelvis translation from its standing position, world
    offset_d: np.ndarray  # [T, 3] its velocity
    offset_dd: np.ndarray  # [T, 3] its acceleration
    q: np.ndarray  # [T, L] leg joints (robot.leg_joint_names order)
    qd: np.ndarray
    qdd: np.ndarray


class BalancePlan(NamedTuple):
    times: np.ndarray  # [T] s, the samples the plan was made at
    base_offset: np.ndarray  # [T, 3] pelvis translation from its standing position, world
    q_legs: np.ndarray  # [T, L] leg joints (robot.leg_joint_names order)
    zmp_plan: np.ndarray  # [T, 2] the plan's ZMP, pelvis still
    zmp_target: np.ndarray  # [T, 2] the same moved into the soles
    zmp_after: np.ndarray  # [T, 2] whole-body ZMP with the pelvis moving
    support_hull: np.ndarray  # [K, 2] the soles' convex hull the targets were moved into

    def sample(self, times: np.ndarray) -> LegMotion:
        """The plan at `times` (cubic splines; zero motion outside the planned interval)."""
        times = np.asarray(times, float)
        t = np.clip(times, self.times[0], self.times[-1])
        inside = ((times >= self.times[0]) & (times <= self.times[-1]))[:, None]
        out = []
        for values in (self.base_offset, self.q_legs):
            s = make_interp_spline(self.times, values, k=3, bc_type="clamped")
            out += [s(t), s.derivative(1)(t) * inside, s.derivative(2)(t) * inside]
        return LegMotion(*out)


def zmp_target(zmp: np.ndarray, hull: np.ndarray, margin_m: float) -> np.ndarray:
    """Each ZMP [T, 2] moved towards the hull's centroid c until `margin_m` inside (unchanged if it
    is already). In closed form from the hull's half-planes n_i . x <= h_i (outward unit normals):
    on the ray c + s r the room to edge i is h_i - n_i . c - s n_i . r, so the farthest point still
    `margin_m` inside every edge is at s = min over the edges the ray faces (n_i . r > 0) of
    (h_i - n_i . c - margin_m) / (n_i . r), within [0, 1] (0: even the centre is not that far in)."""
    centre = hull.mean(axis=0)
    zmp = np.asarray(zmp, dtype=float)
    out = zmp.copy()
    far = np.flatnonzero((hull_margin(zmp, hull) < margin_m) & np.all(np.isfinite(zmp), axis=1))
    if len(far):
        normals, offsets = _half_planes(hull)
        room = offsets - normals @ centre - margin_m  # [K]
        ray = zmp[far] - centre
        facing = ray @ normals.T  # [F, K]
        reach = np.where(facing > 0, room / np.where(facing > 0, facing, 1.0), np.inf).min(axis=1)
        s = np.clip(reach, 0.0, 1.0) if room.min() >= 0 else np.zeros(len(far))
        out[far] = centre + s[:, None] * ray
    return out


def _half_planes(hull: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals [K, 2] and offsets [K] of a counter-clockwise polygon's edges."""
    edges = np.roll(hull, -1, axis=0) - hull
    normals = np.column_stack([edges[:, 1], -edges[:, 0]]) / np.linalg.norm(edges, axis=1)[:, None]
    return normals, np.einsum("ij,ij->i", normals, hull)


def cart_table_correction(dp: np.ndarray, dt: float, height_m: float, gravity: float) -> np.ndarray:
    """dc [T, n] with dc - (z/g) dc'' = dp and dc = 0 at both ends (central differences)."""
    T = len(dp)
    a = height_m / gravity / dt**2
    ab = np.zeros((3, T))
    ab[0, 1:] = -a
    ab[1, :] = 1.0 + 2.0 * a
    ab[2, :-1] = -a
    ab[1, 0] = ab[1, -1] = 1.0  # Dirichlet rows
    ab[0, 1] = ab[2, -2] = 0.0
    rhs = np.array(dp, float)
    rhs[0] = rhs[-1] = 0.0
    dc = solve_banded((1, 1), ab, rhs)
    dc[0] = dc[-1] = 0.0  # exactly (the factorisation leaves ~1e-12)
    return dc


def leg_ik(wb: WholeBody, offsets: np.ndarray, iterations: int = 4) -> np.ndarray:
    """Leg joints [T, L] that keep both feet at their standing placement with the pelvis
    translated by offsets [T, 3] (orientation kept): Gauss-Newton on each foot's 6-D error."""
    model, data = wb.model, wb.model.createData()
    q = wb.q0.copy()
    targets = wb.foot_placements()
    out = np.empty((len(offsets), len(wb.legs_v)))
    for k, off in enumerate(offsets):
        q[:3] = wb.q0[:3] + off
        for _ in range(iterations):
            pin.framesForwardKinematics(model, data, q)
            pin.computeJointJacobians(model, data, q)
            worst = 0.0
            for f, cols_q, cols_v, target in zip(wb.foot_frames, wb.foot_legs_q, wb.foot_legs_v, targets, strict=True):
                err = pin.log6(data.oMf[f].actInv(target)).vector  # in the foot frame
                J = pin.getFrameJacobian(model, data, f, pin.LOCAL)[:, cols_v]
                q[cols_q] += np.linalg.solve(J, err)
                worst = max(worst, float(np.abs(err).max()))
            if worst < 1e-10:
                break
        out[k] = q[wb.legs_q]
    return out


def com_share(wb: WholeBody, shift_m: float = 0.01) -> np.ndarray:
    """[2] centre-of-mass shift per pelvis shift (x, y), the legs keeping the feet in place."""
    data = wb.model.createData()
    c0 = pin.centerOfMass(wb.model, data, wb.q0)[:2]
    share = np.empty(2)
    for axis in range(2):
        off = np.zeros((1, 3))
        off[0, axis] = shift_m
        q = wb.q0.copy()
        q[:3] += off[0]
        q[wb.legs_q] = leg_ik(wb, off)[0]
        share[axis] = (pin.centerOfMass(wb.model, data, q)[axis] - c0[axis]) / shift_m
    return share


def cart_table(
    robot: Any,
    times: np.ndarray,
    q_up: np.ndarray,
    qd_up: np.ndarray,
    qdd_up: np.ndarray,
    margin_m: float = 0.02,
    passes: int = 4,
    max_shift_m: float = 0.06,
    max_zmp_step_m: float = 0.3,
) -> BalancePlan:
    """The pelvis motion and leg joints [T] that bring the plan's ZMP `margin_m` into the soles
    (see the module docstring). `times` evenly spaced (100 Hz is plenty)."""
    times = np.asarray(times, float)
    dt = float(times[1] - times[0])
    wb = WholeBody(robot)
    hull = wb.support_hull()
    first = wb.zmp(q_up, qd_up, qdd_up)
    target = zmp_target(first, hull, margin_m)
    height = wb.com_height()
    gravity = float(np.linalg.norm(wb.model.gravity.linear))  # the model's, as the ZMP's
    share = com_share(wb)
    offset = np.zeros((len(times), 3))
    zmp = first
    raw = np.zeros((len(times), 2))
    for _ in range(max(1, passes)):
        dp = np.nan_to_num(target - zmp)  # no normal force (NaN ZMP): nothing to move
        norm = np.linalg.norm(dp, axis=1, keepdims=True)
        dp *= np.minimum(1.0, max_zmp_step_m / np.maximum(norm, 1e-12))  # a ZMP metres out: a bounded ask
        raw += cart_table_correction(dp, dt, height, gravity) / share
        offset[:, :2] = max_shift_m * np.tanh(raw / max_shift_m)  # saturates smoothly
        q_legs = leg_ik(wb, offset)
        vel = np.gradient(offset, dt, axis=0)
        acc = np.gradient(vel, dt, axis=0)
        qd_legs = np.gradient(q_legs, dt, axis=0)
        qdd_legs = np.gradient(qd_legs, dt, axis=0)
        zmp = wb.zmp(q_up, qd_up, qdd_up, offset, vel, acc, q_legs, qd_legs, qdd_legs)
    return BalancePlan(times, offset, q_legs, first, target, zmp, hull)
