"""The seed paper's method (Suleiman et al. 2008): re-timing, quartic B-splines, augmented Lagrangian.

1. Algorithm 1 (bench.retime) stretches the frame intervals until q_c respects the joint speed
   limits: the new time axis t_n (plus a lead-in from the rest posture and a lead-out back to it).
2. q(t) = Q_B B(t), a quartic clamped B-spline with uniform knots (bench.bspline); its first and
   last three coefficients are the rest postures, so q = q0/qf, qd = qdd = 0 at both ends (the
   boundary rows of H in eq. 11 hold by construction, and so does the dynamics row: tau is RNEA of
   the spline's q, qd, qdd).
3. Problem (12): L = mean over frames of ||q(t_n) - q_c[n]||^2 + sigma ||P(t_n) - P_c[n]||^2 (the
   seed's L divided by N, so the penalty schedule does not depend on the clip length), plus a tiny
   acceleration regulariser; G: |tau| <= margin tau_max and |qd| <= margin qd_max on a constraint
   grid finer than the knots, and q bounds on the B-spline coefficients (the convex-hull property
   makes them hold at every instant, not just at samples).
4. Augmented Lagrangian, eq. (13)-(16): inner Gauss-Newton on the stacked residuals with banded
   normal equations (coefficient-major unknowns, half-bandwidth 5J - 1, LAPACK band Cholesky),
   multiplier updates lambda <- max(0, lambda + sigma g), sigma <- alpha sigma up to sigma_bar.
5. Gradients: pinocchio's analytic RNEA derivatives and frame Jacobians chained with the basis and
   its derivatives (eq. 24), or the same gradients by finite differences (`gradient="fd"`).
6. Certification: a 1 kHz re-sampling; inter-sample violations add those times to the constraint
   grid and the solve resumes warm-started. `ok` only when the independent plan check passes.
7. Self-collision (issue 16; the seed's future work, its Fig. 5 repaired inside the problem): with
   the problem's collision model (bench.selfcollision), rows d_ij(q(t)) >= d_min (1 cm, or half
   a pair's gap at rest where that is smaller) for the pairs that come within d_min + 2 cm of
   each other, on a one-per-knot grid over 0.2 s windows around where they do; analytic
   gradients from the witness points and frame Jacobians; only the rows the sphere, capsule or
   travel bounds cannot clear are computed exactly. Certification also asks for no penetration at
   1 kHz; penetrations found there become rows, and a solve whose bodies went deeper into each
   other than d_min (bodies with no rows yet, pulled together by the limits) starts again from
   the initial guess with those rows in place (from deep inside, the rows' normals disagree).
   Before all that, q_c's frames and the rest postures are moved out of collision
   (bench.selfseparate: the least correction in the joint RMSE's metric, smoothed, with the
   keypoint targets of the moved frames from the moved postures), so the solve starts
   feasible and tracks a reference it can reach (without it, 5 of 8 measured runs ended
   not_converged: the objective pulled the arms into the thighs against the rows).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
import pinocchio as pin
from scipy.linalg import cho_solve_banded, cholesky_banded
from threadpoolctl import threadpool_limits

from bench import bspline
from bench.checkgrid import check_grid
from bench.errors import BadInput
from bench.limits import MAX_CHECK_RATE_HZ, MIN_CHECK_RATE_HZ
from bench.motion import Motion
from bench.plancheck import check_plan
from bench.problem import Problem
from bench.retime import retime, torque_stretch
from bench.rnea import rnea_derivatives, torques
from bench.selfseparate import separated_problem
from bench.smoothmove import PEAK_TO_MEAN_SPEED
from bench.statics import static_ratio as _static_over
from bench.verdict import POSITION_TOL_RAD, RATIO_TOL
from methods import MethodResult

CERTIFY_TOL = RATIO_TOL  # plan ratios the certification accepts (CONTRACT: +0.5 %, bench.verdict)
CERTIFY_Q_TOL = POSITION_TOL_RAD  # rad
COL_SCALE = 0.01  # m: self-collision rows (d_min - d) / COL_SCALE, so 1 = a centimetre
MAX_RESTARTS = 2  # solves started again from the initial guess after a deep self-penetration (_refine)


@dataclass(frozen=True)
class Config:
    gradient: Literal["analytic", "fd"] = "analytic"
    knot_dt: float = 0.04  # s between B-spline knots
    constraint_per_knot: int = 3  # constraint samples per knot interval (before refinement)
    retime_safety: float = 1.0  # Algorithm 1 bound: safety * qd_max
    time_scale: float = 1.0  # extra uniform stretch of the Algorithm-1 time axis
    slowdown_retries: int = 2  # torque limit not met: retry with the time axis x slowdown_factor
    slowdown_factor: float = 1.3
    lead_s: float | None = None  # lead-in/out from/to the rest postures, s (None: from the distance)
    lead_min_s: float = 0.5
    torque_retime: bool = True  # also stretch where the initial guess needs > target x tau_max (see bench.retime)
    torque_retime_target: float = 0.8
    margin: float = 0.995  # the solver aims at this fraction of each torque and speed limit
    q_margin_rad: float = 1e-4  # and this far inside the position bounds
    sigma0: float = 10.0  # eq. (16): initial penalty
    alpha: float = 10.0  # eq. (16): sigma^{k+1} = alpha sigma^k, alpha in [5, 10]
    sigma_bar: float = 1e7  # eq. (16): threshold above which sigma stops growing
    sigma_growth: Literal["always", "stall"] = "always"  # grow every outer iteration (the seed) or on stalls
    max_outer: int = 12
    max_inner: int = 12
    refine_sigma_drop: float = 10.0  # on refinement (new rows, zero multipliers), sigma <- max(sigma0, sigma / this)
    feas_tol: float = 2e-4  # ||psi||_inf (normalised by the limits) at convergence
    accel_weight: float = 1e-5  # regulariser: weight of mean ||qdd||^2 (rad^2/s^4); also damps inter-sample wiggle
    max_refinements: int = 5
    check_rate_hz: float = 1000.0
    fd_step: float = 1e-6
    max_step_rad: float = 0.3  # largest change of one coefficient per step
    inner_rtol: float = 1e-4  # inner loop stops when the merit falls by less than rtol merit + atol
    inner_atol: float = 1e-10  # (the merit is a mean of rad^2: 1e-10 is (1e-5 rad)^2)
    damping: Literal["torque", "objective", "hessian"] = "torque"  # LM metric (see _inner)
    q_bounds: Literal["alm", "project"] = "alm"  # position rows in the ALM (the seed's G), or a projected step
    near_active: float = 0.02  # rows this close to their (normalised) limit join the GN model
    # d_ij(q(t)) >= d_min on the pairs that come close (problem.collision). Off by default: on the
    # first 6 s of the 24 public clip x robot cases every plan is ok and clear at 1 kHz, but at
    # 0.3-15x the unconstrained solve time (median 3.5x, 2.3x summed; issue 16: <= 2x); the plan
    # check reports self-collision for every plan either way.
    self_collision: bool = False
    d_min_m: float = 0.01  # least distance the solver keeps between two bodies
    collision_screen_m: float = 0.02  # pairs within d_min + this at a collision-grid sample get rows
    collision_window_s: float = 0.2  # ... at the grid samples this close in time
    collision_near_m: float = 0.005  # collision rows this close to d_min join the GN model
    # with the constraint: q_c's frames first moved out of collision (bench.selfseparate) to
    # d_min + this, so the solve starts feasible and tracks a reference it can reach
    separate_reference: bool = True
    separate_margin_m: float = 0.003  # (5 mm: 1.07-3.5x alm's joint RMSE on 5 clips, 3 mm: 1.0-3.0x; 0: 6-80x the time)


def _rnea_all(model, data, q, v, a, out):
    return torques(model, q, v, a, data, out)  # the house's batched RNEA (bench.rnea)


class BatchKinematics:
    """Keypoint positions and their LOCAL_WORLD_ALIGNED translation Jacobians for many
    configurations at once: the fixed-base chains of revolute RX/RY/RZ joints the robots' upper
    bodies are made of, composed joint by joint with batched 3 x 3 products (numpy over the
    samples instead of one pinocchio call per sample and frame; `tests/test_alm.py` checks it
    against pinocchio). Falls back to None for other joint types (see `make`)."""

    AXES = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}

    def __init__(self, model, frame_ids):
        self.nj = model.njoints - 1
        self.parent = [int(p) for p in model.parents]
        self.axis = [self.AXES[model.joints[i].shortname()] for i in range(1, model.njoints)]
        self.idx_q = [int(model.joints[i].idx_q) for i in range(1, model.njoints)]
        self.R0 = [model.jointPlacements[i].rotation.copy() for i in range(model.njoints)]
        self.p0 = [model.jointPlacements[i].translation.copy() for i in range(model.njoints)]
        self.fj = [int(model.frames[f].parentJoint) for f in frame_ids]
        self.fR = [model.frames[f].placement.rotation.copy() for f in frame_ids]
        self.fp = [model.frames[f].placement.translation.copy() for f in frame_ids]
        self.support = []
        for j in self.fj:
            chain = []
            while j > 0:
                chain.append(j)
                j = self.parent[j]
            self.support.append(chain[::-1])
        # placements without a rotation or an offset skip their products (exact: x 1 + y 0 ...)
        self.R0_id = [bool(np.array_equal(R, np.eye(3))) for R in self.R0]
        self.p0_zero = [not np.any(p) for p in self.p0]

    @classmethod
    def make(cls, model, frame_ids):
        if any(model.joints[i].shortname() not in cls.AXES for i in range(1, model.njoints)):
            return None
        return cls(model, frame_ids)

    def __call__(self, q: np.ndarray, jac: bool):
        n = len(q)
        R = [None] * (self.nj + 1)
        p = [None] * (self.nj + 1)
        R[0] = np.tile(np.eye(3), (n, 1, 1))
        p[0] = np.zeros((n, 3))
        for i in range(1, self.nj + 1):
            a = self.axis[i - 1]
            qi = q[:, self.idx_q[i - 1], None]
            c, s = np.cos(qi), np.sin(qi)
            par = self.parent[i]
            M = R[par] if self.R0_id[i] else (R[par].reshape(3 * n, 3) @ self.R0[i]).reshape(n, 3, 3)
            # then the rotation about the joint axis mixes the other two columns
            u, w = (a + 1) % 3, (a + 2) % 3
            Ri = np.empty((n, 3, 3))
            Ri[:, :, a] = M[:, :, a]
            Ri[:, :, u] = c * M[:, :, u] + s * M[:, :, w]
            Ri[:, :, w] = c * M[:, :, w] - s * M[:, :, u]
            R[i] = Ri
            p[i] = p[par] if self.p0_zero[i] else p[par] + (R[par].reshape(3 * n, 3) @ self.p0[i]).reshape(n, 3)
        K = len(self.fj)
        P = np.empty((n, K, 3))
        Jp = np.zeros((n, 3 * K, len(q[0]))) if jac else None
        for k, j in enumerate(self.fj):
            P[:, k] = p[j] + (R[j].reshape(3 * n, 3) @ self.fp[k]).reshape(n, 3)
            if jac:
                for i in self.support[k]:
                    e, r = R[i][:, :, self.axis[i - 1]], P[:, k] - p[i]
                    col = Jp[:, 3 * k : 3 * k + 3, self.idx_q[i - 1]]
                    col[:, 0] = e[:, 1] * r[:, 2] - e[:, 2] * r[:, 1]
                    col[:, 1] = e[:, 2] * r[:, 0] - e[:, 0] * r[:, 2]
                    col[:, 2] = e[:, 0] * r[:, 1] - e[:, 1] * r[:, 0]
        return P, Jp


class _Solver:
    """Problem (12) on one spline basis; evaluations are batched loops over the samples."""

    def __init__(self, problem: Problem, cfg: Config, knots, frame_times, cons_times, lo, hi):
        self.p, self.cfg = problem, cfg
        self.model = problem.model
        self.data = self.model.createData()
        self.J = problem.n_joints
        self.knots = knots
        self.nc = bspline.n_coefficients(knots)
        self.m_int = bspline.n_intervals(knots)
        self.band = bspline.BandAssembler(self.nc, self.J)
        self.fids = [self.model.getFrameId(f) for f in problem.keypoint_frames]
        self.K = len(self.fids)
        self.kin = BatchKinematics.make(self.model, self.fids)
        self.N = problem.n_frames
        self.frames = bspline.basis(knots, frame_times)
        self.kron_w = self.band.kron_weights(self.frames.span, self.frames.b)
        self.reg = bspline.basis(knots, cons_times)
        self.frames_T = self.frames.matrices[0].T.tocsr()
        self.reg_T = self.reg.matrices[2].T.tocsr()
        self.lo, self.hi = lo, hi
        self.tau_lim = cfg.margin * problem.limits.tau_max
        self.qd_lim = cfg.margin * problem.limits.qd_max
        self.dcoef, _ = bspline.derivative_coefficients(knots)  # qd's control polygon: a_i (C[i+1] - C[i])
        self.w_track = 1.0 / self.N
        self.w_kp = problem.sigma / self.N
        self.w_acc = cfg.accel_weight / len(cons_times)
        # constant Hessian: joint tracking + acceleration regulariser (2 x the least-squares weights)
        f, r = self.frames, self.reg
        ones_f = np.full((len(f.times), self.J), 2 * self.w_track)
        ones_r = np.full((len(r.times), self.J), 2 * self.w_acc)
        self.ab_const = self.band.zeros()
        self.band.add_kron_diag(self.ab_const, f.span, f.b, ones_f)
        self.band.add_kron_diag(self.ab_const, r.span, r.bdd, ones_r)
        # the LM metric: torque changes predicted by the inertia at the rest posture, sum over the
        # constraint grid of (M_jj qdd_j / tau_lim_j)^2 (constant, banded like the regulariser)
        Mrest = pin.crba(self.model, self.data, problem.q_start)
        wt = np.tile((np.diag(Mrest) / self.tau_lim) ** 2 / len(cons_times), (len(r.times), 1))
        ab_t = self.band.zeros()
        self.band.add_kron_diag(ab_t, r.span, r.bdd, wt)
        self.ab_metric = self.band.free(ab_t)
        self._last = None  # (constraint basis, x, what the merit needs of x): see _at
        self.set_constraint_times(cons_times)
        self.collision = _collision(problem, cfg)
        self.col_q = None
        self.clearance = self.collision.clearance(cfg.d_min_m) if self.collision is not None else np.zeros(0)
        self._set_collision_rows(np.zeros(0), np.zeros(0, int))
        self.col_old_index = self.col_old_source = np.zeros(0, int)
        self.n_free = (self.nc - 2 * bspline.N_FIXED) * self.J
        self.stats = {
            "rnea": 0,
            "rnea_derivatives": 0,
            "fk": 0,
            "jacobians": 0,
            "fd_rnea": 0,
            "fd_fk": 0,
            "collision_distances": 0,
        }

    def set_constraint_times(self, times):
        self.cons = bspline.basis(self.knots, np.sort(times))

    # --- self-collision rows: d(pair, q(t)) >= d_min at (t, pair) --------------------------
    def _set_collision_rows(self, times, pairs):
        order = np.lexsort((pairs, times))  # by time: rows of one instant share the kinematics
        self.col_t, self.col_pair = np.asarray(times, float)[order], np.asarray(pairs, int)[order]
        self.colb = bspline.basis(self.knots, self.col_t) if len(self.col_t) else None
        self.col_q = self.col_d = None  # the last exact distances (reset with the rows)
        if self.collision is not None and len(self.col_t):
            # per pair, how far its two bodies move per radian of each joint (an upper bound)
            uniq, self.col_lever_row = np.unique(self.col_pair, return_inverse=True)
            self.col_levers = self.collision.pair_levers()[uniq]
        return order

    @property
    def n_col(self) -> int:
        return len(self.col_t)

    def full_multipliers(self, lam: tuple) -> tuple:
        """(torque, speed, position[, collision]): zero collision multipliers when not given."""
        return lam if len(lam) == 4 else (*lam, np.zeros(self.n_col))

    def _add_collision_rows(self, times, pairs) -> int:
        """Append the rows not there yet; col_old_index/source map the old multipliers."""
        have = set(zip(np.round(self.col_t, 9).tolist(), self.col_pair.tolist(), strict=True))
        pairs = np.asarray(pairs, int)
        new = sorted({(t, k) for t, k in zip(np.round(times, 9).tolist(), pairs.tolist(), strict=True)} - have)
        n_old = self.n_col
        self.col_old_index = self.col_old_source = np.arange(n_old)
        if not new:
            return 0
        t_all = np.concatenate([self.col_t, [t for t, _ in new]])
        k_all = np.concatenate([self.col_pair, [k for _, k in new]]).astype(int)
        order = self._set_collision_rows(t_all, k_all)
        pos = np.empty(len(order), int)
        pos[order] = np.arange(len(order))
        self.col_old_index = pos[:n_old]
        return len(new)

    def screen_collisions(self, x, extra_times=(), extra_pairs=()) -> int:
        """Rows for the pairs that come within d_min + collision_screen_m at a sample of the
        collision grid (one per knot interval), over a window of collision_window_s around those
        samples (where a pair passes through another body moves in time as the solve goes); plus
        rows at `extra_times` for `extra_pairs`. The number of new rows."""
        if self.collision is None:
            return 0
        if not hasattr(self, "col_grid"):
            h = self.knots[bspline.DEGREE + 1] - self.knots[bspline.DEGREE]
            self.col_grid = np.arange(0.5 * h, self.knots[-1] - bspline.DEGREE * h, h)
        q = bspline.evaluate(bspline.basis(self.knots, self.col_grid), self.coefs(x))
        rows, close, d = self.collision.screen(q, self.cfg.d_min_m + self.cfg.collision_screen_m)
        # one geometry pair per body pair and sample, the closest (a gripper is a dozen convex
        # pieces: their rows would say the same thing ten times); the check adds any other that hits
        body = self.collision.pair_body[close]
        order = np.lexsort((d, body, rows))
        first = np.r_[True, (np.diff(rows[order]) != 0) | (np.diff(body[order]) != 0)][: len(order)]
        rows, close = rows[order][first], close[order][first]
        times, pairs = [np.asarray(extra_times, float)], [np.asarray(extra_pairs, int)]
        w = self.cfg.collision_window_s
        for k in np.unique(close):
            t = self.col_grid[rows[close == k]]
            near = (np.abs(self.col_grid[:, None] - t[None, :]) <= w + 1e-9).any(axis=1)
            times.append(self.col_grid[near])
            pairs.append(np.full(int(near.sum()), k))
        return self._add_collision_rows(np.concatenate(times), np.concatenate(pairs))

    def collision_rows_for(self, x, self_check) -> int:
        """After a certification: rows where the 1 kHz check found penetrations (on a 5 ms grid)
        and for the pairs that came close; the number of new rows."""
        if self.collision is None:
            return 0
        if self_check is None or not len(self_check["times"]):
            return self.screen_collisions(x)
        t = np.round(np.asarray(self_check["times"]) / 0.005) * 0.005
        return self.screen_collisions(x, t, self_check["pairs"])

    def collision_distances(self, C, lam_c, need_grad: bool, rho: float = np.inf):
        """Signed distance [R] of each collision row and its gradient wrt q at the row [R, J].
        A row whose lower bound is farther past its clearance than collision_near_m + its
        multiplier's shift (lambda / rho, in metres) adds nothing to the merit, its gradient or
        the multiplier update (max(0, g + lambda / rho) = 0 either way): the bound stands in for d."""
        if self.n_col == 0:
            return np.zeros(0), (np.zeros((0, self.J)) if need_grad else None)
        q = bspline.evaluate(self.colb, C)
        # a lower bound of each row's distance: the last exact one less how far the pair can have
        # moved since (the joints' changes times their levers); the bounding spheres the first time
        if self.col_q is None:
            dist = self.collision.row_bounds(q, self.col_pair)
        else:
            moved = np.einsum("rj,rj->r", np.abs(q - self.col_q), self.col_levers[self.col_lever_row])
            dist = self.col_d - moved
        reach = self.clearance[self.col_pair] + self.cfg.collision_near_m + COL_SCALE * lam_c / rho
        exact = np.flatnonzero(dist < reach)
        grad = np.zeros((self.n_col, self.J)) if need_grad else None
        self.stats["collision_distances"] += len(exact)
        d, g = self.collision.row_distances(q[exact], self.col_pair[exact], need_grad)
        dist[exact] = d
        if self.col_q is None:
            self.col_q, self.col_d = q.copy(), dist.copy()
        else:
            self.col_q[exact], self.col_d[exact] = q[exact], d
        if need_grad:
            grad[exact] = g
        return dist, grad

    # --- evaluation -------------------------------------------------------------------------
    def coefs(self, x):
        return bspline.rest_coefficients(x, self.p.q_start, self.p.q_end)

    def keypoints(self, qf, jac: bool):
        n, K = len(qf), self.K
        if jac and self.cfg.gradient == "fd":
            return self._keypoints_fd(qf)
        self.stats["jacobians" if jac else "fk"] += n
        if self.kin is not None:
            return self.kin(qf, jac)
        P = np.empty((n, K, 3))
        Jp = np.empty((n, 3 * K, self.J)) if jac else None
        m, d = self.model, self.data
        for i in range(n):
            if jac:
                pin.computeJointJacobians(m, d, qf[i])
                for k, fid in enumerate(self.fids):
                    P[i, k] = pin.updateFramePlacement(m, d, fid).translation
                    jac6 = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
                    Jp[i, 3 * k : 3 * k + 3] = jac6.reshape(6, -1)[:3]
            else:
                pin.forwardKinematics(m, d, qf[i])
                for k, fid in enumerate(self.fids):
                    P[i, k] = pin.updateFramePlacement(m, d, fid).translation
        return P, Jp

    def _fk(self, q, out):
        pin.forwardKinematics(self.model, self.data, q)
        for k, fid in enumerate(self.fids):
            out[k] = pin.updateFramePlacement(self.model, self.data, fid).translation

    def _keypoints_fd(self, qf):
        """The keypoint Jacobians by forward differences of the same forward kinematics the
        analytic mode uses (batched over the frames when available): J + 1 evaluations."""
        n, K, h = len(qf), self.K, self.cfg.fd_step
        Jp = np.empty((n, 3 * K, self.J))
        self.stats["fd_fk"] += n * (self.J + 1)
        if self.kin is not None:
            P, _ = self.kin(qf, False)
            qh = qf.copy()
            for j in range(self.J):
                qh[:, j] += h
                Jp[:, :, j] = ((self.kin(qh, False)[0] - P) / h).reshape(n, -1)
                qh[:, j] = qf[:, j]
            return P, Jp
        P = np.empty((n, K, 3))
        Ph = np.empty((K, 3))
        for i in range(n):
            self._fk(qf[i], P[i])
            qh = qf[i].copy()
            for j in range(self.J):
                qh[j] += h
                self._fk(qh, Ph)
                qh[j] -= h
                Jp[i, :, j] = ((Ph - P[i]) / h).reshape(-1)
        return P, Jp

    def tau_derivatives(self, q, v, a):
        n, J = len(q), self.J
        A = np.empty((n, J, J))
        Bv = np.empty((n, J, J))
        M = np.empty((n, J, J))
        m, d = self.model, self.data
        if self.cfg.gradient == "fd":
            h = self.cfg.fd_step
            for i in range(n):
                t0 = pin.rnea(m, d, q[i], v[i], a[i]).copy()
                for arr, which in ((A, 0), (Bv, 1), (M, 2)):
                    x = [q[i].copy(), v[i].copy(), a[i].copy()]
                    for j in range(J):
                        x[which][j] += h
                        arr[i, :, j] = (pin.rnea(m, d, x[0], x[1], x[2]) - t0) / h
                        x[which][j] -= h
            self.stats["fd_rnea"] += n * (3 * J + 1)
        else:
            _, A, Bv, M = rnea_derivatives(m, q, v, a, d)
            self.stats["rnea_derivatives"] += n
        return A, Bv, M

    def _at(self, x, need_grad: bool) -> tuple:
        """What the merit needs of x alone (coefficients, frame and constraint samples, keypoints,
        torques), computed once per x: the LM loop evaluates an accepted trial point again with
        its gradient, and each outer iteration again with new multipliers (the same numbers:
        only the multipliers and sigma differ). Keypoints are recomputed where Jacobians are
        now needed, so P always comes from the same call as its Jacobian."""
        hit = self._last
        if hit is not None and hit[0] is self.cons and np.array_equal(hit[1], x):
            C, qf, P, Jp, qdd_r, qs, vs, as_, tau = hit[2]
            if need_grad and Jp is None:
                P, Jp = self.keypoints(qf, True)
        else:
            C = self.coefs(x)
            qf = bspline.evaluate(self.frames, C)
            P, Jp = self.keypoints(qf, need_grad)
            qdd_r = bspline.evaluate(self.reg, C, 2)
            qs, vs, as_ = (bspline.evaluate(self.cons, C, nu) for nu in range(3))
            tau = _rnea_all(self.model, self.data, qs, vs, as_, np.empty_like(qs))
            self.stats["rnea"] += len(qs)
        out = (C, qf, P, Jp, qdd_r, qs, vs, as_, tau)
        self._last = (self.cons, np.array(x, copy=True), out)
        return out

    def evaluate(self, x, lam, rho, need_grad: bool):
        """Merit (eq. 13 with H = 0 by construction) and, if asked, its gradient and GN Hessian."""
        f, c = self.frames, self.cons
        C, qf, P, Jp, qdd_r, qs, vs, as_, tau = self._at(x, need_grad)
        rq = qf - self.p.q_ref
        rp = (P - self.p.keypoints_ref).reshape(len(qf), -1)
        lam = self.full_multipliers(lam)
        dist, dgrad = self.collision_distances(C, lam[3], need_grad, rho)
        g = (
            *self.constraints(x, tau, self.dcoef[:, None] * np.diff(C, axis=0)),
            (self.clearance[self.col_pair] - dist) / COL_SCALE,
        )
        phi = [np.maximum(0.0, gi + li / rho) for gi, li in zip(g, lam, strict=True)]
        L = self.w_track * np.sum(rq**2) + self.w_kp * np.sum(rp**2)
        merit = L + self.w_acc * np.sum(qdd_r**2) + 0.5 * rho * sum(np.sum(p**2) for p in phi)
        if not need_grad:
            return merit, L, g
        # gradient wrt all coefficients [nc, J]
        # one sum for the two terms on the frames, through the transposes built once (the same sums)
        grad = self.frames_T @ (2 * self.w_track * rq + np.einsum("nij,ni->nj", Jp, 2 * self.w_kp * rp))
        grad += self.reg_T @ (2 * self.w_acc * qdd_r)
        ph_t, ph_v, ph_q, ph_c = phi  # each [2, ...]: upper and lower bound; ph_c [R]
        w_t = rho * (ph_t[0] - ph_t[1]) / self.tau_lim
        w_v = rho * (ph_v[0] - ph_v[1]) / self.qd_lim
        # the Gauss-Newton model holds the active rows and those within `near_active` of becoming
        # active: a step that pushes a neighbouring sample over its limit is then seen coming
        d = self.cfg.near_active
        near = [gi + li / rho > -d for gi, li in zip(g, lam, strict=True)]
        act_t = near[0][0] | near[0][1]
        rows_t = np.flatnonzero(act_t.any(axis=1))
        ab = self.ab_const.copy()
        jtj = np.matmul(Jp.transpose(0, 2, 1), Jp)
        jtj *= 2 * self.w_kp
        self.band.add_kron(ab, f.span, f.b, jtj, self.kron_w)
        if len(rows_t):
            A, Bv, M = self.tau_derivatives(qs[rows_t], vs[rows_t], as_[rows_t])
            wt = w_t[rows_t]
            sub = [mat[rows_t] for mat in c.matrices]
            grad += sub[0].T @ np.einsum("nij,ni->nj", A, wt)
            grad += sub[1].T @ np.einsum("nij,ni->nj", Bv, wt)
            grad += sub[2].T @ np.einsum("nij,ni->nj", M, wt)
            # eq. (24): rows dtau_j/dC_local[(r, j')] of the active (sample, joint) pairs, x sqrt(rho)/lim
            si, ji = np.nonzero(act_t[rows_t])
            samp = rows_t[si]
            G = (
                A[si, ji][:, None, :] * c.b[samp][:, :, None]
                + Bv[si, ji][:, None, :] * c.bd[samp][:, :, None]
                + M[si, ji][:, None, :] * c.bdd[samp][:, :, None]
            ).reshape(len(si), -1) * (np.sqrt(rho) / self.tau_lim[ji])[:, None]
            iv, blk = bspline.grouped_products_compact(c.span[samp], G, G)
            self.band.add(ab, blk, "rasb", iv)
        # speed: the derivative spline's coefficients v_i = a_i (C[i+1] - C[i]) (exact bound)
        act_v = near[1][0] | near[1][1]
        dv = self.dcoef[:, None] * w_v  # d merit / d v_i, times a_i
        grad[1:] += dv
        grad[:-1] -= dv
        hv = (act_v * (rho / self.qd_lim**2)) * self.dcoef[:, None] ** 2  # [nc-1, J]
        J = self.J
        ab[0, J:] += hv.reshape(-1)
        ab[0, :-J] += hv.reshape(-1)
        ab[J, :-J] -= hv.reshape(-1)
        if self.n_col:
            self._collision_terms(grad, ab, ph_c, dgrad, g[3] + lam[3] / rho, rho)
        # position bounds on the free coefficients (diagonal)
        grad_free = grad[bspline.N_FIXED : -bspline.N_FIXED].reshape(-1) + rho * (ph_q[0] - ph_q[1])
        ab_free = self.band.free(ab)
        ab_free[0] += rho * (near[2][0] | near[2][1])
        return merit, L, g, grad_free, ab_free

    def _collision_terms(self, grad, ab, ph_c, dgrad, shifted, rho):
        """d_min - d rows (normalised by COL_SCALE): gradient, and the Gauss-Newton rows of those
        within collision_near_m of d_min, like eq. (24)'s torque rows (d's gradient times the basis)."""
        cb = self.colb
        grad += cb.matrices[0].T @ ((-rho * ph_c / COL_SCALE)[:, None] * dgrad)
        rows = np.flatnonzero(shifted > -self.cfg.collision_near_m / COL_SCALE)
        if len(rows):
            # a row's Gauss-Newton term is kron(b b^T, g g^T) (g = d's gradient): the sparse kron path
            gr = dgrad[rows] * (np.sqrt(rho) / COL_SCALE)
            self.band.add_kron(ab, cb.span[rows], cb.b[rows], gr[:, :, None] * gr[:, None, :])

    def constraints(self, x, tau, v_coef):
        """G of eq. (11), normalised: each row <= 0 is feasible. (tau at the constraint samples, qd's
        control polygon, the position coefficient bounds)."""
        t = tau / self.tau_lim
        v = v_coef / self.qd_lim
        return (np.stack([t - 1, -t - 1]), np.stack([v - 1, -v - 1]), np.stack([x - self.hi_x, self.lo_x - x]))

    def set_bounds_x(self):
        nfree = self.nc - 2 * bspline.N_FIXED
        self.hi_x = np.tile(self.hi, nfree)
        self.lo_x = np.tile(self.lo, nfree)


class _Outcome(NamedTuple):
    x: np.ndarray
    lam: tuple
    rho: float
    converged: bool
    inner: int
    outer_log: list
    violation: float


def _inner(solver: _Solver, x, lam, rho, cfg: Config, mu: float):
    """Levenberg-Marquardt on the augmented Lagrangian at fixed (lambda, sigma): banded
    (H + mu D) dx = -grad, a step kept when the merit falls, mu adapted by the gain ratio. D is the
    diagonal of the objective's own (constant) Hessian, not of H: damping in the metric of L lets
    steps slide along active constraints, whose sigma-sized curvature would otherwise freeze them."""
    it = 0
    D = solver.band.free(solver.ab_const)[0] + 1e-12
    T = solver.ab_metric * rho
    merit, L, g, grad, ab = solver.evaluate(x, lam, rho, True)
    evals = 0
    while it < cfg.max_inner:
        it += 1
        damped = ab.copy()
        if cfg.damping == "torque":
            damped += mu * T
            damped[0] += mu * D
        else:
            damped[0] += mu * (D if cfg.damping == "objective" else ab[0]) + 1e-12
        try:
            cb = cholesky_banded(damped, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            mu = max(mu * 10, 1e-6)
            continue
        dx = -cho_solve_banded((cb, True), grad, check_finite=False)
        big = np.abs(dx).max()
        if big > cfg.max_step_rad:
            dx *= cfg.max_step_rad / big
        if cfg.q_bounds == "project":  # stay in the coefficient box: the step ends on its faces
            dx = np.clip(x + dx, solver.lo_x, solver.hi_x) - x
        pred = -0.5 * float(grad @ dx)
        if pred < cfg.inner_rtol * L + cfg.inner_atol:  # relative to the objective, not the penalty
            break
        m_new, *_ = solver.evaluate(x + dx, lam, rho, False)
        evals += 1
        gain = (merit - m_new) / pred
        if gain < 0.25:
            # rows the step switched on make the model optimistic: try shorter steps along dx
            # (merit evaluations only) before damping more
            for alpha in (0.5, 0.25, 0.125):
                m_a, *_ = solver.evaluate(x + alpha * dx, lam, rho, False)
                evals += 1
                if m_a < m_new and m_a <= merit - 1e-4 * alpha * 2 * pred:
                    m_new, dx, gain = m_a, alpha * dx, (merit - m_a) / (alpha * pred)
                    mu *= 2  # the full step was too long: a little more damping next time
                    break
        if gain > 0:
            x = x + dx
            mu *= max(1 / 3, 1 - (2 * gain - 1) ** 3)
            small = merit - m_new < cfg.inner_rtol * L + cfg.inner_atol
            merit, L, g, grad, ab = solver.evaluate(x, lam, rho, True)
            if small:
                break
        else:
            mu = max(mu * 4, 1e-6)
    return x, it, mu


def _alm(solver: _Solver, x, lam, rho, cfg: Config, outer_log: list, refinement: int = 0) -> _Outcome:
    """Eq. (13)-(16): minimise the augmented Lagrangian in x, update the multipliers and sigma."""
    inner_total = 0
    converged = False
    lam = solver.full_multipliers(lam)
    viol = np.inf
    mu = 1e-3
    psi_prev = np.inf
    stuck = 0
    for _ in range(cfg.max_outer):
        x, it, mu = _inner(solver, x, lam, rho, cfg, mu)
        inner_total += it
        _, L, g = solver.evaluate(x, lam, rho, False)
        psi = [np.maximum(gi, -li / rho) for gi, li in zip(g, lam, strict=True)]
        psi_inf = max(float(np.abs(p).max(initial=0.0)) for p in psi)
        viol = max(float(gi.max(initial=-np.inf)) for gi in g)
        lam = tuple(np.maximum(0.0, li + rho * gi) for gi, li in zip(g, lam, strict=True))
        outer_log.append(
            {
                "sigma": rho,
                "objective": float(L),
                "violation": max(viol, 0.0),
                "psi": psi_inf,
                "inner": it,
                "refinement": refinement,
            }
        )
        if psi_inf <= cfg.feas_tol:
            converged = True
            break
        # at sigma_bar, two outer iterations without a 10 % fall of ||psi||: give up early
        stuck = stuck + 1 if (rho >= cfg.sigma_bar and psi_inf > 0.9 * psi_prev) else 0
        if stuck >= 2:
            break
        # eq. (16); with sigma_growth="stall" only while ||psi|| fails to fall 4x (Bertsekas' rule)
        stalled = psi_inf > 0.25 * psi_prev
        psi_prev = psi_inf
        if rho < cfg.sigma_bar and (cfg.sigma_growth == "always" or stalled):
            rho = min(rho * cfg.alpha, cfg.sigma_bar)
    return _Outcome(x, lam, rho, converged, inner_total, outer_log, viol)


class DenseCheck(NamedTuple):
    times: np.ndarray
    tau_ratio: np.ndarray  # [T, J] |tau| / tau_max
    qd_ratio: np.ndarray
    q_violation: np.ndarray  # [T, J] rad outside the bounds (0 inside)
    tau: np.ndarray


def dense_check(model, limits, spl, t_end: float, rate_hz: float) -> DenseCheck:
    """The trajectory at `rate_hz` (both ends included): RNEA torques and limit ratios."""
    t = check_grid(0.0, t_end, rate_hz)
    q, v, a = spl(t), spl(t, 1), spl(t, 2)
    tau = _rnea_all(model, model.createData(), q, v, a, np.empty_like(q))
    qv = np.maximum(0.0, np.maximum(q - limits.q_max, limits.q_min - q))
    return DenseCheck(t, np.abs(tau) / limits.tau_max, np.abs(v) / limits.qd_max, qv, tau)


def _violating_times(chk: DenseCheck, threshold: float) -> np.ndarray:
    """Times of the local maxima of each joint's torque ratio above `threshold` (speeds and positions
    are bounded exactly through the spline's control polygons)."""
    r = chk.tau_ratio
    over = r > threshold
    if not over.any():
        return np.array([])
    peak = np.zeros_like(over)
    peak[1:-1] = (r[1:-1] >= r[:-2]) & (r[1:-1] >= r[2:])
    peak[[0, -1]] = True
    return np.unique(chk.times[np.nonzero(over & peak)[0]])


def _certify(problem: Problem, motion: Motion, rate_hz: float, collision=None) -> dict:
    """The independent 1 kHz plan check (bench.plancheck) of the limits and, with `collision`,
    of self-collision (every pair at least 0 apart). `self_check` keeps the collision check's
    penetrating samples for the refinement."""
    from bench.plancheck import sample_times

    pc = check_plan(problem.model, problem.limits, motion, rate_hz=rate_hz)
    res = {
        "checker": "bench.plancheck.check_plan",
        "max_torque_ratio": float(pc.max_torque_ratio),
        "max_velocity_ratio": float(pc.max_velocity_ratio),
        "max_position_violation_rad": float(pc.max_position_violation_rad),
    }
    res["limits_passed"] = bool(
        res["max_torque_ratio"] <= CERTIFY_TOL
        and res["max_velocity_ratio"] <= CERTIFY_TOL
        and res["max_position_violation_rad"] <= CERTIFY_Q_TOL
    )
    res["passed"] = res["limits_passed"]
    if collision is not None:
        t = sample_times(motion, rate_hz)
        sc = collision.check(motion.sample(t).q, tol=np.inf)  # the sign only: the plan check reports the minimum
        res["min_self_distance_m"] = sc.min_distance_m
        res["min_self_distance_pair"] = sc.pair
        res["self_collision_fraction"] = sc.colliding_fraction
        res["passed"] = res["limits_passed"] and sc.min_distance_m >= 0.0
        res["self_check"] = {"times": t[sc.penetrating[:, 0]], "pairs": sc.penetrating[:, 1]}
    return res


LEAD_SPEED_FRACTION = 0.75  # the lead-in/out peaks at this fraction of the speed limit (2.5 x the mean)


def lead_time(q_from: np.ndarray, q_to: np.ndarray, qd_max: np.ndarray, minimum: float) -> float:
    """Time to move between postures at well under the speed limits: a smooth profile peaks near
    PEAK_TO_MEAN_SPEED x its mean speed, and the peak is kept at LEAD_SPEED_FRACTION of the limit."""
    return float(max(minimum, PEAK_TO_MEAN_SPEED / LEAD_SPEED_FRACTION * np.max(np.abs(q_to - q_from) / qd_max)))


def retarget(problem: Problem, config: Config) -> MethodResult:
    """Solve problem (12) for `problem`; one BLAS thread (the band solves are small, threads only
    contend with the runner's other workers)."""
    with threadpool_limits(limits=1, user_api="blas"):
        return _retarget(problem, config)


def _retarget(problem: Problem, config: Config) -> MethodResult:
    """Solve; a solve that cannot meet a torque limit on the Algorithm-1 time axis is retried
    slower (the time axis x slowdown_factor, up to `slowdown_retries` times): accelerations, and
    with them the inertial torques, fall with the square of the stretch."""
    problem, separated = _collision_free_reference(problem, config)
    result = _solve(problem, config)
    tries = [dict(time_scale=config.time_scale, status=result.status, iterations=result.iterations)]
    cfg = config
    t_total = result.solve_time_s
    for _ in range(config.slowdown_retries):
        if result.status != "not_converged" or "torque" not in result.message:
            break
        cfg = dataclasses.replace(cfg, time_scale=cfg.time_scale * cfg.slowdown_factor)
        result = _solve(problem, cfg)
        t_total += result.solve_time_s
        tries.append(dict(time_scale=cfg.time_scale, status=result.status, iterations=result.iterations))
    result.log["slowdown_tries"] = tries
    if separated:
        result.log["separated_reference"] = separated
    return result._replace(solve_time_s=t_total, iterations=sum(t["iterations"] for t in tries))


def _collision_free_reference(problem: Problem, cfg: Config) -> tuple[Problem, dict]:
    """With the constraint on: the problem with q_c out of self-collision (bench.selfseparate) to
    d_min + separate_margin_m (pairs built closer: 3/4 of their gap at rest), and its log."""
    sc = _collision(problem, cfg)
    if sc is None or not cfg.separate_reference:
        return problem, {}
    target = np.minimum(sc.clearance(cfg.d_min_m) + cfg.separate_margin_m, 0.75 * np.maximum(sc.rest_distance, 0.0))
    return separated_problem(problem, sc, target)


def _check_config(cfg: Config) -> None:
    bad = [
        (cfg.knot_dt > 0, "knot_dt must be > 0"),
        (cfg.constraint_per_knot >= 1, "constraint_per_knot must be >= 1"),
        (0 < cfg.retime_safety <= 1, "retime_safety must be in (0, 1]"),
        (0 < cfg.margin <= 1, "margin must be in (0, 1]"),
        (cfg.sigma0 > 0 and cfg.sigma_bar >= cfg.sigma0, "need 0 < sigma0 <= sigma_bar"),
        (cfg.alpha >= 1, "alpha must be >= 1 (the seed uses 5 to 10)"),
        (cfg.max_outer >= 1 and cfg.max_inner >= 1 and cfg.max_refinements >= 0, "iteration limits must be >= 1"),
        (cfg.check_rate_hz > 0 and cfg.fd_step > 0 and cfg.lead_min_s >= 0, "rates, steps and times must be > 0"),
        (
            MIN_CHECK_RATE_HZ <= cfg.check_rate_hz <= MAX_CHECK_RATE_HZ,
            f"check_rate_hz must be in [{MIN_CHECK_RATE_HZ:g}, {MAX_CHECK_RATE_HZ:g}] (not below the 1 kHz check)",
        ),
        (cfg.feas_tol > 0 and cfg.max_step_rad > 0, "feas_tol and max_step_rad must be > 0"),
        (cfg.lead_s is None or cfg.lead_s >= 0, "lead_s must be >= 0"),
        (cfg.time_scale > 0 and cfg.slowdown_factor >= 1 and cfg.slowdown_retries >= 0, "bad slowdown settings"),
        (0 < cfg.torque_retime_target <= 1, "torque_retime_target must be in (0, 1]"),
        (cfg.refine_sigma_drop >= 1, "refine_sigma_drop must be >= 1"),
        # what a setting may make the solver allocate or repeat (knots, samples, time axis, loops)
        (cfg.knot_dt >= 1e-3 and cfg.constraint_per_knot <= 100, "need knot_dt >= 0.001 s, constraint_per_knot <= 100"),
        (cfg.time_scale <= 10 and cfg.slowdown_factor <= 10 and cfg.slowdown_retries <= 10, "slowdown settings <= 10"),
        ((cfg.lead_s or 0) <= 60 and cfg.lead_min_s <= 60, "lead_s and lead_min_s must be <= 60 s"),
        (max(cfg.max_outer, cfg.max_inner, cfg.max_refinements) <= 1000, "iteration limits must be <= 1000"),
    ]
    for ok, msg in bad:
        if not ok:
            raise BadInput(f"alm: {msg}")


def grids_and_bounds(problem: Problem, cfg, frame_times, lead_out: float):
    """The uniform knots over [0, last frame + lead-out], the constraint grid (`constraint_per_knot`
    a knot interval) and the position box: the limits less `q_margin_rad`, widened to hold the rest
    postures (shared with methods/alm_zmp.py)."""
    lim = problem.limits
    t_end = float(frame_times[-1] + lead_out)
    knots = bspline.uniform_knots(t_end, cfg.knot_dt)
    cons_times = np.linspace(0.0, t_end, bspline.n_intervals(knots) * cfg.constraint_per_knot + 1)
    lo = np.minimum(lim.q_min + cfg.q_margin_rad, np.minimum(problem.q_start, problem.q_end))
    hi = np.maximum(lim.q_max - cfg.q_margin_rad, np.maximum(problem.q_start, problem.q_end))
    return knots, cons_times, np.minimum(lo, hi), np.maximum(lo, hi)


def _setup(problem: Problem, cfg: Config, q_clip: np.ndarray, frame_times: np.ndarray, lead_out: float):
    """The spline basis, the sample grids, the solver and its initial guess for one time axis."""
    J = problem.n_joints
    t_end = float(frame_times[-1] + lead_out)
    # 2. the spline basis and the sample grids
    knots, cons_times, lo, hi = grids_and_bounds(problem, cfg, frame_times, lead_out)
    solver = _Solver(problem, cfg, knots, frame_times, cons_times, lo, hi)
    solver.set_bounds_x()

    # initial guess: the spline closest to the re-timed q_c clipped to the bounds (the quadratic
    # part of L), so no coefficient needs clipping
    nfix = bspline.N_FIXED * J
    c0 = np.zeros((solver.nc, J))
    c0[: bspline.N_FIXED] = problem.q_start
    c0[-bspline.N_FIXED :] = problem.q_end
    fm = solver.frames.matrices[0]
    q_fit = np.clip(q_clip, solver.lo, solver.hi)
    rm = solver.reg.matrices[2]
    rhs = fm.T @ (2 * solver.w_track * (q_fit - fm @ c0)) - rm.T @ (2 * solver.w_acc * (rm @ c0))
    rhs = rhs.reshape(-1)[nfix:-nfix]
    ab0 = solver.band.free(solver.ab_const)
    ab0[0] += 1e-10
    x = cho_solve_banded((cholesky_banded(ab0, lower=True), True), rhs)
    x = np.clip(x, solver.lo_x, solver.hi_x)
    return solver, x, knots, t_end


class _Axis(NamedTuple):
    """One time axis (Algorithm 1, then the torque stretch) and the solver set up on it."""

    retimed: object  # bench.retime result on q_c
    lead_in: float
    lead_out: float
    frame_times: np.ndarray
    torque_factor: np.ndarray
    solver: _Solver
    x: np.ndarray
    knots: np.ndarray
    t_end: float


class _Refined(NamedTuple):
    """The ALM solves and certification rounds on one axis."""

    x: np.ndarray
    lam: tuple
    rho: float
    spl: object
    cert: dict
    chk: DenseCheck | None
    inner: int
    outer_log: list
    refinements: list


def _solve(problem: Problem, config: Config) -> MethodResult:
    t0 = time.perf_counter()
    cfg = config
    _check_config(cfg)
    log: dict = {"gradient": cfg.gradient}

    def fail(status, message, motion=None, iterations=0):
        log["timings_s"] = {"total": time.perf_counter() - t0}
        return MethodResult(status, motion, iterations, time.perf_counter() - t0, message, log)

    why = _rest_infeasible(problem, cfg)
    if why:
        return fail("infeasible", why)
    ref_static, static_joints = _static_reference(problem, log)
    ax = _time_axis(problem, cfg)
    t_setup = time.perf_counter() - t0
    run = _refine(problem, cfg, ax)
    t_solve = time.perf_counter() - t0 - t_setup
    motion = _motion(problem, run.spl, ax.frame_times)  # the spline `cert` certified
    log.update(_solve_log(problem, ax, run, motion))
    log["timings_s"] = {
        "setup": t_setup,
        "solve": t_solve,
        "certify": time.perf_counter() - t0 - t_setup - t_solve,
        "total": time.perf_counter() - t0,
    }
    motion.meta.update({"solver": "alm", "time_stretch": log["time_stretch"]})
    cert, iterations = run.cert, run.inner
    if cert["passed"]:
        msg = ""
        if static_joints:
            msg = f"reference poses need more static torque than {', '.join(static_joints)} have: the motion deviates"
        return MethodResult("ok", motion, iterations, time.perf_counter() - t0, msg, log)
    if cert["limits_passed"]:  # only the self-collision check failed
        status, msg = (
            "not_converged",
            f"self-collision {cert['min_self_distance_pair']} at {cert['min_self_distance_m'] * 1000:.1f} mm "
            f"after {len(run.outer_log)} ALM iterations",
        )
    else:
        status, msg = _limit_failure(problem, cfg, ax, run, ref_static, static_joints)
    if status == "infeasible":
        return fail(status, msg, motion, iterations)
    return MethodResult(status, motion, iterations, time.perf_counter() - t0, msg, log)


def _rest_infeasible(problem: Problem, cfg: Config) -> str:
    """Why the rest postures make the problem infeasible ('' if they do not): outside the bounds,
    not holdable at rest, or self-colliding (the spline starts and ends there)."""
    lim, names = problem.limits, problem.joint_names
    for label, q in (("start", problem.q_start), ("end", problem.q_end)):
        out = np.flatnonzero((q < lim.q_min - CERTIFY_Q_TOL) | (q > lim.q_max + CERTIFY_Q_TOL))
        if len(out):
            return f"the {label} rest posture is outside the bounds of {names[out[0]]}"
    rest_static = _static_over(problem, np.stack([problem.q_start, problem.q_end]))
    if rest_static.max() > 1.0:
        j = int(np.argmax(rest_static.max(axis=0)))
        return f"holding the rest posture needs {rest_static[:, j].max():.2f} x the torque limit of {names[j]}"
    sc = _collision(problem, cfg)
    if sc is not None:
        for label, q in (("start", problem.q_start), ("end", problem.q_end)):
            d = sc.distances(q).distance
            if len(d) and d.min() < 0:
                k = int(np.argmin(d))
                return f"the {label} posture self-collides: {sc.pair_names[k]} {d[k] * 1000:.1f} mm"
    return ""


def _collision(problem: Problem, cfg: Config):
    """The problem's self-collision model when the constraint is on, else None."""
    sc = getattr(problem, "collision", None)
    return sc if cfg.self_collision and sc is not None and sc.n_pairs else None


def _static_reference(problem: Problem, log: dict) -> tuple[np.ndarray, list[str]]:
    """Gravity torque ratios of the reference poses, and the joints no timing can hold there."""
    lim, names = problem.limits, problem.joint_names
    ref_static = _static_over(problem, np.clip(problem.q_ref, lim.q_min, lim.q_max))
    static_joints = [names[j] for j in np.flatnonzero(ref_static.max(axis=0) > 1.0)]
    log["static_reference"] = {
        "max_gravity_torque_ratio": float(ref_static.max()),
        "joints_over_limit": static_joints,
        "frames_over_limit": int((ref_static.max(axis=1) > 1.0).sum()),
    }
    return ref_static, static_joints


def _time_axis(problem: Problem, cfg: Config) -> _Axis:
    """1. Algorithm 1 (on q_c clipped to the bounds: the robot cannot follow the part outside them
    anyway, and a jump into or out of an unreachable range is no speed the robot has to meet), the
    lead-in/out, then the torque stretch; the solver and its initial guess on that axis."""
    lim = problem.limits
    q_clip = np.clip(problem.q_ref, lim.q_min, lim.q_max)
    rt = retime(q_clip, problem.fps, lim.qd_max, cfg.retime_safety)
    if cfg.lead_s is None:
        lead_in = lead_time(problem.q_start, q_clip[0], lim.qd_max, cfg.lead_min_s)
        lead_out = lead_time(q_clip[-1], problem.q_end, lim.qd_max, cfg.lead_min_s)
    else:
        lead_in = lead_out = float(cfg.lead_s)
    frame_times = lead_in + cfg.time_scale * rt.times
    solver, x, knots, t_end = _setup(problem, cfg, q_clip, frame_times, lead_out)
    torque_factor = np.ones(len(frame_times) - 1)
    if cfg.torque_retime:
        # Algorithm 1 for torque: where the initial guess (the re-timed q_c's spline) needs more than
        # torque_retime_target x the limit, slow that stretch down and start again from it
        cons = solver.reg
        C = solver.coefs(x)
        qs, vs, as_ = (bspline.evaluate(cons, C, nu) for nu in range(3))
        tau = _rnea_all(solver.model, solver.data, qs, vs, as_, np.empty_like(qs))
        grav = np.array([pin.computeGeneralizedGravity(solver.model, solver.data, q) for q in qs])
        new_times, torque_factor = torque_stretch(
            cons.times, tau, grav, lim.tau_max, frame_times, target=cfg.torque_retime_target, window_s=cfg.knot_dt
        )
        if torque_factor.max() > 1.0:
            frame_times = new_times
            solver, x, knots, t_end = _setup(problem, cfg, q_clip, frame_times, lead_out)
    solver.screen_collisions(x)
    return _Axis(rt, lead_in, lead_out, frame_times, torque_factor, solver, x, knots, t_end)


def _refine(problem: Problem, cfg: Config, ax: _Axis) -> _Refined:
    """3-6. ALM, then certification: torque peaks and self-collisions the 1 kHz check finds
    between the constraint samples become new rows and the solve resumes warm-started."""
    solver, x, knots, J = ax.solver, ax.x, ax.knots, problem.n_joints
    lim = problem.limits
    nc = len(solver.cons.times)
    lam = (np.zeros((2, nc, J)), np.zeros((2, solver.nc - 1, J)), np.zeros((2, len(x))), np.zeros(solver.n_col))
    rho = cfg.sigma0
    outer_log: list = []
    refinements: list = []
    inner_total = 0
    restarts = 0
    for ref in range(cfg.max_refinements + 1):
        outcome = _alm(solver, x, lam, rho, cfg, outer_log, ref)
        x, lam, rho = outcome.x, outcome.lam, outcome.rho
        inner_total += outcome.inner
        # the position rows are met to feas_tol: clip the coefficients onto the real bounds, which
        # by the convex-hull property bounds q(t) at every instant (a change of <= feas_tol rad)
        x = np.clip(x, np.tile(lim.q_min, len(x) // J), np.tile(lim.q_max, len(x) // J))
        spl = bspline.spline(knots, solver.coefs(x))
        # the independent 1 kHz check first (one pass when it passes, as in most rounds that end
        # the loop); only when it sees a torque over the limit does the solver's own dense pass
        # look for where (every violating peak, not just the worst)
        cert = _certify(problem, _motion(problem, spl, ax.frame_times), cfg.check_rate_hz, _collision(problem, cfg))
        more = ref < cfg.max_refinements and outcome.converged
        chk = None
        new_times = np.array([])
        if more and cert["max_torque_ratio"] > 1.0:
            chk = dense_check(problem.model, lim, spl, ax.t_end, cfg.check_rate_hz)
            new_times = _densified(_violating_times(chk, 1.0), knots, ax.t_end)
        self_check = cert.pop("self_check", None)  # arrays: not for the log
        # collision rows only after a penetration: a plan clear at 1 kHz needs no other round for them
        hit = self_check is not None and len(self_check["times"]) > 0
        new_rows = solver.collision_rows_for(x, self_check) if more and hit else 0
        refinements.append(
            {
                "constraint_samples": len(solver.cons.times),
                "collision_rows": solver.n_col,
                "dense_torque_ratio": cert["max_torque_ratio"],
                "dense_velocity_ratio": cert["max_velocity_ratio"],
                "min_self_distance_m": cert.get("min_self_distance_m", float("nan")),
                "converged": outcome.converged,
                "violating_peaks": len(new_times),
                "new_collision_rows": new_rows,
            }
        )
        if not more or (len(new_times) == 0 and new_rows == 0):
            break
        lam = _warm_start(solver, lam, new_times, new_rows)
        rho = max(cfg.sigma0, rho / cfg.refine_sigma_drop)
        if new_rows and restarts < MAX_RESTARTS and cert["min_self_distance_m"] < -cfg.d_min_m:
            # bodies that had no rows went deep into each other (the limits pulled the arms off
            # the reference): from there the rows' normals point both ways and the solve does
            # not come out; start again from the initial guess with the rows in place
            restarts += 1
            x, lam, rho = ax.x.copy(), tuple(np.zeros_like(v) for v in lam), cfg.sigma0
            refinements[-1]["restarted"] = True
    return _Refined(x, lam, rho, spl, cert, chk, inner_total, outer_log, refinements)


def _densified(new_times: np.ndarray, knots: np.ndarray, t_end: float) -> np.ndarray:
    """The peaks and their knot intervals densified (8 samples): one round per region rather than
    a new peak next to the old one each round."""
    if not len(new_times):
        return new_times
    h = knots[bspline.DEGREE + 1] - knots[bspline.DEGREE]
    m0 = np.floor(new_times / h)
    dense = (np.unique(m0)[:, None] + np.linspace(0, 1, 9)[None, :-1]).ravel() * h
    return np.unique(np.concatenate([new_times, dense[(dense > 0) & (dense < t_end)]]))


def _warm_start(solver: _Solver, lam: tuple, new_times: np.ndarray, new_rows: int) -> tuple:
    """Multipliers after new rows: the old samples' kept, zeros for the new ones (collision rows
    were appended by the solver, which keeps their multipliers in its own order)."""
    lam_t = lam[0]
    if len(new_times):
        old = solver.cons.times
        merged = np.concatenate([old, new_times])
        order = np.argsort(merged, kind="stable")
        solver.set_constraint_times(merged)
        lam_t = _extend(lam[0], order, len(old))
    lam_c = np.zeros(solver.n_col)
    lam_c[solver.col_old_index] = lam[3][solver.col_old_source]
    return (lam_t, lam[1], lam[2], lam_c)


def _solve_log(problem: Problem, ax: _Axis, run: _Refined, motion: Motion) -> dict:
    solver, rt, names = ax.solver, ax.retimed, problem.joint_names
    motion_s = motion.duration_s
    _, L, _ = solver.evaluate(run.x, run.lam, run.rho, False)
    return {
        "retimed_times": rt.times.tolist(),
        "frame_times": ax.frame_times.tolist(),
        "algorithm1_stretch": rt.time_stretch,
        "algorithm1_worst_joint": names[rt.worst_joint] if rt.worst_joint >= 0 else None,
        "torque_stretch_max": float(ax.torque_factor.max()),
        "torque_stretched_intervals": int((ax.torque_factor > 1.0).sum()),
        "lead_in_s": ax.lead_in,
        "lead_out_s": ax.lead_out,
        "time_stretch": motion_s / problem.duration_s,
        "knots": len(ax.knots),
        "coefficients": solver.nc * problem.n_joints,
        "free_coefficients": len(run.x),
        "frame_samples": problem.n_frames,
        "constraint_samples": len(solver.cons.times),
        "collision_rows": solver.n_col,
        "outer": run.outer_log,
        "refinements": run.refinements,
        "certification": run.cert,
        "objective": float(L),
        "inner_iterations": run.inner,
        "pinocchio_calls": dict(solver.stats),
    }


def _limit_failure(problem, cfg: Config, ax: _Axis, run: _Refined, ref_static, static_joints) -> tuple[str, str]:
    """Why not (status, message): a limit no timing can meet (static torque), or a solve that
    stopped early."""
    lim, names = problem.limits, problem.joint_names
    chk = run.chk if run.chk is not None else dense_check(problem.model, lim, run.spl, ax.t_end, cfg.check_rate_hz)
    joint = int(np.argmax(np.maximum(chk.tau_ratio.max(axis=0), chk.qd_ratio.max(axis=0))))
    sol_static = _static_over(problem, run.spl(chk.times[::10]))
    if sol_static.max() > 1.0 or names[joint] in static_joints:
        j = int(np.argmax(sol_static.max(axis=0))) if sol_static.max() > 1.0 else joint
        over = max(float(sol_static[:, j].max()), float(ref_static[:, j].max()))
        return "infeasible", f"holding the poses needs {over:.2f} x the static torque limit of {names[j]}"
    cert = run.cert
    worst = "torque" if cert["max_torque_ratio"] > cert["max_velocity_ratio"] else "velocity"
    return (
        "not_converged",
        f"{worst} limit of {names[joint]} not met (torque x{cert['max_torque_ratio']:.3f}, "
        f"velocity x{cert['max_velocity_ratio']:.3f}) after {len(run.outer_log)} ALM iterations",
    )


def _motion(problem: Problem, spl, frame_times: np.ndarray) -> Motion:
    return Motion(
        joint_names=tuple(problem.joint_names),
        spline=spl,
        interpolation="quartic B-spline, uniform knots (ALM, seed eq. 21-23)",
        frame_times=frame_times,
        robot=problem.robot,
        method="alm",
        clip=problem.clip,
    )


def _extend(lam: np.ndarray, order: np.ndarray, n_old: int) -> np.ndarray:
    """Multipliers [2, n_old, J] -> [2, n_new, J] in the merged (sorted) sample order, new ones 0."""
    full = np.zeros((lam.shape[0], len(order), lam.shape[2]))
    full[:, :n_old] = lam
    return full[:, order]


class _Alm:
    name = "alm"
    description = "seed paper: Algorithm 1 re-timing, quartic B-splines, augmented Lagrangian, analytic RNEA gradients"
    tags = ("optimisation", "torque-limits", "velocity-limits", "retiming", "seed")
    enforces = ("position", "velocity", "torque")
    Config = Config
    check_config = staticmethod(_check_config)

    def retarget(self, problem: Problem, config: Config) -> MethodResult:
        return retarget(problem, config)


METHOD = _Alm()
