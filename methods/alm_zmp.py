"""`alm_zmp`: the seed paper's method with the legs, the pelvis and the ZMP inside the problem.

One problem for the whole standing robot, on the ALM machinery of methods/alm.py (Algorithm 1
re-timing, quartic B-splines with rest ends, the augmented Lagrangian's outer and inner loops):
- variables: the upper body's spline coefficients (as `alm`) and a spline of the pelvis
  translation p(t) from its standing position (world x, y, z; orientation kept upright), at rest
  at both ends: zero, or where a rest posture's ZMP is short of `rest_margin_m` inside the soles a
  horizontal offset that balances it (bench.wholebody.balanced_rest; the replay blends the pelvis
  there from standing), in a box the legs reach (bench.wholebody.reachable_box);
  the legs follow exactly, by inverse kinematics, so that both soles stay flat and
  fixed (bench.wholebody: q_legs(p), qd_legs = K pd, qdd_legs from the feet's zero acceleration);
- objective: `alm`'s (joint and keypoint tracking on the re-timed frames, acceleration
  regulariser) + `pelvis_z_weight` x mean (p_z(t_n) - z_c[n])^2, the human's scaled vertical
  pelvis motion (the seed keeps it), + a small regulariser on p and p'';
- constraints, at the constraint samples: the upper body's torques by free-flyer RNEA with the
  pelvis and the legs moving; the legs' torques, the same RNEA rows minus the floor's push at the
  sole corners (bench.wholebody.leg_torques: what the 1 kHz check and the replay's feed-forward
  use; derivatives through its linear split map G, bench.wholebody.leg_split); the ZMP of the
  whole body inside the soles' hull shrunk by `zmp_margin_m` (rows linear in the floor wrench,
  bench.wholebody.ZmpRows) and a vertical floor force >= `min_normal_share` x the weight; the
  legs' positions and velocities; the upper body's speeds and positions through the spline's
  control polygons (exact, as `alm`); the pelvis in a box.
- derivatives: pinocchio's free-flyer RNEA derivatives chained through the legs' K and the spline
  basis; the legs' rates' own dependence on p and p' (second-order leg kinematics: K changing with
  p, the feet's Jdot v) by differences of the leg inverse kinematics along the three pelvis axes
  at the active samples only (`gradient="fd"`: every column of the rows by forward differences).
- certification: bench.wholebodycheck at 1 kHz (every joint's position, velocity and torque, the
  legs' with the floor's corner forces; the ZMP margin >= `zmp_check_margin_m`); violations add
  their times to the constraint grid and the solve resumes, as `alm` does. `ok` only when certified.

The motion's joints are the upper body's (so every replay plays it); the file also holds
`leg_joint_names` [L], `legs_q`, `legs_qd`, `legs_qdd`, `legs_tau` [T, L], `pelvis_offset`,
`pelvis_offset_d`, `pelvis_offset_dd` [T, 3] (world, from the standing pelvis), `pelvis_pos` [T, 3]
and `pelvis_quat_wxyz` [T, 4] at `times`, and the exact pelvis spline (`pelvis_spline_knots`,
`pelvis_spline_coefs` [n, 3], degree `spline_degree`). bench.wholebody.legs_from_file samples them
at any times (what a replay needs to make the legs follow the plan).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from scipy.interpolate import BSpline
from scipy.linalg import cho_solve_banded, cholesky_banded

from bench import bspline
from bench.balance import LegMotion
from bench.errors import BadInput
from bench.motion import Motion
from bench.problem import Problem
from bench.retime import retime
from bench.robots import load_robot
from bench.wholebody import StandingBody, ZmpRows, balanced_rest, reachable_box, sample_pelvis, shrunk_edges
from bench.wholebodycheck import check_whole_body
from methods import MethodResult, alm

CERTIFY_TOL = alm.CERTIFY_TOL
CERTIFY_Q_TOL = alm.CERTIFY_Q_TOL
SOLVER_IK_TOL = 1e-8  # inside the solve (the certification solves to bench.wholebody.IK_TOL)
MAX_FOOT_ERROR = 1e-6  # m / rad the legs' inverse kinematics may leave at a check sample


@dataclass(frozen=True)
class Config(alm.Config):
    # twice alm's constraint samples: the ZMP's and the leg torques' dips between 3 samples a knot
    # (6 mm of margin on Talos cmu_02_05 [0:4 s]) cost three certification rounds of about 35
    # inner iterations each; 6 a knot certified in the first round (28.3 -> 4.3 CPU-s there)
    constraint_per_knot: int = 6
    # one slower try more than alm: G1 cmu_05_06 [0:4 s] was not certified after x1.3 and x1.69
    # (left shoulder roll torque x1.017) and is at x2.2 (ok, 203.9 CPU-s for the four tries)
    slowdown_retries: int = 3
    zmp_margin_m: float = 0.015  # the solver keeps the ZMP this far inside the soles' hull
    zmp_check_margin_m: float = 0.010  # and certifies at least this margin at every 1 kHz sample
    min_normal_share: float = 0.2  # floor's vertical force >= this x the weight
    zmp_scale_m: float = 0.05  # normalisation of the ZMP rows (a row of 1 is this far outside)
    pelvis_z_weight: float = 10.0  # per m^2 (as sigma): tracking of the human's vertical pelvis motion
    pelvis_weight: float = 1.0  # per m^2: mean |p|^2, keeps the pelvis home where balance allows
    # per (m/s^2)^2: mean |p''|^2. 1e-2 rather than 1e-4: the human's vertical pelvis motion
    # tracked with its jitter tipped the legs-follow-the-plan replay (held) of G1 cmu_02_07 [0:4 s]
    # at 3.29 s (pelvis z range 1.92 cm); smoothed (1.78 cm) it stands
    pelvis_accel_weight: float = 1e-2
    pelvis_box_m: float = 0.15  # |p_x|, |p_y| and the drop -p_z: bound on the pelvis coefficients
    pelvis_rise_m: float = 0.02  # p_z bound upwards (the knees straighten: a singular leg)
    # a rest posture (start, end) whose ZMP is less than this (at least zmp_margin_m) inside the
    # soles with the pelvis at standing gets a horizontal pelvis offset that puts it this far
    # inside (bench.wholebody.balanced_rest): the plan starts and ends there, the replay blends to
    # it from standing
    rest_margin_m: float = 0.02
    max_refinements: int = 6


class _Rows:
    """The constraint rows at the samples, from the raw quantities h = [tau_up (J), floor wrench
    (6), q_legs (L), qd_legs (L), tau_legs (L)]: every group is linear in h (`R`, one row per
    quantity). tau_legs are the check's and the replay's leg torques (bench.wholebody.leg_torques:
    the RNEA rows minus the floor's push at the sole corners)."""

    def __init__(self, body: StandingBody, robot, cfg: Config, tau_lim: np.ndarray):
        self.zrows: ZmpRows = shrunk_edges(body.hull, cfg.zmp_margin_m)
        self.zs = body.weight * cfg.zmp_scale_m
        self.W, self.share = body.weight, cfg.min_normal_share
        lim = robot.full_limits
        legs = [robot.joint_names.index(j) for j in robot.leg_joint_names]
        self.leg_lo = lim.q_min[legs] + cfg.q_margin_rad
        self.leg_hi = lim.q_max[legs] - cfg.q_margin_rad
        self.leg_qd = cfg.margin * lim.qd_max[legs]
        self.leg_tau = cfg.margin * lim.tau_max[legs]
        self.tau_lim = tau_lim
        J, L, E = len(tau_lim), len(legs), len(self.zrows.b)
        self.J, self.L = J, L
        self.nh = J + 6 + 3 * L
        R = np.zeros((J + E + 1 + 3 * L, self.nh))
        R[:J, :J] = np.diag(1 / tau_lim)
        R[J : J + E, J : J + 6] = self.zrows.jacobian() / self.zs
        R[J + E, J + 2] = -1 / self.W
        R[J + E + 1 : J + E + 1 + L, J + 6 : J + 6 + L] = np.eye(L)
        R[J + E + 1 + L : J + E + 1 + 2 * L, J + 6 + L : J + 6 + 2 * L] = np.diag(1 / self.leg_qd)
        R[J + E + 1 + 2 * L :, J + 6 + 2 * L :] = np.diag(1 / self.leg_tau)
        self.R = R
        self.sizes = (J, E, 1, L, L, L)

    def groups(self, h: np.ndarray) -> list[np.ndarray]:
        J, L = self.J, self.L
        t = h[:, :J] / self.tau_lim
        w = h[:, J : J + 6]
        q = h[:, J + 6 : J + 6 + L]
        v = h[:, J + 6 + L : J + 6 + 2 * L] / self.leg_qd
        lt = h[:, J + 6 + 2 * L :] / self.leg_tau
        return [
            np.stack([t - 1, -t - 1]),
            (self.zrows.values(w) / self.zs)[None],
            ((self.share * self.W - w[:, 2:3]) / self.W)[None],
            np.stack([q - self.leg_hi, self.leg_lo - q]),
            np.stack([v - 1, -v - 1]),
            np.stack([lt - 1, -lt - 1]),
        ]

    def h_gradient(self, phi: list[np.ndarray], rho: float) -> np.ndarray:
        """d (rho/2 sum phi^2) / d h: [n, nh]."""
        per_row = [rho * (p[0] - p[1]) if len(p) == 2 else rho * p[0] for p in phi]
        return np.concatenate(per_row, axis=1) @ self.R

    def near(self, g: list[np.ndarray], lam: list[np.ndarray], rho: float, d: float) -> np.ndarray:
        """[n, n_rows] rows within `d` of becoming active (either side)."""
        return np.concatenate([(gi + li / rho > -d).any(axis=0) for gi, li in zip(g, lam, strict=True)], axis=1)


class _Solver:
    """The whole-body problem on one spline basis (the interface alm._inner / alm._alm use:
    evaluate, band, ab_const, ab_metric, lo_x, hi_x)."""

    def __init__(self, problem: Problem, robot, cfg: Config, knots, frame_times, cons_times, lo, hi):
        self.p, self.cfg, self.robot = problem, cfg, robot
        self.model, self.data = problem.model, problem.model.createData()
        self.J = J = problem.n_joints
        self.nJ = nJ = J + 3
        self.body = body = StandingBody(robot)
        wb = body.wb
        self.up_v = wb.upper_v
        self.tau_lim = cfg.margin * problem.limits.tau_max
        self.rows = _Rows(body, robot, cfg, self.tau_lim)
        self.knots = knots
        self.nc = bspline.n_coefficients(knots)
        self.band = bspline.BandAssembler(self.nc, nJ)
        self.fids = [self.model.getFrameId(f) for f in problem.keypoint_frames]
        self.kin = alm.BatchKinematics.make(self.model, self.fids)
        self.N = problem.n_frames
        self.frames = bspline.basis(knots, frame_times)
        self.kron_w = self.band.kron_weights(self.frames.span, self.frames.b)
        self.reg = bspline.basis(knots, cons_times)
        self.dcoef, _ = bspline.derivative_coefficients(knots)
        self.qd_lim = cfg.margin * problem.limits.qd_max
        z = problem.pelvis_z_ref if problem.pelvis_z_ref is not None else np.zeros(self.N)
        self.z_ref = np.clip(z, -cfg.pelvis_box_m, cfg.pelvis_rise_m)
        self.w_track, self.w_kp = 1.0 / self.N, problem.sigma / self.N
        self.w_z = cfg.pelvis_z_weight / self.N
        nr = len(cons_times)
        self.w_acc, self.w_p, self.w_pacc = cfg.accel_weight / nr, cfg.pelvis_weight / nr, cfg.pelvis_accel_weight / nr
        self._hessians(problem, nr)
        self.pelvis_box = pb = reachable_box(body, cfg.pelvis_box_m, cfg.pelvis_rise_m)
        self.z_ref = np.clip(self.z_ref, -pb, cfg.pelvis_rise_m)
        lo_c, hi_c = np.r_[lo, -pb, -pb, -pb], np.r_[hi, pb, pb, cfg.pelvis_rise_m]
        nfree = self.nc - 2 * bspline.N_FIXED
        self.lo_x, self.hi_x = np.tile(lo_c, nfree), np.tile(hi_c, nfree)
        self.set_rest(np.zeros(3), np.zeros(3))
        self.set_constraint_times(cons_times)
        self.stats = {"rnea": 0, "rnea_derivatives": 0, "leg_ik": 0, "fd_rows": 0}

    def _hessians(self, problem: Problem, nr: int) -> None:
        """The objective's constant Hessian and the LM metric (torque change per upper-body
        acceleration, ZMP change per pelvis acceleration by the cart-table model)."""
        J, f, r = self.J, self.frames, self.reg
        wf = np.zeros((len(f.times), self.nJ))
        wf[:, :J], wf[:, J + 2] = 2 * self.w_track, 2 * self.w_z
        wacc = np.r_[np.full(J, 2 * self.w_acc), np.full(3, 2 * self.w_pacc)]
        wpos = np.r_[np.zeros(J), np.full(3, 2 * self.w_p)]
        self.ab_const = self.band.zeros()
        self.band.add_kron_diag(self.ab_const, f.span, f.b, wf)
        self.band.add_kron_diag(self.ab_const, r.span, r.bdd, np.tile(wacc, (len(r.times), 1)))
        self.band.add_kron_diag(self.ab_const, r.span, r.b, np.tile(wpos, (len(r.times), 1)))
        Mrest = pin.crba(self.model, self.data, problem.q_start)
        cart = self.body.com_height / 9.81 / self.cfg.zmp_scale_m
        wt = np.r_[(np.diag(Mrest) / self.tau_lim) ** 2, np.full(3, cart**2)] / nr
        ab_t = self.band.zeros()
        self.band.add_kron_diag(ab_t, r.span, r.bdd, np.tile(wt, (len(r.times), 1)))
        self.ab_metric = self.band.free(ab_t)

    def set_rest(self, p_start: np.ndarray, p_end: np.ndarray) -> None:
        """The pelvis offsets [3] the plan starts and ends at rest with (the spline's fixed ends)."""
        self.start, self.end = np.r_[self.p.q_start, p_start], np.r_[self.p.q_end, p_end]

    def set_constraint_times(self, times):
        self.cons = bspline.basis(self.knots, np.sort(times))
        self.legs_cache = self.free_cache = None

    def coefs(self, x):
        return bspline.rest_coefficients(x, self.start, self.end)

    # --- the samples' whole-body state ----------------------------------------------------
    def state(self, C):
        """Splines at the constraint samples -> (up, pelvis, legs, Q, V, A, tau, h)."""
        c, J, b = self.cons, self.J, self.body
        zs = [bspline.evaluate(c, C, nu) for nu in range(3)]
        up = tuple(z[:, :J] for z in zs)
        pel = tuple(z[:, J:] for z in zs)
        q_init = None
        if self.legs_cache is not None:  # the last legs moved by K (p - p_last): one Newton step away
            q_last, p_last, K_last = self.legs_cache
            q_init = q_last + np.einsum("tlc,tc->tl", K_last, pel[0] - p_last)
        legs = b.legs(*pel, q_init=q_init, tol=SOLVER_IK_TOL)
        self.legs_cache = (legs.q, pel[0], legs.K)
        Q, V, A = self._full(up, pel, legs)
        tau, wrench = b.inverse_dynamics(Q, V, A)
        self.stats["rnea"] += len(Q)
        self.stats["leg_ik"] += len(Q)
        leg_tau, self.free_cache = b.leg_torques_warm(tau, legs, self.free_cache)
        h = np.concatenate([tau[:, self.up_v], wrench, legs.q, legs.qd, leg_tau], axis=1)
        return zs, legs, Q, V, A, tau, h

    def _full(self, up, pel, legs):
        return self.body.states(up, pel, legs)

    def h_derivatives(self, rows, Q, V, A, tau, legs, zs, split=None):
        """dh / d(z, z', z'') at the samples `rows`: three [n, nh, nJ] arrays. `split` [n] bool: the
        samples whose leg torque rows are wanted (None: all); elsewhere those rows are left without
        the floor's split (its sensitivities cost most of a gradient, and a leg torque row that is
        neither active nor near enters neither the gradient nor the Gauss-Newton model)."""
        if self.cfg.gradient == "fd":
            return self._h_derivatives_fd(rows, zs)
        b, wb, J, L, nJ = self.body, self.body.wb, self.J, self.rows.L, self.nJ
        m, d = b.model, b.model.createData()
        n, nv = len(rows), b.model.nv
        split = np.ones(len(rows), bool) if split is None else np.asarray(split, bool)
        dqd_p, dqdd_p, dqdd_pd, G, dGb = self._leg_sensitivities(rows, Q, V, A, legs, tau, split)
        lv, lt = wb.legs_v, slice(J + 6 + 2 * L, J + 6 + 3 * L)
        D = np.empty((3, n, nv, nv))
        for i, k in enumerate(rows):
            D[0, i], D[1, i], D[2, i] = pin.computeRNEADerivatives(m, d, Q[k], V[k], A[k])
        iu, ju = np.triu_indices(nv, 1)
        D[2][:, ju, iu] = D[2][:, iu, ju]  # pinocchio fills the upper triangle of M
        K = legs.K[rows]

        def chain(Dx):  # Dx P: the full model's columns to the spline's (upper body, pelvis)
            out = np.empty((n, nv, nJ))
            out[:, :, :J] = Dx[:, :, self.up_v]
            out[:, :, J:] = Dx[:, :, :3] @ b.R.T + Dx[:, :, lv] @ K
            return out

        DPs = [chain(D[0]), chain(D[1]), chain(D[2])]
        DPs[0][:, :, J:] += D[1][:, :, lv] @ dqd_p + D[2][:, :, lv] @ dqdd_p  # the legs' rates move with p
        DPs[1][:, :, J:] += D[2][:, :, lv] @ dqdd_pd
        Sq = _skew(Q[rows, :3])
        out = [np.zeros((n, self.rows.nh, nJ)) for _ in range(3)]
        for nu, DP in enumerate(DPs):
            top = b.R @ DP[:, :3]
            out[nu][:, :J] = DP[:, self.up_v]
            out[nu][:, J : J + 3] = top
            out[nu][:, J + 3 : J + 6] = Sq @ top + b.R @ DP[:, 3:6]  # the base wrench in world, about the origin
            out[nu][:, lt] = DP[:, lv] - G @ DP[:, :6]  # the split at fixed corners ...
        out[0][:, lt, J:] -= dGb  # ... and the corners' Jacobians moving with the legs (0 off `split`)
        out[0][:, J + 3 : J + 6, J:] -= _skew(tau[rows, :3] @ b.R.T)  # the moment of f about the origin moves with p
        out[0][:, J + 6 : J + 6 + L, J:] = K
        out[0][:, J + 6 + L : J + 6 + 2 * L, J:] = dqd_p
        out[1][:, J + 6 + L : J + 6 + 2 * L, J:] = K
        self.stats["rnea_derivatives"] += n
        return out

    def _leg_sensitivities(self, rows, Q, V, A, legs, tau, split):
        """d qd_legs / dp, d qdd_legs / dp, d qdd_legs / dp' [n, L, 3] at the samples `rows` (d q_legs
        / dp = K and d qd_legs / dp' = K are exact already), the leg torques' split G [n, L, 6] of
        the base rows and its change with p applied to them, dG/dp base [n, L, 3]. The p-columns:
        forward differences of the legs' inverse kinematics along the three axes (second-order
        kinematics, the corners' Jacobians); the p'-columns: central differences, exact (qdd_legs
        is quadratic in p'). G and dG/dp base only at the samples `split` (zero elsewhere)."""
        b = self.body
        p = Q[rows, :3] - b.wb.q0[:3]
        pd, pdd = V[rows, :3] @ b.R.T, A[rows, :3] @ b.R.T
        q0 = legs.q[rows]
        base = b.legs(p, pd, pdd, q_init=q0, tol=1e-13)
        eps, h, eps_g = 1e-6, 0.1, 1e-5
        n, L = len(rows), base.q.shape[1]
        out = [np.empty((n, L, 3)) for _ in range(3)] + [np.zeros((n, L, 3))]
        S = np.flatnonzero(split)
        base_rows = tau[rows[S], :6]
        base_s = _subset(base, S)
        G = np.zeros((n, L, 6))
        ls = b.leg_split(base_s, base_rows) if len(S) else None
        if ls is not None:
            G[S] = ls.G
        for c in range(3):
            e = np.zeros(3)
            e[c] = 1.0
            lp = b.legs(p + eps * e, pd, pdd, q_init=base.q + eps * base.K[:, :, c], tol=1e-13)
            out[0][:, :, c] = (lp.qd - base.qd) / eps
            out[1][:, :, c] = (lp.qdd - base.qdd) / eps
            # the split's change: central, a wider step (the split is ill-conditioned where its free
            # columns lose rank: its values carry ~1e-9 N m of rounding)
            if ls is not None:
                ps, qs, Ks = p[S], base_s.q, base_s.K[:, :, c]
                gp, gm = (
                    b.leg_split(b.legs(ps + s * e, pd[S], pdd[S], q_init=qs + s * Ks, tol=1e-13), base_rows, ls.free).G
                    for s in (eps_g, -eps_g)
                )
                out[3][S, :, c] = np.einsum("tlc,tc->tl", gp - gm, base_rows) / (2 * eps_g)
            dv = h * base.K[:, :, c]  # the same positions: only the speeds (and Jdot v) change
            up, dn = b.qdd_from_drift(base, base.qd + dv, pdd), b.qdd_from_drift(base, base.qd - dv, pdd)
            out[2][:, :, c] = (up - dn) / (2 * h)
        self.stats["leg_ik"] += 4 * n + 6 * len(S)
        return out[0], out[1], out[2], G, out[3]

    def h_at(self, z0, z1, z2, q_init=None):
        """h of single samples from the splines' values z0, z1, z2 [n, nJ] (the finite-difference
        reference: legs by inverse kinematics, exact)."""
        J = self.J
        legs = self.body.legs(z0[:, J:], z1[:, J:], z2[:, J:], q_init=q_init)
        Q, V, A = self._full((z0[:, :J], z1[:, :J], z2[:, :J]), (z0[:, J:], z1[:, J:], z2[:, J:]), legs)
        tau, wrench = self.body.inverse_dynamics(Q, V, A)
        return np.concatenate([tau[:, self.up_v], wrench, legs.q, legs.qd, self.body.leg_torques(tau, legs)], axis=1)

    def _h_derivatives_fd(self, rows, zs):
        eps = self.cfg.fd_step
        n = len(rows)
        base = [z[rows] for z in zs]
        h0 = self.h_at(*base)
        out = [np.zeros((n, self.rows.nh, self.nJ)) for _ in range(3)]
        for nu in range(3):
            for j in range(self.nJ):
                zz = [z.copy() for z in base]
                zz[nu][:, j] += eps
                out[nu][:, :, j] = (self.h_at(*zz) - h0) / eps
        self.stats["fd_rows"] += n * (3 * self.nJ + 1)
        return out

    # --- the merit -------------------------------------------------------------------------
    def keypoints(self, qf, jac):
        P, Jp = self.kin(qf, jac and self.cfg.gradient != "fd")
        if jac and self.cfg.gradient == "fd":  # forward differences of the same kinematics
            Jp = np.empty((len(qf), P.shape[1] * 3, self.J))
            qh, eps = qf.copy(), self.cfg.fd_step
            for j in range(self.J):
                qh[:, j] += eps
                Jp[:, :, j] = ((self.kin(qh, False)[0] - P) / eps).reshape(len(qf), -1)
                qh[:, j] = qf[:, j]
        return P, Jp

    def constraints(self, x, C, h):
        J = self.J
        v = self.dcoef[:, None] * np.diff(C[:, :J], axis=0) / self.qd_lim
        g = self.rows.groups(h)
        return [*g, np.stack([v - 1, -v - 1]), np.stack([x - self.hi_x, self.lo_x - x])]

    def full_multipliers(self, lam: tuple) -> tuple:
        """alm._alm's hook for rows added between rounds (alm's self-collision rows): none here."""
        return lam

    def evaluate(self, x, lam, rho, need_grad: bool):
        C = self.coefs(x)
        f, J = self.frames, self.J
        qf = bspline.evaluate(f, C)
        rq = qf[:, :J] - self.p.q_ref
        rz = qf[:, J + 2] - self.z_ref
        P, Jp = self.keypoints(np.ascontiguousarray(qf[:, :J]), need_grad)
        rp = (P - self.p.keypoints_ref).reshape(len(qf), -1)
        zr = [bspline.evaluate(self.reg, C, nu) for nu in (0, 2)]
        zs, legs, Q, V, A, tau, h = self.state(C)
        g = self.constraints(x, C, h)
        if not need_grad and legs.foot_error.max() > MAX_FOOT_ERROR:
            # a trial step that takes the pelvis where the legs cannot keep the feet in place: its
            # torques and ZMP describe no standing robot; reject it (LM damps and tries shorter)
            self.stats["unreachable_trials"] = self.stats.get("unreachable_trials", 0) + 1
            return np.inf, np.inf, g
        phi = [np.maximum(0.0, gi + li / rho) for gi, li in zip(g, lam, strict=True)]
        L = self.w_track * np.sum(rq**2) + self.w_kp * np.sum(rp**2) + self.w_z * np.sum(rz**2)
        reg = self.w_acc * np.sum(zr[1][:, :J] ** 2) + self.w_pacc * np.sum(zr[1][:, J:] ** 2)
        reg += self.w_p * np.sum(zr[0][:, J:] ** 2)
        merit = L + reg + 0.5 * rho * sum(np.sum(p**2) for p in phi)
        if not need_grad:
            return merit, L, g
        grad, ab = self._objective_grad(C, rq, rz, rp, Jp, zr)
        self._constraint_terms(grad, ab, g, lam, rho, phi, (zs, legs, Q, V, A, tau))
        grad_free = grad[bspline.N_FIXED : -bspline.N_FIXED].reshape(-1) + rho * (phi[-1][0] - phi[-1][1])
        ab_free = self.band.free(ab)
        d = self.cfg.near_active
        ab_free[0] += rho * ((g[-1][0] + lam[-1][0] / rho > -d) | (g[-1][1] + lam[-1][1] / rho > -d))
        return merit, L, g, grad_free, ab_free

    def _objective_grad(self, C, rq, rz, rp, Jp, zr):
        f, J = self.frames, self.J
        res = np.zeros((len(rq), self.nJ))
        res[:, :J] = 2 * self.w_track * rq + np.einsum("nij,ni->nj", Jp, 2 * self.w_kp * rp)
        res[:, J + 2] = 2 * self.w_z * rz
        grad = f.matrices[0].T @ res
        acc = zr[1].copy()
        acc[:, :J] *= 2 * self.w_acc
        acc[:, J:] *= 2 * self.w_pacc
        grad += self.reg.matrices[2].T @ acc
        pos = np.zeros_like(zr[0])
        pos[:, J:] = 2 * self.w_p * zr[0][:, J:]
        grad += self.reg.matrices[0].T @ pos
        ab = self.ab_const.copy()
        jtj = np.zeros((len(rq), self.nJ, self.nJ))
        jtj[:, :J, :J] = np.matmul(Jp.transpose(0, 2, 1), Jp) * (2 * self.w_kp)
        self.band.add_kron(ab, f.span, f.b, jtj, self.kron_w)
        return grad, ab

    def _constraint_terms(self, grad, ab, g, lam, rho, phi, st):
        zs, legs, Q, V, A, tau = st
        c, J, nJ = self.cons, self.J, self.nJ
        ns = len(self.rows.sizes)
        near = self.rows.near(g[:ns], lam[:ns], rho, self.cfg.near_active)  # [n, n_rows]
        samples = np.flatnonzero(near.any(axis=1))
        if len(samples):
            L = self.rows.L
            D = self.h_derivatives(samples, Q, V, A, tau, legs, zs, split=near[samples][:, -L:].any(axis=1))
            wh = self.rows.h_gradient([p[:, samples] for p in phi[:ns]], rho)  # [n, nh]
            sub = [mat[samples] for mat in c.matrices]
            for nu in range(3):
                grad += sub[nu].T @ np.einsum("nhj,nh->nj", D[nu], wh)
            # Gauss-Newton rows of the near-active (sample, row) pairs, x sqrt(rho)
            R = self.rows.R
            si, ri = np.nonzero(near[samples])
            G = sum(
                np.einsum("nh,nhj->nj", R[ri], D[nu][si])[:, None, :] * bas[samples][si][:, :, None]
                for nu, bas in enumerate((c.b, c.bd, c.bdd))
            ).reshape(len(si), -1) * np.sqrt(rho)
            iv, blk = bspline.grouped_products_compact(c.span[samples][si], G, G)
            self.band.add(ab, blk, "rasb", iv)
        # upper-body speeds: the derivative spline's control polygon (exact bound, as alm)
        ph_v = phi[ns]
        w_v = rho * (ph_v[0] - ph_v[1]) / self.qd_lim
        dv = self.dcoef[:, None] * w_v
        grad[1:, :J] += dv
        grad[:-1, :J] -= dv
        act = (g[ns][0] + lam[ns][0] / rho > -self.cfg.near_active) | (
            g[ns][1] + lam[ns][1] / rho > -self.cfg.near_active
        )
        hv = np.zeros((self.nc - 1, nJ))
        hv[:, :J] = (act * (rho / self.qd_lim**2)) * self.dcoef[:, None] ** 2
        ab[0, nJ:] += hv.reshape(-1)
        ab[0, :-nJ] += hv.reshape(-1)
        ab[nJ, :-nJ] -= hv.reshape(-1)


def _skew(v: np.ndarray) -> np.ndarray:
    """[n, 3, 3] cross-product matrices of v [n, 3]."""
    S = np.zeros((len(v), 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return S


def _subset(legs, S: np.ndarray):
    """The LegState of the samples S (the fields the split and the drift use)."""
    Jb, Jl = legs.foot_jacobians
    return legs._replace(
        q=legs.q[S],
        qd=legs.qd[S],
        qdd=legs.qdd[S],
        K=legs.K[S],
        foot_error=legs.foot_error[S],
        foot_jacobians=(Jb[:, S], Jl[:, S]),
        feet=tuple(fk._replace(**{k: getattr(fk, k)[S] for k in fk._fields}) for fk in legs.feet),
    )


def _certify(robot, motion: Motion, pelvis: BSpline, cfg: Config) -> tuple[dict, Any]:
    chk, samples = check_whole_body(robot, motion, pelvis, cfg.check_rate_hz)
    res = {"checker": "bench.wholebodycheck.check_whole_body", **chk.as_dict()}
    res["passed"] = bool(
        chk.max_torque_ratio <= CERTIFY_TOL
        and chk.max_velocity_ratio <= CERTIFY_TOL
        and chk.max_position_violation_rad <= CERTIFY_Q_TOL
        and chk.zmp_min_margin_m >= cfg.zmp_check_margin_m
        and chk.min_normal_share > 0.0
        and chk.foot_error_max <= MAX_FOOT_ERROR
    )
    return res, samples


def _violating_times(samples, robot, cfg: Config) -> np.ndarray:
    """Local worst samples of every check the 1 kHz pass failed that the solver has rows for: ZMP
    margin under the certified one, a torque (legs included) or a leg speed over its limit."""
    lim = robot.full_limits
    bad = [cfg.zmp_check_margin_m - samples.zmp_margin_m]
    bad += list((np.abs(samples.tau) / lim.tau_max - 1.0).T)
    bad += list((np.abs(samples.qd) / lim.qd_max - 1.0).T)
    out = []
    for r in bad:
        if not (r > 0).any():
            continue
        peak = np.zeros(len(r), bool)
        peak[1:-1] = (r[1:-1] >= r[:-2]) & (r[1:-1] >= r[2:])
        peak[[0, -1]] = True
        out.append(samples.times[(r > 0) & peak])
    return np.unique(np.concatenate(out)) if out else np.array([])


def _setup(problem: Problem, robot, cfg: Config, q_clip, frame_times, lead_out):
    t_end = float(frame_times[-1] + lead_out)
    knots, cons_times, lo, hi = alm.grids_and_bounds(problem, cfg, frame_times, lead_out)
    solver = _Solver(problem, robot, cfg, knots, frame_times, cons_times, lo, hi)
    need = max(cfg.rest_margin_m, cfg.zmp_margin_m)
    solver.set_rest(
        *(balanced_rest(solver.body, q, need, solver.pelvis_box).offset for q in (problem.q_start, problem.q_end))
    )
    # initial guess: the quadratic part of the objective's minimum (q_c clipped, the pelvis at the
    # human's height), with alm's ridge; the ALM then moves the pelvis where balance needs it
    J, nfix = problem.n_joints, bspline.N_FIXED * solver.nJ
    c0 = np.zeros((solver.nc, solver.nJ))
    c0[: bspline.N_FIXED], c0[-bspline.N_FIXED :] = solver.start, solver.end
    fm, rm = solver.frames.matrices[0], solver.reg.matrices[2]
    target = np.zeros((problem.n_frames, solver.nJ))
    target[:, :J] = np.clip(q_clip, solver.lo_x[:J], solver.hi_x[:J])
    target[:, J + 2] = solver.z_ref
    wt = np.r_[np.full(J, 2 * solver.w_track), 0.0, 0.0, 2 * solver.w_z]
    wa = np.r_[np.full(J, 2 * solver.w_acc), np.full(3, 2 * solver.w_pacc)]
    rhs = fm.T @ (wt * (target - fm @ c0)) - rm.T @ (wa * (rm @ c0))
    ab0 = solver.band.free(solver.ab_const)
    ab0[0] += 1e-10
    x = cho_solve_banded((cholesky_banded(ab0, lower=True), True), rhs.reshape(-1)[nfix:-nfix])
    return solver, np.clip(x, solver.lo_x, solver.hi_x), knots, t_end


def _time_axis(problem: Problem, cfg: Config):
    """Algorithm 1 (as alm) on q_c clipped to the bounds, the lead-in and lead-out."""
    lim = problem.limits
    q_clip = np.clip(problem.q_ref, lim.q_min, lim.q_max)
    rt = retime(q_clip, problem.fps, lim.qd_max, cfg.retime_safety)
    if cfg.lead_s is None:
        lead_in = alm.lead_time(problem.q_start, q_clip[0], lim.qd_max, cfg.lead_min_s)
        lead_out = alm.lead_time(q_clip[-1], problem.q_end, lim.qd_max, cfg.lead_min_s)
    else:
        lead_in = lead_out = float(cfg.lead_s)
    return q_clip, rt, lead_in + cfg.time_scale * rt.times, lead_in, lead_out


def _solve(problem: Problem, cfg: Config) -> MethodResult:
    t0 = time.perf_counter()
    robot = load_robot(problem.robot)
    if tuple(problem.joint_names) != tuple(robot.upper_joint_names):
        raise BadInput(f"alm_zmp: the problem's joints are not {robot.name}'s upper body")
    log: dict = {"gradient": cfg.gradient}
    _check_config(cfg)
    q_clip, rt, frame_times, lead_in, lead_out = _time_axis(problem, cfg)
    solver, x, knots, t_end = _setup(problem, robot, cfg, q_clip, frame_times, lead_out)
    J = problem.n_joints
    why = _rest_infeasible(problem, robot, cfg, (solver.start[J:], solver.end[J:]))
    log["rest_pelvis_offsets_m"] = {"start": solver.start[J:].tolist(), "end": solver.end[J:].tolist()}
    if why:  # the motion returned: the initial guess, unoptimised
        return MethodResult(
            "infeasible", _plan(problem, solver, x, knots, frame_times)[0], 0, time.perf_counter() - t0, why, log
        )
    if solver.kin is None:
        raise BadInput("alm_zmp: the upper body must be made of revolute X/Y/Z joints")
    ns = len(solver.rows.sizes)

    def zeros_lam():
        return [np.zeros_like(gi) for gi in solver.evaluate(x, [0] * (ns + 2), cfg.sigma0, False)[2]]

    lam, rho = zeros_lam(), cfg.sigma0
    outer_log, refinements, inner_total = [], [], 0
    for ref in range(cfg.max_refinements + 1):
        out = alm._alm(solver, x, lam, rho, cfg, outer_log, ref)
        x, lam, rho = out.x, list(out.lam), out.rho
        inner_total += out.inner
        x = np.clip(
            x,
            np.tile(np.r_[problem.limits.q_min, -np.inf, -np.inf, -np.inf], len(x) // solver.nJ),
            np.tile(np.r_[problem.limits.q_max, np.inf, np.inf, np.inf], len(x) // solver.nJ),
        )
        motion, pelvis = _plan(problem, solver, x, knots, frame_times)
        cert, samples = _certify(robot, motion, pelvis, cfg)
        new_times = _violating_times(samples, robot, cfg) if (out.converged and not cert["passed"]) else np.array([])
        new_times = alm._densified(new_times, knots, t_end)
        refinements.append(
            {
                "constraint_samples": len(solver.cons.times),
                "converged": out.converged,
                "zmp_min_margin_m": cert["zmp_min_margin_m"],
                "max_torque_ratio": cert["max_torque_ratio"],
                "violating_peaks": len(new_times),
            }
        )
        if cert["passed"] or not out.converged or len(new_times) == 0 or ref == cfg.max_refinements:
            break
        old = solver.cons.times
        merged = np.concatenate([old, new_times])
        order = np.argsort(merged, kind="stable")
        solver.set_constraint_times(merged)
        rho = max(cfg.sigma0, rho / cfg.refine_sigma_drop)
        lam = [alm._extend(li, order, len(old)) for li in lam[:ns]] + lam[ns:]
    log.update(_log(problem, rt, frame_times, lead_in, lead_out, solver, outer_log, refinements, cert, t0))
    motion = _with_legs(motion, pelvis, robot, solver, cert)
    if not cert["passed"]:
        why = _static_leg_limit(robot, solver.body, motion, pelvis, cert)
        if why:
            return MethodResult("infeasible", motion, inner_total, time.perf_counter() - t0, why, log)
    return _status(cfg, motion, cert, inner_total, t0, log, len(outer_log))


def _static_leg_limit(robot, body: StandingBody, motion: Motion, pelvis, cert: dict) -> str:
    """Why no timing can help, or "": the plan's pose at its worst torque, held still, already
    needs more than a leg joint's torque limit (e.g. a hip holding a torso bent far forward)."""
    j = cert["worst_torque_joint"]
    if j not in robot.leg_joint_names or cert["max_torque_ratio"] <= CERTIFY_TOL:
        return ""
    t = np.array([cert["worst_torque_time_s"]])
    q = motion.sample(t).q
    p = sample_pelvis(pelvis, t)[0]
    zero = np.zeros_like(p)
    legs = body.legs(p, zero, zero)
    Q, V, A = body.states((q, 0 * q, 0 * q), (p, zero, zero), legs)
    tau, _ = body.inverse_dynamics(Q, V, A)
    k = robot.leg_joint_names.index(j)
    ratio = float(abs(body.leg_torques(tau, legs)[0, k]) / robot.full_limits.tau_max[robot.joint_names.index(j)])
    if ratio <= CERTIFY_TOL:
        return ""
    return (
        f"holding the pose at t = {t[0]:.2f} s needs {ratio:.2f} x the static torque limit of {j} "
        "(no timing lowers a static torque)"
    )


def _check_config(cfg: Config) -> None:
    alm._check_config(cfg)
    bad = [
        (cfg.zmp_margin_m >= cfg.zmp_check_margin_m >= 0, "need zmp_margin_m >= zmp_check_margin_m >= 0"),
        (0 < cfg.min_normal_share < 1, "min_normal_share must be in (0, 1)"),
        (cfg.zmp_scale_m > 0 and cfg.pelvis_box_m > 0 and cfg.pelvis_rise_m >= 0, "scales and boxes must be > 0"),
        (min(cfg.pelvis_z_weight, cfg.pelvis_weight, cfg.pelvis_accel_weight) >= 0, "weights must be >= 0"),
    ]
    for ok, msg in bad:
        if not ok:
            raise BadInput(f"alm_zmp: {msg}")


def _rest_infeasible(problem: Problem, robot, cfg: Config, offsets) -> str:
    """Why no plan can start or end at rest, or "": a rest posture outside the bounds, one that
    needs more static torque than a joint has, or whose ZMP (the pelvis at its rest offset,
    `offsets` (start, end) [3], bench.wholebody.balanced_rest) is not `zmp_margin_m` inside the
    soles."""
    lim, names = problem.limits, problem.joint_names
    body = StandingBody(robot)
    edges = shrunk_edges(body.hull, cfg.zmp_margin_m)
    for label, q, off in (("start", problem.q_start, offsets[0]), ("end", problem.q_end, offsets[1])):
        out = np.flatnonzero((q < lim.q_min - CERTIFY_Q_TOL) | (q > lim.q_max + CERTIFY_Q_TOL))
        if len(out):
            return f"the {label} rest posture is outside the bounds of {names[out[0]]}"
        static = alm._static_over(problem, q[None])[0]
        if static.max() > 1.0:
            j = int(np.argmax(static))
            return f"holding the {label} rest posture needs {static[j]:.2f} x the torque limit of {names[j]}"
        zero, p = np.zeros((1, 3)), np.asarray(off, float)[None]
        legs = body.legs(p, zero, zero)
        Q, V, A = body.states((q[None], 0 * q[None], 0 * q[None]), (p, zero, zero), legs)
        _, wrench = body.inverse_dynamics(Q, V, A)
        inside = -float(edges.values(wrench).max() / wrench[0, 2])
        if inside < 0:
            need = cfg.zmp_margin_m * 1000
            return (
                f"the {label} rest posture's ZMP is {-inside * 1000:.1f} mm short of {need:.0f} mm inside the soles "
                f"with the pelvis moved by ({off[0] * 1000:+.0f}, {off[1] * 1000:+.0f}) mm (pelvis_box_m)"
            )
    return ""


def _plan(problem: Problem, solver: _Solver, x, knots, frame_times) -> tuple[Motion, BSpline]:
    C = solver.coefs(x)
    J = problem.n_joints
    motion = Motion(
        joint_names=tuple(problem.joint_names),
        spline=bspline.spline(knots, C[:, :J]),
        interpolation="quartic B-spline, uniform knots (ALM with the pelvis and the ZMP, alm_zmp)",
        frame_times=frame_times,
        robot=problem.robot,
        method="alm_zmp",
        clip=problem.clip,
    )
    return motion, bspline.spline(knots, C[:, J:])


def _with_legs(motion: Motion, pelvis: BSpline, robot, solver: _Solver, cert: dict) -> Motion:
    """The motion with the file's whole-body arrays (see the module docstring) at its frame times."""
    t = np.asarray(motion.frame_times, float)
    body = solver.body
    pel = sample_pelvis(pelvis, t)
    legs = body.legs(*pel)
    lm = LegMotion(*pel, legs.q, legs.qd, legs.qdd)
    s = motion.sample(t)
    Q, V, A = body.states((s.q, s.qd, s.qdd), pel, legs)
    tau, _ = body.inverse_dynamics(Q, V, A)
    quat = pin.Quaternion(body.R).coeffs()  # xyzw
    extras = {
        "leg_joint_names": np.array(robot.leg_joint_names, dtype=np.str_),
        "legs_q": lm.q,
        "legs_qd": lm.qd,
        "legs_qdd": lm.qdd,
        "legs_tau": body.leg_torques(tau, legs),
        "pelvis_offset": lm.offset,
        "pelvis_offset_d": lm.offset_d,
        "pelvis_offset_dd": lm.offset_dd,
        "pelvis_pos": body.base0[None, :] + lm.offset,
        "pelvis_quat_wxyz": np.tile(np.r_[quat[3], quat[:3]], (len(t), 1)),
        "pelvis_spline_knots": pelvis.t,
        "pelvis_spline_coefs": pelvis.c,
    }
    meta = {
        "solver": "alm_zmp",
        "whole_body_check": cert,
        "time_stretch": motion.duration_s / max(solver.p.duration_s, 1e-9),
    }
    return dataclasses.replace(motion, extras=extras, meta=meta)


def _log(problem, rt, frame_times, lead_in, lead_out, solver, outer_log, refinements, cert, t0) -> dict:
    return {
        "frame_times": frame_times.tolist(),
        "algorithm1_stretch": rt.time_stretch,
        "lead_in_s": lead_in,
        "lead_out_s": lead_out,
        "knots": len(solver.knots),
        "free_coefficients": int((solver.nc - 2 * bspline.N_FIXED) * solver.nJ),
        "constraint_samples": len(solver.cons.times),
        "outer": outer_log,
        "refinements": refinements,
        "certification": cert,
        "pinocchio_calls": dict(solver.stats),
        "timings_s": {"total": time.perf_counter() - t0},
    }


def _status(cfg: Config, motion, cert, iterations, t0, log, n_outer) -> MethodResult:
    """`ok` when certified; otherwise `not_converged`, naming each check that failed."""
    elapsed = time.perf_counter() - t0
    if cert["passed"]:
        return MethodResult("ok", motion, iterations, elapsed, "", log)
    why = []
    if cert["zmp_min_margin_m"] < cfg.zmp_check_margin_m:
        why.append(f"ZMP margin {cert['zmp_min_margin_m'] * 1000:.1f} mm at t = {cert['zmp_worst_time_s']:.2f} s")
    if cert["max_torque_ratio"] > CERTIFY_TOL:
        why.append(f"torque of {cert['worst_torque_joint']} x{cert['max_torque_ratio']:.3f}")
    if cert["max_velocity_ratio"] > CERTIFY_TOL:
        why.append(f"velocity of {cert['worst_velocity_joint']} x{cert['max_velocity_ratio']:.3f}")
    if cert["max_position_violation_rad"] > CERTIFY_Q_TOL:
        why.append(f"position of {cert['worst_position_joint']} {cert['max_position_violation_rad']:.2g} rad out")
    if cert["min_normal_share"] <= 0.0:
        why.append("the floor would have to pull")
    if cert["foot_error_max"] > MAX_FOOT_ERROR:
        why.append(f"legs cannot keep the feet in place (error {cert['foot_error_max']:.2g})")
    msg = "not certified: " + ", ".join(why or ["see the log"]) + f" after {n_outer} ALM iterations"
    return MethodResult("not_converged", motion, iterations, elapsed, msg, log)


def retarget(problem: Problem, config: Config) -> MethodResult:
    """Solve, one BLAS thread (as alm); a solve whose torque or ZMP is not met on the Algorithm-1
    time axis is retried slower (time axis x slowdown_factor): inertial torques and the ZMP's
    dynamic part fall with the square of the stretch."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional (as alm): without it BLAS keeps its own thread count
        return _retarget(problem, config)
    with threadpool_limits(limits=1, user_api="blas"):
        return _retarget(problem, config)


def _retarget(problem: Problem, config: Config) -> MethodResult:
    result = _solve(problem, config)
    tries = [dict(time_scale=config.time_scale, status=result.status, iterations=result.iterations)]
    cfg, t_total = config, result.solve_time_s
    for _ in range(config.slowdown_retries):
        if result.status != "not_converged":
            break
        cfg = dataclasses.replace(cfg, time_scale=cfg.time_scale * cfg.slowdown_factor)
        result = _solve(problem, cfg)
        t_total += result.solve_time_s
        tries.append(dict(time_scale=cfg.time_scale, status=result.status, iterations=result.iterations))
    result.log["slowdown_tries"] = tries
    return result._replace(solve_time_s=t_total, iterations=sum(t["iterations"] for t in tries))


class _AlmZmp:
    name = "alm_zmp"
    description = "alm with the legs, the pelvis and the whole-body ZMP inside the problem (1 kHz whole-body check)"
    tags = ("optimisation", "torque-limits", "velocity-limits", "retiming", "zmp", "whole-body")
    Config = Config

    def retarget(self, problem: Problem, config: Config) -> MethodResult:
        return retarget(problem, config)


METHOD = _AlmZmp()
