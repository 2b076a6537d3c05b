"""One whole-body inverse-dynamics QP (TSID-style) on the Pinocchio free-flyer model.

Decision variables x = [a (nv), w (K E)]: the generalised acceleration and, for every sole corner
k, the weights w_ke >= 0 of the E edges of a friction pyramid (bench.footforce.pyramid_edges), so
that the corner force f_k = sum_e w_ke e_e is unilateral and inside the friction cone by
construction (simple bounds, cheap for an active-set solver). Constraints:
  - the floating base's dynamics: M_b a + h_b = sum_k J_k,b^T f_k (6 equalities);
  - the joint torques tau = M_j a + h_j - sum_k J_k,j^T f_k within the effort limits.
Cost: weighted least squares of task accelerations (each `A x = b` with PD feedback in b):
both feet still (6-D, high weight), centre-of-mass tracking, pelvis orientation, upper-body joints
tracking the plan, leg posture, and a small regularisation of the corner forces. The feet are a
cost, not an equality, so the QP is always feasible (the torque rows with a free acceleration
have a solution): when the plan asks the floor for more than the soles can give, the feet give
way in the solution as they would on the robot.
Solver: DAQP (dual active set; ~0.1 ms for this size).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import daqp
import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class Gains:
    """Task weights (dimensionless, on accelerations in m/s^2 or rad/s^2) and PD gains (1/s^2, 1/s)."""

    w_foot: float = 1e3
    w_com: float = 10.0
    w_pelvis: float = 10.0
    w_upper: float = 100.0
    w_legs: float = 1e-2
    w_force: float = 1e-3  # on the corner edge weights (in units of an even share of the weight)
    w_accel: float = 1e-6  # regularisation of every acceleration
    kp_foot: float = 400.0
    kp_com: float = 60.0
    kp_pelvis: float = 200.0
    # 0: the QP asks the upper body for the plan's acceleration and the joints' own PD actuators
    # (the robot's gains, as under held) do the feedback; PD here too (400) double-counted it and
    # set Talos's wrists oscillating (a fall 2.5 s into a walk that held stands through)
    kp_upper: float = 0.0
    kp_legs: float = 50.0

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
    """The QP of one robot: its model, its sole corners, edge directions and effort limits."""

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
    ):
        self.model, self.data = model, model.createData()
        self.feet = foot_frames
        self.corners = [np.asarray(c, float) for c in corners]
        self.edges = np.asarray(edges, float)  # [E, 3]
        self.effort = np.asarray(effort, float)  # [nv - 6]
        self.upper_v, self.legs_v = upper_v, legs_v
        self.g = gains
        self.K = sum(len(c) for c in self.corners)
        self.nv = model.nv
        self.nx = self.nv + self.K * len(self.edges)
        # edge weights in units of an even share of the weight: a well-scaled QP
        self.force_unit = model_weight(model) / self.K
        self.order = np.r_[np.arange(self.nv, self.nx), np.arange(self.nv)]
        self.support: Polygon | None = None  # set by the controller once the feet are known
        self.mu_diamond = float(np.linalg.norm(self.edges[0, :2]) / self.edges[0, 2])

    def solve(
        self,
        q: np.ndarray,
        v: np.ndarray,
        feet_ref: list[pin.SE3],
        com_ref: tuple[np.ndarray, np.ndarray, np.ndarray],
        pelvis_ref: np.ndarray,
        upper_ref: tuple[np.ndarray, np.ndarray, np.ndarray],
        legs_ref: np.ndarray,
    ) -> Solution:
        """The torques for state (q, v) (pinocchio) and the references of each task."""
        import time

        model, data, g = self.model, self.data, self.g
        nv, nx = self.nv, self.nx
        pin.computeAllTerms(model, data, q, v)
        M = np.triu(data.M) + np.triu(data.M, 1).T
        h = data.nle.copy()
        Jcom, com, vcom = data.Jcom.copy(), data.com[0].copy(), data.vcom[0].copy()
        pin.centerOfMass(model, data, q, v, np.zeros(nv))  # the drift J'v of the centre of mass
        com_drift = data.acom[0].copy()
        pin.updateFramePlacements(model, data)
        rows_A, rows_b, weights = [], [], []

        def task(A: np.ndarray, b: np.ndarray, w: float) -> None:
            rows_A.append(A)
            rows_b.append(b)
            weights.append(np.full(len(b), w))

        Jc = np.empty((self.K, 3, nv))  # corner Jacobians, world axes
        k = 0
        for f, cs, ref in zip(self.feet, self.corners, feet_ref, strict=True):
            J6 = pin.getFrameJacobian(model, data, f, pin.LOCAL)
            drift = pin.getFrameAcceleration(model, data, f, pin.LOCAL).vector
            vf = pin.getFrameVelocity(model, data, f, pin.LOCAL).vector
            err = pin.log6(ref.actInv(data.oMf[f])).vector
            Ax = np.zeros((6, nx))
            Ax[:, :nv] = J6
            task(Ax, -g.kp_foot * err - g.kd(g.kp_foot) * vf - drift, g.w_foot)
            Jw = pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED)
            R = data.oMf[f].rotation
            for c in cs:
                Jc[k] = Jw[:3] - pin.skew(R @ c) @ Jw[3:]
                k += 1
        A = np.zeros((3, nx))
        A[:, :nv] = Jcom
        task(A, self.com_acceleration(com, vcom, com_ref) - com_drift, g.w_com)
        # the pelvis: base angular acceleration (local axes) toward pelvis_ref (rotation matrix)
        A = np.zeros((3, nx))
        A[:, 3:6] = np.eye(3)
        R = pin.Quaternion(q[3:7]).toRotationMatrix()  # xyzw
        err = pin.log3(R.T @ pelvis_ref)
        task(A, g.kp_pelvis * err - g.kd(g.kp_pelvis) * v[3:6], g.w_pelvis)
        qu, qdu, qddu = upper_ref
        A = np.zeros((len(self.upper_v), nx))
        A[np.arange(len(self.upper_v)), self.upper_v] = 1.0
        kp = g.kp_upper
        qv = q[7:]  # every joint after the free flyer is one-dof: idx_q = idx_v + 1
        task(A, qddu + kp * (qu - qv[self.upper_v - 6]) + g.kd(kp) * (qdu - v[self.upper_v]), g.w_upper)
        A = np.zeros((len(self.legs_v), nx))
        A[np.arange(len(self.legs_v)), self.legs_v] = 1.0
        kp = g.kp_legs
        task(A, kp * (legs_ref - qv[self.legs_v - 6]) - g.kd(kp) * v[self.legs_v], g.w_legs)
        A_all, b_all, w_all = np.vstack(rows_A), np.concatenate(rows_b), np.concatenate(weights)
        H = A_all.T @ (w_all[:, None] * A_all)
        f = -A_all.T @ (w_all * b_all)
        H[np.arange(nv), np.arange(nv)] += g.w_accel
        H[np.arange(nv, nx), np.arange(nv, nx)] += g.w_force
        # generalised force of the corner forces: G [nv, K E] = sum_k J_k^T e_e
        G = np.einsum("kid,ei->dke", Jc, self.edges).reshape(nv, -1) * self.force_unit
        dyn = np.hstack([M, -G])  # M a - G w = tau_full - h
        lo = np.r_[np.zeros(self.K * len(self.edges)), -h[:6], -self.effort - h[6:]]
        hi = np.r_[np.full(self.K * len(self.edges), np.inf), -h[:6], self.effort - h[6:]]
        sense = np.zeros(len(lo), dtype=np.int32)
        nb = self.K * len(self.edges)
        sense[nb : nb + 6] = 5  # equalities
        p = self.order  # the edge weights first: DAQP reads the first bounds as simple bounds
        t0 = time.perf_counter()
        xp, _, flag, _ = daqp.solve(H[np.ix_(p, p)], f[p], dyn[:, p], hi, lo, sense)
        solve_s = time.perf_counter() - t0
        if flag < 1:
            self.last_flag = flag
            return Solution(False, np.zeros(nv - 6), np.zeros((self.K, 3)), solve_s, False, False)
        x = np.empty(nx)
        x[p] = xp
        tau = dyn[6:] @ x + h[6:]
        forces = x[nv:].reshape(self.K, len(self.edges)) @ self.edges * self.force_unit
        return Solution(True, tau, forces, solve_s, *self._active(tau, forces), x[:nv])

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
            omega2 = GRAVITY_MS2 / max(c[2], 0.1)
            p = c[:2] - out[:2] / omega2
            out[:2] = omega2 * (c[:2] - (self.support.clamp(p + offset) - offset))
        return out

    def _active(self, tau: np.ndarray, forces: np.ndarray) -> tuple[bool, bool]:
        at_limit = np.abs(tau) >= 0.999 * self.effort
        self.at_limit_count = getattr(self, "at_limit_count", np.zeros(len(tau))) + at_limit
        torque = bool(np.any(at_limit))
        loaded = forces[:, 2] > 0.05 * self.force_unit  # a corner carrying 5 % of its even share
        tangential = np.abs(forces[:, 0]) + np.abs(forces[:, 1])
        friction = bool(np.any(tangential[loaded] >= 0.99 * self.mu_diamond * forces[loaded, 2]))
        return torque, friction


GRAVITY_MS2 = 9.81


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


def model_weight(model: pin.Model) -> float:
    return float(pin.computeTotalMass(model) * np.linalg.norm(model.gravity.linear))
