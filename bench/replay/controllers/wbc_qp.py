"""One whole-body inverse-dynamics QP (TSID-style) on the Pinocchio free-flyer model.

Decision variables x = [w (K E), a (nv)]: for every sole corner k, the weights w_ke >= 0 of the
E edges of a friction pyramid (bench.footforce.pyramid_edges), so that the corner force
f_k = sum_e w_ke e_e is unilateral and inside the friction cone by construction (simple bounds,
cheap for an active-set solver), and the generalised acceleration. Constraints:
  - the floating base's dynamics: M_b a + h_b = sum_k J_k,b^T f_k (6 equalities);
  - the joint torques tau = M_j a + h_j - sum_k J_k,j^T f_k within the effort limits.
Cost: weighted least squares of task accelerations (each `A x = b` with PD feedback in b):
both feet flat (height, roll, pitch: PD) and still (x, y, yaw: damping only, a foot that slipped
is not pulled back; the centre-of-mass reference moves with the feet), centre-of-mass tracking,
pelvis orientation, upper-body joints tracking the plan, leg posture, optionally the centroidal
angular momentum damped, and a small regularisation of the corner forces. The feet are a cost
(weight 1e6, far above the rest), not an equality, so the QP is always feasible (the torque rows
with a free acceleration have a solution): when the plan asks the floor for more than the soles
can give, the feet give way in the solution as they would on the robot.
Solver: DAQP (dual active set), warm-started from the previous solve's active set. Every matrix
is allocated once and filled in place; the selection tasks only add to H's diagonal.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import NamedTuple

import daqp
import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class Gains:
    """Task weights (dimensionless, on accelerations in m/s^2 or rad/s^2) and PD gains (1/s^2, 1/s)."""

    # far above the rest: the QP gives up the centre of mass and the posture before it tips a sole
    # (1e3 let a foot roll onto its edge: G1 arabesque and walk clips fell)
    w_foot: float = 1e6
    w_com: float = 10.0
    w_pelvis: float = 10.0
    w_upper: float = 100.0
    # the trunk (the joints on the way to both hands: torso, waist) below the balance tasks
    # (TSID's order: feet, centre of mass, pelvis, then the trunk's tracking): where the hips or
    # the soles cannot carry the plan the QP slows the trunk (the controller's governed reference)
    # rather than let the pelvis and the centre of mass go. At w_upper (100) Talos punch fell at
    # 7.2 s with its hip pitch torques at the limit (the torso's swing is what they carry); the
    # whole upper body at 1 stood it but G1 swordplay, which held stands, fell; None: w_upper
    w_trunk: float | None = 1.0
    w_legs: float = 1e-2
    w_force: float = 1e-3  # on the corner edge weights (in units of an even share of the weight)
    w_accel: float = 1e-6  # regularisation of every acceleration
    w_angmom: float = 0.0  # the centroidal angular momentum (per unit mass) damped toward zero
    kd_angmom: float = 10.0
    kp_foot: float = 400.0  # on the sole's height, roll and pitch: flat on the floor
    # on its slide (x, y, yaw, local axes): a foot that slipped is not pushed back (that asks the
    # floor for the tangential force that made it slip; MuJoCo's friction creeps under it), it is
    # held still where it is and the centre-of-mass reference moves with the feet (follow_feet)
    kp_foot_slide: float = 0.0
    kp_com: float = 60.0
    kp_pelvis: float = 200.0
    # 0: the QP asks the upper body for the plan's acceleration and the joints' own PD actuators
    # (the robot's gains, as under held) do the feedback; PD here too (400) double-counted it and
    # set Talos's wrists oscillating (a fall 2.5 s into a walk that held stands through)
    kp_upper: float = 0.0
    kp_legs: float = 50.0
    # a sole corner this far above where it stood (m) is off the floor: it carries no force (the
    # QP otherwise puts the push on a heel that has lifted, and the foot it means to hold flat
    # tips over its edge; a real robot knows it from its ankle force sensors); None: never
    corner_lift_m: float | None = 0.005

    def kd(self, kp: float) -> float:
        return 2.0 * np.sqrt(kp)  # critically damped


class Solution(NamedTuple):
    ok: bool
    tau: np.ndarray  # [nv - 6] joint torques (the model's joint order)
    forces: np.ndarray  # [K, 3] corner forces, world
    solve_s: float
    torque_bound_active: bool
    friction_bound_active: bool
    a: np.ndarray | None = None  # [nv] the solution's generalised acceleration


class TaskSpaceId:
    """The QP of one robot: its model, its sole corners, edge directions and effort limits.

    x = [w (K E), a (nv)]: the edge weights first, so that DAQP reads their bounds as simple
    bounds. Every matrix is allocated once; each solve fills them in place. Only the feet, the
    centre of mass and the angular momentum are dense task rows; the pelvis, upper-body and leg
    tasks select single accelerations, so they add to H's diagonal only."""

    def __init__(
        self,
        model: pin.Model,
        foot_frames: list[int],
        corners: list[np.ndarray],
        edges: np.ndarray,
        effort: np.ndarray,
        upper_v: np.ndarray,
        legs_v: np.ndarray,
        gains: Gains,
        trunk_v: np.ndarray = (),
    ):
        self.model, self.data = model, model.createData()
        self.feet = foot_frames
        self.corners = [np.asarray(c, float) for c in corners]
        self.edges = np.asarray(edges, float)  # [E, 3]
        self.effort = np.asarray(effort, float)  # [nv - 6]
        self.upper_v, self.legs_v = np.asarray(upper_v), np.asarray(legs_v)
        self.g = g = gains
        self.K = sum(len(c) for c in self.corners)
        self.nv = nv = model.nv
        self.nb = nb = self.K * len(self.edges)
        self.nx = nb + nv
        self.gravity = float(np.linalg.norm(model.gravity.linear))
        # edge weights in units of an even share of the weight: a well-scaled QP
        self.force_unit = model_weight(model) / self.K
        self.support: Polygon | None = None  # set by the controller once the feet are known
        self.mu_diamond = float(np.linalg.norm(self.edges[0, :2]) / self.edges[0, 2])
        # the selection tasks' weights on H's acceleration diagonal (pelvis, upper body, legs)
        self.diag_w = np.full(nv, g.w_accel)
        self.diag_w[3:6] += g.w_pelvis
        self.diag_w[self.upper_v] += g.w_upper
        self.diag_w[self.legs_v] += g.w_legs
        # the trunk's joints (on the way to both hands) at their own weight (Gains.w_trunk)
        self.trunk_v = np.asarray(trunk_v, dtype=int)
        if g.w_trunk is not None:
            self.diag_w[self.trunk_v] += g.w_trunk - g.w_upper
        self.mass = model_mass(model)
        self.H = np.zeros((self.nx, self.nx))
        self.H[:nb, :nb] = g.w_force * np.eye(nb)
        self.f = np.zeros(self.nx)
        self.dyn = np.zeros((nv, self.nx))  # [-G, M]: M a - G w = tau_full - h
        self.lo = np.r_[np.zeros(nb), np.zeros(nv)]
        self.hi = np.r_[np.full(nb, np.inf), np.zeros(nv)]
        self.sense = np.zeros(nb + nv, dtype=np.int32)
        self.sense[nb : nb + 6] = 5  # equalities
        self.warm = self.sense.copy()
        self.free = self.sense != 5  # the inequalities
        self.solver: daqp.Model | None = None  # DAQP's workspace (self._daqp)
        n_dense = 6 * len(foot_frames) + 6
        self.D = np.zeros((n_dense, nv))  # the dense task rows: feet, centre of mass, angular momentum
        self.bd = np.zeros(n_dense)
        self.wd = np.r_[np.full(6 * len(foot_frames), g.w_foot), np.full(3, g.w_com), np.full(3, g.w_angmom)]
        self.Jc = np.empty((self.K, 3, nv))  # corner Jacobians, world axes
        # per foot [3 C, 6]: each corner's [I, -[c]x], its velocity from the frame's (local axes)
        self.corner_maps = [
            np.concatenate([np.hstack([np.eye(3), -np.einsum("ijk,j->ik", LEVI_CIVITA, c)]) for c in cs])
            for cs in self.corners
        ]
        self.lifted = np.zeros(self.K, dtype=bool)  # the corners off the floor (Gains.corner_lift_m)
        self.was_lifted = False
        self.target = np.zeros(nv)  # the selection tasks' acceleration targets
        self.il = np.tril_indices(nv, -1)
        s, kp = g.kp_foot_slide, g.kp_foot
        self.kp_foot = np.array([s, s, kp, kp, kp, s])
        self.follow_feet = True  # the centre-of-mass reference moves with the feet's mean slide

    def set_upper_task(self, kp: float, w: float) -> None:
        """Give the upper-body task the PD gain kp and the weight w."""
        self.diag_w[self.upper_v] += w - self.g.w_upper
        self.g = dataclasses.replace(self.g, kp_upper=kp, w_upper=w)

    def solve(
        self,
        q: np.ndarray,
        v: np.ndarray,
        feet_ref: list[pin.SE3],
        com_ref: tuple[np.ndarray, np.ndarray, np.ndarray],
        pelvis_ref: np.ndarray,
        upper_ref: tuple[np.ndarray, np.ndarray, np.ndarray],
        legs_ref: np.ndarray,
        upper_state: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> Solution:
        """The torques for state (q, v) (pinocchio) and the references of each task; the upper
        body's PD feedback acts on `upper_state` (q, qd of the upper joints) where given (the
        controller's governed reference), on the measured joints otherwise."""
        model, data, nb, nv = self.model, self.data, self.nb, self.nv
        pin.computeAllTerms(model, data, q, v)  # M (upper triangle), h, joint Jacobians, centre of mass
        M = data.M
        M[self.il] = M.T[self.il]
        h = data.nle
        com, vcom = data.com[0].copy(), data.vcom[0].copy()
        self.D[-6:-3] = data.Jcom
        pin.computeCentroidalMapTimeVariation(model, data, q, v)  # Ag, dAg (and hg) at (q, v)
        self.D[-3:] = data.Ag[3:] / self.mass
        L_drift = data.dAg[3:] @ v / self.mass
        L = data.hg.angular / self.mass
        pin.centerOfMass(model, data, q, v, np.zeros(nv))  # the drifts J'v (data.a with a = 0)
        pin.updateFramePlacements(model, data)
        slide = self._feet(feet_ref, v)
        if self.follow_feet:
            c_ref = com_ref[0].copy()
            c_ref[:2] += slide
            com_ref = (c_ref, *com_ref[1:])
        self.bd[-6:-3] = self.com_acceleration(com, vcom, com_ref) - data.acom[0]
        self.bd[-3:] = -self.g.kd_angmom * L - L_drift
        self._selection_targets(q, v, pelvis_ref, upper_ref, legs_ref, upper_state)
        D, wd = self.D, self.wd
        Haa = self.H[nb:, nb:]
        np.matmul(D.T, wd[:, None] * D, out=Haa)
        Haa.flat[:: nv + 1] += self.diag_w
        self.f[nb:] = -(D.T @ (wd * self.bd)) - self.diag_w * self.target
        # generalised force of the corner forces: G [nv, K E] = sum_k J_k^T e_e
        G = np.matmul(self.edges, self.Jc).reshape(nb, nv).T
        self.dyn[:, :nb] = -self.force_unit * G
        self.dyn[:, nb:] = M
        if self.lifted.any() or self.was_lifted:  # the lifted corners' edge weights bounded at 0
            self.hi[:nb] = np.where(np.repeat(self.lifted, len(self.edges)), 0.0, np.inf)
            self.warm[:nb][(self.warm[:nb] == 1) & np.isinf(self.hi[:nb])] = 0  # a corner back on the floor
            self.was_lifted = bool(self.lifted.any())
        self.lo[nb : nb + 6] = self.hi[nb : nb + 6] = -h[:6]
        self.lo[nb + 6 :] = -self.effort - h[6:]
        self.hi[nb + 6 :] = self.effort - h[6:]
        t0 = time.perf_counter()
        # warm start: the previous solve's active set
        x, flag, info = self._daqp(self.warm)
        if flag < 1:  # a stale active set DAQP could not repair: once more from cold
            self.warm[:] = self.sense
            x, flag, info = self._daqp(self.warm)
        solve_s = time.perf_counter() - t0
        self._keep_active_set(info["lam"] if flag >= 1 else None)
        if flag < 1:
            self.last_flag = flag
            return Solution(False, np.zeros(nv - 6), np.zeros((self.K, 3)), solve_s, False, False)
        tau = self.dyn[6:] @ x + h[6:]
        forces = x[:nb].reshape(self.K, len(self.edges)) @ self.edges * self.force_unit
        return Solution(True, tau, forces, solve_s, *self._active(tau, forces), x[nb:].copy())

    def _daqp(self, sense: np.ndarray) -> tuple[np.ndarray, int, dict]:
        """DAQP on the QP as it stands, from the active set `sense`: one workspace, set up at the
        first solve and updated in place after (no allocation; the same solution as daqp.solve)."""
        if self.solver is None:
            self.solver = daqp.Model()
            self.solver.setup(self.H, self.f, self.dyn, self.hi, self.lo, sense)
        else:
            self.solver.update(H=self.H, f=self.f, A=self.dyn, bupper=self.hi, blower=self.lo, sense=sense)
        x, _, flag, info = self.solver.solve()
        return x, flag, info

    def _keep_active_set(self, lam: np.ndarray | None) -> None:
        """The next solve's starting active set: the constraints whose multiplier is non-zero
        (DAQP's sense flags: 1 active at the upper bound, 3 at the lower; equalities stay 5)."""
        w = self.warm
        w[:] = self.sense
        if lam is None:
            return
        free = self.free
        w[free & (lam > 0)] = 1
        w[free & (lam < 0)] = 3

    def _feet(self, feet_ref: list[pin.SE3], v: np.ndarray) -> np.ndarray:
        """Each foot's task rows (6-D, PD toward its reference, local axes) and its corners'
        Jacobians; returns the feet's mean horizontal slide from their references [2]."""
        model, data, g = self.model, self.data, self.g
        k = 0
        slide = np.zeros(2)
        for i, (f, cs, ref) in enumerate(zip(self.feet, self.corners, feet_ref, strict=True)):
            rows, oMf = slice(6 * i, 6 * i + 6), data.oMf[f]
            J = self.D[rows]
            J[:] = pin.getFrameJacobian(model, data, f, pin.LOCAL)
            drift = pin.getFrameAcceleration(model, data, f, pin.LOCAL).vector
            err = pin.log6(ref.actInv(oMf)).vector
            self.bd[rows] = -self.kp_foot * err - g.kd(g.kp_foot) * (J @ v) - drift
            R, p = oMf.rotation, oMf.translation
            slide += (p[:2] - ref.translation[:2]) / len(self.feet)
            # a corner c's velocity v + w x c (local axes) = [I, -[c]x] J_local, turned to world axes
            C = len(cs)
            np.matmul(R, (self.corner_maps[i] @ J).reshape(C, 3, -1), out=self.Jc[k : k + C])
            if g.corner_lift_m is not None:
                z = cs @ R[2] + p[2]
                z_ref = cs @ ref.rotation[2] + ref.translation[2]
                self.lifted[k : k + C] = z - z_ref > g.corner_lift_m
            k += C
        return slide

    def _selection_targets(self, q, v, pelvis_ref, upper_ref, legs_ref, upper_state=None) -> None:
        """The accelerations the pelvis (base angular), upper-body and leg tasks ask for (PD)."""
        g, t = self.g, self.target
        R = pin.Quaternion(q[3:7]).toRotationMatrix()  # xyzw
        t[3:6] = g.kp_pelvis * pin.log3(R.T @ pelvis_ref) - g.kd(g.kp_pelvis) * v[3:6]
        qu, qdu, qddu = upper_ref
        qv = q[7:]  # every joint after the free flyer is one-dof: idx_q = idx_v + 1
        up, kp = self.upper_v, g.kp_upper
        if upper_state is None:
            t[up] = qddu + kp * (qu - qv[up - 6]) + g.kd(kp) * (qdu - v[up])
        else:
            t[up] = qddu + kp * (qu - upper_state[0]) + g.kd(kp) * (qdu - upper_state[1])
        legs, kp = self.legs_v, g.kp_legs
        t[legs] = kp * (legs_ref - qv[legs - 6]) - g.kd(kp) * v[legs]

    def com_acceleration(self, c: np.ndarray, cd: np.ndarray, ref: tuple) -> np.ndarray:
        """The centre of mass's acceleration [3] to ask for: PD toward the reference, with the
        horizontal part limited to what a ZMP inside the support polygon (`support`, shrunk by
        its margin) can give: the point-mass ZMP p = c - c''/omega^2 plus what the plan's angular
        momentum adds (`offset`) is clamped into the polygon, and c'' = omega^2 (c - p) again."""
        g = self.g
        c_ref, cd_ref, cdd_ref, offset = ref
        kp = g.kp_com
        out = cdd_ref + kp * (c_ref - c) + g.kd(kp) * (cd_ref - cd)
        if self.support is not None:
            omega2 = self.gravity / max(c[2], 0.1)
            p = c[:2] - out[:2] / omega2
            out[:2] = omega2 * (c[:2] - (self.support.clamp(p + offset) - offset))
        return out

    def _active(self, tau: np.ndarray, forces: np.ndarray) -> tuple[bool, bool]:
        at_limit = np.abs(tau) >= 0.999 * self.effort
        torque = bool(np.any(at_limit))
        loaded = forces[:, 2] > 0.05 * self.force_unit  # a corner carrying 5 % of its even share
        tangential = np.abs(forces[:, 0]) + np.abs(forces[:, 1])
        friction = bool(np.any(tangential[loaded] >= 0.99 * self.mu_diamond * forces[loaded, 2]))
        return torque, friction


class Polygon:
    """A convex polygon as half-planes n_i . p <= d_i, shrunk by `margin_m`, and the clamp of a
    point into it along the ray to its centroid (closed form)."""

    def __init__(self, corners_ccw: np.ndarray, margin_m: float):
        v = np.asarray(corners_ccw, float)
        edges = np.roll(v, -1, axis=0) - v
        self.n = np.stack([edges[:, 1], -edges[:, 0]], axis=1) / np.linalg.norm(edges, axis=1, keepdims=True)
        self.d = np.einsum("ij,ij->i", self.n, v) - margin_m
        self.centre = v.mean(axis=0)

    def clamp(self, p: np.ndarray) -> np.ndarray:
        ray = p - self.centre
        reach = self.n @ ray
        slack = self.d - self.n @ self.centre
        out = reach > slack
        if not out.any():
            return p
        t = np.min(slack[out] / reach[out])
        return self.centre + max(0.0, t) * ray


LEVI_CIVITA = np.zeros((3, 3, 3))
LEVI_CIVITA[0, 1, 2] = LEVI_CIVITA[1, 2, 0] = LEVI_CIVITA[2, 0, 1] = 1.0
LEVI_CIVITA[0, 2, 1] = LEVI_CIVITA[2, 1, 0] = LEVI_CIVITA[1, 0, 2] = -1.0


def model_mass(model: pin.Model) -> float:
    return float(pin.computeTotalMass(model))


def model_weight(model: pin.Model) -> float:
    return model_mass(model) * float(np.linalg.norm(model.gravity.linear))
