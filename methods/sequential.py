"""Sequential physical constraints (Ruchanurucks et al., ICRA 2006; the seed paper's ref. [5]).

The limits are imposed one after another, each stage staying as close as it can to the stage before:
1. kinematic: eq. (1) per frame under position limits (bench/ik.py's FrameSolver, warm started,
   first/last frame = q_start/q_end), the frames joined by bench.ik.box_spline: the curve the
   kinematic baseline plays;
2. velocity: min sum_n ||q(t_n) - q1(t_n)||^2 + w ||qdd(t_n) - qdd1(t_n)||^2  s.t. |qd(t)| <= qd+,
   one convex QP per joint (the constraint is separable), the clip's own time axis kept;
3. torque: the same objective against stage 2, s.t. |tau(q, qd, qdd)| <= tau+ (pinocchio RNEA):
   a sequential QP on the RNEA derivatives, elastic (l1 slacks), Levenberg-Marquardt damped.
A stage imposes only its own limit (and rest, q = q_start / q_end with qd = qdd = 0, at the ends as
eq. (3) asks): what a later stage breaks again of an earlier limit is the finding the seed paper
reports against this approach. `keep_position_limits=true` makes stages 2 and 3 keep
q- <= q <= q+ too (off by default: the sequential paradigm hands each limit to one stage).
`order="torque,velocity"` swaps stages 2 and 3.

All stages work on one curve: the cubic B-spline with a knot at every frame that stage 1 builds.
The output motion is that very spline, so the 1 kHz plan check samples the curve the stages
constrained. Velocity is constrained exactly (qd is quadratic per piece: its extrema are found and
added as constraint times until none exceeds); torque on the plan check's 1 kHz grid plus every
frame. Each stage imposes (1 - margin) x its limit at its constraint times and is done when the
curve stays within (1 - margin / 2) x the limit everywhere it looks, so the plan check sees <= 1.
The torque stage works on windows of the curve around its violations (torque and the objective are
local in time, so windows that share no coefficient support are independent problems; a long
window is swept in overlapping chunks, `torque_window_s` / `torque_chunk_s`), each with its own
SQP: a QP in the window's coefficients only, torque rows where the ratio is near or over the limit
(and at peaks and knots from `active_fraction`), grown by the points a rejected step pushed over.
By default the torque stage corrects every frame's coefficient; `torque_knot_spacing_s` > 0 puts
the correction on a coarser B-spline (a subset of the frame knots, so the corrected curve stays on
them exactly): a smaller QP, but one that cannot cancel frame-scale spikes (it converges poorly on
the fast clips), so it is off.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import numpy as np
import pinocchio as pin
import scipy.sparse as sp

from bench import bspline
from bench.checkgrid import check_grid
from bench.errors import BadInput
from bench.frameik import solve_frames
from bench.motion import Motion
from bench.problem import Problem
from bench.rnea import rnea_derivatives, torques
from bench.statics import rest_overload
from bench.trajqp import SplineBasis, solve_qp
from methods import MethodResult, config_dict

_DEBUG = bool(os.environ.get("MIMICBENCH_SEQUENTIAL_DEBUG"))


@dataclass(frozen=True)
class Config:
    order: Literal["velocity,torque", "torque,velocity"] = "velocity,torque"
    smooth_weight: float = 1e-6  # s^4: weight of a correction's acceleration against its size
    keep_position_limits: bool = False  # stages 2 and 3 also keep q within its limits
    rest_ends: bool = True  # q = q_start / q_end with qd = qdd = 0 at the ends (eq. 3)
    margin: float = 2e-3  # stages impose (1 - margin) x limit and accept up to (1 - margin / 2) x limit
    check_rate_hz: float = 1000.0  # the torque (and position) grid, as the plan check samples
    torque_knot_spacing_s: float = 0.0  # knots of the torque stage's correction (0: every frame)
    active_fraction: float = 0.7  # torque rows enter the QP from this fraction of the limit (peaks, knots)
    near_fraction: float = 0.99  # ... and every grid point from this fraction
    slack_weight: float = 10.0  # initial price of torque-limit excess (per unit of ratio), x10 as needed
    damping: float = 1e-2  # initial Levenberg-Marquardt damping of the torque SQP (x the Hessian)
    max_iterations: int = 60  # torque SQP iterations per window (accepted steps and rejections)
    torque_window_s: float = 0.25  # torque stage: padding of each window around violations (0: one window)
    max_window_rounds: int = 4  # torque stage: rounds of windows, each with twice the padding
    raise_price_damped: bool = True  # raise the price at a negligible step even while damped (else at low damping only)
    torque_chunk_s: float = 0.5  # torque stage: longer windows are swept in chunks of this (0: never)
    max_refinements: int = 20  # velocity stage: rounds of adding constraint times
    step_tol: float = 1e-5  # rad: the torque SQP has converged when no coefficient moves more,
    objective_tol: float = 1e-3  # or a step would lower the merit by less than this fraction
    tolerance: float = 1e-6  # a stage meets its limit when its ratio <= 1 + tolerance
    ik_max_iterations: int = 10  # stage 1: Gauss-Newton steps per frame (bench.ik)
    ik_tol: float = 1e-6
    ik_damping: float = 1e-6
    sigma: float | None = None  # override the problem's keypoint weight in stage 1


class Measure(NamedTuple):
    """A curve's limit ratios, max over time, per joint [J] (the 1 kHz grid; velocity exact)."""

    velocity_ratio: np.ndarray
    torque_ratio: np.ndarray
    position_violation_rad: np.ndarray


class StageReport(NamedTuple):
    stage: str  # "kinematic", "velocity" or "torque"
    converged: bool
    constraint_met: bool  # the stage's own limit holds on its output
    max_velocity_ratio: float
    max_torque_ratio: float
    max_position_violation_rad: float
    worst_velocity_joint: str
    worst_torque_joint: str
    iterations: int
    time_s: float
    message: str


class Infeasible(Exception):
    """No trajectory can meet a stage's limit (e.g. gravity alone exceeds it at a rest posture)."""


# ---------------------------------------------------------------------------------------------
# Measuring a curve


def check_times(basis: SplineBasis, rate_hz: float) -> np.ndarray:
    """The plan check's grid (bench.plancheck.sample_times) and every breakpoint."""
    return np.unique(np.concatenate([check_grid(basis.t_start, basis.t_end, rate_hz), basis.breakpoints]))


def velocity_extrema(basis: SplineBasis, coefs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per joint, times and values of qd at every breakpoint and at each piece's extremum (qd is
    quadratic on a piece, extremal where the linear qdd crosses zero): two [2P - 1, J] arrays."""
    coefs = np.asarray(coefs, dtype=float).reshape(basis.n_coef, -1)
    spline = basis.spline(coefs)
    bp = basis.breakpoints
    qd_bp, qdd = spline(bp, nu=1), spline(bp, nu=2)
    a, b = qdd[:-1], qdd[1:]
    cross = a * b < 0
    frac = np.divide(a, a - b, out=np.zeros_like(a), where=cross)
    tstar = bp[:-1, None] + frac * np.diff(bp)[:, None]
    qd_star = np.column_stack([basis.spline(coefs[:, j])(tstar[:, j], nu=1) for j in range(coefs.shape[1])])
    qd_star[~cross] = qd_bp[:-1][~cross]
    times = np.concatenate([np.repeat(bp[:, None], coefs.shape[1], axis=1), tstar])
    return times, np.concatenate([qd_bp, qd_star])


def measure(problem: Problem, basis: SplineBasis, coefs: np.ndarray, rate_hz: float = 1000.0) -> Measure:
    lim = problem.limits
    times = check_times(basis, rate_hz)
    spline = basis.spline(coefs)
    q, qd, qdd = spline(times), spline(times, nu=1), spline(times, nu=2)
    _, qd_ext = velocity_extrema(basis, coefs)
    vel = np.max(np.abs(qd_ext), axis=0) / lim.qd_max
    tau = np.abs(torques(problem.model, q, qd, qdd)) / lim.tau_max
    pos = np.max(np.maximum(np.maximum(q - lim.q_max, lim.q_min - q), 0.0), axis=0)
    return Measure(vel, tau.max(axis=0), pos)


def report(
    stage: str,
    problem: Problem,
    basis: SplineBasis,
    coefs: np.ndarray,
    config: Config,
    *,
    converged: bool,
    iterations: int,
    time_s: float,
    message: str = "",
) -> StageReport:
    """The stage's output measured like the plan check measures, and whether its own limit holds."""
    m = measure(problem, basis, coefs, config.check_rate_hz)
    tol = 1.0 + config.tolerance
    pos_ok = float(m.position_violation_rad.max()) <= 1e-6
    met = {
        "kinematic": pos_ok,
        "velocity": float(m.velocity_ratio.max()) <= tol,
        "torque": float(m.torque_ratio.max()) <= tol,
    }[stage]
    if config.keep_position_limits:
        met = met and pos_ok
    names = problem.joint_names
    return StageReport(
        stage=stage,
        converged=bool(converged),
        constraint_met=bool(met),
        max_velocity_ratio=float(m.velocity_ratio.max()),
        max_torque_ratio=float(m.torque_ratio.max()),
        max_position_violation_rad=float(m.position_violation_rad.max()),
        worst_velocity_joint=names[int(np.argmax(m.velocity_ratio))],
        worst_torque_joint=names[int(np.argmax(m.torque_ratio))],
        iterations=int(iterations),
        time_s=float(time_s),
        message=message,
    )


# ---------------------------------------------------------------------------------------------
# Pieces shared by stages 2 and 3


class Target(NamedTuple):
    """What a stage stays close to: the previous stage's values and accelerations at the frames
    (with the basis' design matrices there, B0 and B2, reused by every evaluation)."""

    times: np.ndarray
    q: np.ndarray  # [N, J]
    qdd: np.ndarray  # [N, J]
    weight: float
    B0: sp.csr_matrix
    B2: sp.csr_matrix


def target(basis: SplineBasis, coefs: np.ndarray, times: np.ndarray, weight: float) -> Target:
    B0, B2 = basis.design(times, 0), basis.design(times, 2)
    return Target(times, B0 @ coefs, B2 @ coefs, weight, B0, B2)


def objective(basis: SplineBasis, coefs: np.ndarray, tgt: Target) -> float:
    """sum_n ||q(t_n) - q_prev(t_n)||^2 + w ||qdd(t_n) - qdd_prev(t_n)||^2 over the joints."""
    r0 = tgt.B0 @ coefs - tgt.q
    r2 = tgt.B2 @ coefs - tgt.qdd
    return float(np.sum(r0**2) + tgt.weight * np.sum(r2**2))


def _quadratic(space: SplineBasis, basis: SplineBasis, coefs: np.ndarray, tgt: Target):
    """The objective at coefs + (a curve of `space` with coefficients x), per joint:
    1/2 x'Hx + g[:, j]'x + const (H shared by the joints)."""
    if space is basis:
        B0, B2 = tgt.B0, tgt.B2
    else:
        B0, B2 = space.design(tgt.times, 0), space.design(tgt.times, 2)
    r0 = tgt.B0 @ coefs - tgt.q
    r2 = tgt.B2 @ coefs - tgt.qdd
    H = sp.csc_matrix(2.0 * (B0.T @ B0 + tgt.weight * (B2.T @ B2)))
    g = 2.0 * (B0.T @ r0 + tgt.weight * (B2.T @ r2))
    return H, np.asarray(g)


def _ends(space: SplineBasis, basis: SplineBasis, coefs: np.ndarray, problem: Problem):
    """Rest at both ends for coefs + x: E x = e[:, j] (q, qd, qdd at t_start, then at t_end)."""
    ts = [basis.t_start, basis.t_end]
    E = sp.vstack([space.design([t], nu) for t in ts for nu in range(3)], format="csr")
    Eb = sp.vstack([basis.design([t], nu) for t in ts for nu in range(3)], format="csr")
    zeros = np.zeros(problem.n_joints)
    e = np.stack([problem.q_start, zeros, zeros, problem.q_end, zeros, zeros])
    return E, e - Eb @ coefs


# ---------------------------------------------------------------------------------------------
# Stage: velocity limits


def limit_velocity(
    problem: Problem, basis: SplineBasis, prev: np.ndarray, config: Config
) -> tuple[np.ndarray, StageReport]:
    """Closest curve to `prev` [n_coef, J] with |qd| <= (1 - margin) qd+ everywhere: one QP per
    joint on the whole coefficient vector; constraint times are the breakpoints and every piece's
    velocity extremum, refined until no extremum exceeds the bound."""
    start = time.perf_counter()
    lim = problem.limits
    tgt = target(basis, prev, problem.times, config.smooth_weight)
    zero = np.zeros_like(prev)
    H, g = _quadratic(basis, basis, zero, tgt)
    E, e = _ends(basis, basis, zero, problem)
    bound = (1.0 - config.margin) * lim.qd_max  # what the QP imposes at its constraint times
    accept = (1.0 - 0.5 * config.margin) * lim.qd_max  # what an extremum between them may reach
    ext_times, _ = velocity_extrema(basis, prev)
    bp = basis.breakpoints
    base_pts = np.concatenate([bp, 0.5 * (bp[1:] + bp[:-1])])
    grid = check_times(basis, config.check_rate_hz)
    out = np.array(prev, dtype=float)
    iterations, rounds, converged, message = 0, 0, True, ""
    for j, name in enumerate(problem.joint_names):
        pts = np.unique(np.concatenate([base_pts, ext_times[:, j]]))
        pos_pts = np.unique(np.concatenate([problem.times, basis.breakpoints]))
        for r in range(config.max_refinements + 1):
            rounds = max(rounds, r + 1)
            rows = [basis.design(pts, 1)]
            lo, hi = [np.full(len(pts), -bound[j])], [np.full(len(pts), bound[j])]
            if config.keep_position_limits:
                rows.append(basis.design(pos_pts, 0))
                lo.append(np.full(len(pos_pts), lim.q_min[j]))
                hi.append(np.full(len(pos_pts), lim.q_max[j]))
            sol = solve_qp(
                H,
                g[:, j],
                A_eq=E if config.rest_ends else None,
                b_eq=e[:, j] if config.rest_ends else None,
                A_in=sp.vstack(rows),
                lo=np.concatenate(lo),
                hi=np.concatenate(hi),
            )
            iterations += sol.iterations
            if sol.status == "infeasible":
                raise Infeasible(f"{name}: no curve between the rest postures keeps |qd| <= {lim.qd_max[j]:g} rad/s")
            if sol.status not in ("solved", "almost_solved"):
                converged, message = False, f"{name}: velocity QP {sol.status}"
                break
            out[:, j] = sol.x
            t_ext, qd_ext = velocity_extrema(basis, out[:, j])
            new_pts = t_ext[np.abs(qd_ext[:, 0]) > accept[j], 0]
            new_pos = np.zeros(0)
            if config.keep_position_limits:
                qg = basis.spline(out[:, j])(grid)
                new_pos = grid[(qg > lim.q_max[j] + 1e-9) | (qg < lim.q_min[j] - 1e-9)]
            if len(new_pts) == 0 and len(new_pos) == 0:
                break
            pts = np.unique(np.concatenate([pts, new_pts]))
            pos_pts = np.unique(np.concatenate([pos_pts, new_pos]))
        else:
            converged, message = False, f"{name}: limits still exceeded after {config.max_refinements} refinements"
    rep = report(
        "velocity",
        problem,
        basis,
        out,
        config,
        converged=converged,
        iterations=iterations,
        time_s=time.perf_counter() - start,
        message=message or f"{problem.n_joints} joint QPs, at most {rounds} constraint-time round(s)",
    )
    return out, rep


# ---------------------------------------------------------------------------------------------
# Stage: torque limits


class Linear(NamedTuple):
    """tau_j / tau+_j at the rows (time, joint j) and its Jacobian in the correction's coefficients
    (joint-major columns: x[k * n + i] is coefficient i of joint k)."""

    ratio: np.ndarray  # [R]
    G: sp.csr_matrix  # [R, n * J]


def _local_basis(space: SplineBasis, times: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """First coefficient of each time's support and the [T, k+1] basis values for nu = 0, 1, 2."""
    k = space.degree
    first = bspline.spans(space.knots, times, k)
    return first, [bspline.local_values(space.design(times, nu), first, k) for nu in range(3)]


def linearise(
    model: pin.Model,
    basis: SplineBasis,
    coefs: np.ndarray,
    space: SplineBasis,
    times: np.ndarray,
    joints: np.ndarray,
    tau_max: np.ndarray,
    window: tuple[int, int] | None = None,
) -> Linear:
    """tau/tau+ of the curve `coefs` at rows (times[r], joints[r]), and its derivative wrt a
    correction on `space`: dtau/dq B + dtau/dqd B' + M B'' (pinocchio's RNEA derivatives).
    With `window` = (a, b) the correction is on coefficients a..b-1 only (columns joint-major
    over those: x[k * (b - a) + i - a])."""
    J = coefs.shape[1]
    k = space.degree
    a, b = (0, space.n_coef) if window is None else window
    n = b - a
    if len(times) == 0:
        return Linear(np.zeros(0), sp.csr_matrix((0, n * J)))
    uniq, inv = np.unique(times, return_inverse=True)
    spline = basis.spline(coefs)
    q, qd, qdd = spline(uniq), spline(uniq, nu=1), spline(uniq, nu=2)
    first, (b0, b1, b2) = _local_basis(space, uniq)
    tau, dq, dv, da = rnea_derivatives(model, q, qd, qdd)
    m, j = inv, np.asarray(joints)
    scale = 1.0 / tau_max[j]
    vals = (
        dq[m, j][:, :, None] * b0[m][:, None, :]
        + dv[m, j][:, :, None] * b1[m][:, None, :]
        + da[m, j][:, :, None] * b2[m][:, None, :]
    ) * scale[:, None, None]
    local = first[m][:, None, None] + np.arange(k + 1)[None, None, :] - a
    cols = np.arange(J)[None, :, None] * n + local
    rows = np.repeat(np.arange(len(times)), J * (k + 1))
    inside = np.broadcast_to((local >= 0) & (local < n), vals.shape).ravel()
    keep = (vals.ravel() != 0.0) & inside  # joints on other branches do not move tau_j
    G = sp.csr_matrix((vals.ravel()[keep], (rows[keep], cols.ravel()[keep])), shape=(len(times), n * J))
    return Linear(tau[m, j] * scale, G)


class _TorqueQP(NamedTuple):
    """One torque-stage QP in [x, s, y]: the rows modelled as y = const + G x (G enters once, as
    equalities: half the nonzeros of imposing G x twice), elastic within +-bound (slacks s >= 0)."""

    P: sp.spmatrix
    c: np.ndarray
    A_eq: sp.spmatrix  # [G 0 -I; ends]
    b_eq: np.ndarray
    A_in: sp.spmatrix  # [0 -I I; 0 I I; 0 I 0; position rows]
    R: int
    bound: float
    fixed_lo: list[np.ndarray]
    fixed_hi: list[np.ndarray]

    @classmethod
    def build(cls, H, g, G, ends, ends_rhs, pos_rows, fixed_lo, fixed_hi, price, bound) -> _TorqueQP:
        R, nx = G.shape
        Z = sp.csr_matrix
        I_R = sp.identity(R, format="csr")
        P = sp.block_diag([H, Z((2 * R, 2 * R))], format="csc")
        c = np.concatenate([g, np.full(R, price), np.zeros(R)])
        eq, rhs = [sp.hstack([G, Z((R, R)), -I_R])], [np.zeros(R)]
        if ends is not None:
            eq.append(sp.hstack([ends, Z((ends.shape[0], 2 * R))]))
            rhs.append(ends_rhs)
        A_in = [
            sp.hstack([Z((R, nx)), -I_R, I_R]),
            sp.hstack([Z((R, nx)), I_R, I_R]),
            sp.hstack([Z((R, nx)), I_R, Z((R, R))]),
        ]
        if pos_rows is not None:
            A_in.append(sp.hstack([pos_rows, Z((pos_rows.shape[0], 2 * R))]))
        return cls(
            P,
            c,
            sp.vstack(eq, format="csr"),
            np.concatenate(rhs),
            sp.vstack(A_in, format="csr"),
            R,
            bound,
            fixed_lo,
            fixed_hi,
        )

    def solve(self, const: np.ndarray):
        R, inf = self.R, np.inf
        lo = np.concatenate([np.full(R, -inf), -self.bound - const, np.zeros(R), *self.fixed_lo])
        hi = np.concatenate([self.bound - const, np.full(R, inf), np.full(R, inf), *self.fixed_hi])
        return solve_qp(self.P, self.c, A_eq=self.A_eq, b_eq=self.b_eq, A_in=self.A_in, lo=lo, hi=hi)


def _excess(ratio: np.ndarray, bound: float) -> float:
    return float(np.sum(np.maximum(np.abs(ratio) - bound, 0.0)))


def gravity_certificate(problem: Problem) -> None:
    """Raise Infeasible when gravity alone exceeds a torque limit at a rest posture every
    trajectory must hold (q_start / q_end with qd = qdd = 0; bench.statics, as alm tests it)."""
    over = rest_overload(problem)
    if over is not None:
        j, lim = over.joint, problem.limits
        raise Infeasible(
            f"{problem.joint_names[j]}: gravity alone needs {over.torque_nm:.3g} N·m > {lim.tau_max[j]:g} N·m "
            f"at the rest posture {over.posture}, which every trajectory must hold"
        )


class _Context(NamedTuple):
    """What every torque window shares."""

    problem: Problem
    basis: SplineBasis
    space: SplineBasis  # the correction's basis (basis itself, or a coarser one)
    tgt: Target
    grid: np.ndarray  # the check grid (1 kHz + every breakpoint)
    at_bp: np.ndarray  # [len(grid)] grid point is a breakpoint
    pos_times: np.ndarray  # where keep_position_limits imposes q- <= q <= q+
    bound: float  # what the QP imposes at its rows
    feasible: float  # what the curve may reach anywhere when done
    config: Config


class WindowResult(NamedTuple):
    converged: bool
    iterations: int
    rows: int  # most torque rows in one QP
    qp_time_s: float
    peak: float  # max tau/tau+ over the window's grid at the end
    message: str


def torque_windows(space: SplineBasis, times: np.ndarray, pad: int) -> list[tuple[int, int]]:
    """Coefficient ranges [a, b) of `space` around the `times` that exceed the limit: each time's
    own k + 1 coefficients plus `pad` either side, merged while fewer than k + 1 coefficients
    separate two ranges, so that no frame residual and no torque sample depends on two windows
    (the stage's problem restricted to the windows splits into independent problems)."""
    n, k = space.n_coef, space.degree
    if len(times) == 0:
        return []
    first = bspline.spans(space.knots, times, k)
    lo, hi = np.maximum(first - pad, 0), np.minimum(first + k + 1 + pad, n)
    out: list[list[int]] = []
    for a, b in sorted(zip(lo.tolist(), hi.tolist(), strict=True)):
        if out and a <= out[-1][1] + k:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def chunks(space: SplineBasis, a: int, b: int, size: int, overlap: int) -> list[tuple[int, int, float | None]]:
    """A window [a, b) as a sweep of chunks of about `size` coefficients, solved in order: chunk i
    frees [s_i - overlap, s_{i+1}) (re-optimising the previous chunk's tail) and answers for the
    grid before knot s_{i+1}; the last answers for everything its coefficients move. With
    overlap >= k + 1 every grid point is the full responsibility of one chunk, and one that a
    later chunk moves again was feasible before and stays within its rows (block Gauss-Seidel)."""
    if size <= 0 or b - a <= size + overlap:
        return [(a, b, None)]
    starts = list(range(a, b, size))
    if b - starts[-1] < size // 2 and len(starts) > 1:
        starts.pop()  # no tiny last chunk
    out: list[tuple[int, int, float | None]] = []
    for i, s0 in enumerate(starts):
        lo = max(a, s0 - overlap) if i else a
        if i + 1 < len(starts):
            out.append((lo, starts[i + 1], float(space.knots[starts[i + 1]])))
        else:
            out.append((lo, b, None))
    return out


_SOLVED = ("solved", "almost_solved")


class _Point(NamedTuple):
    """An SQP iterate and its torque on the window's grid."""

    coefs: np.ndarray
    signed: np.ndarray  # tau/tau+ (signed) on the window's grid
    peaks: np.ndarray  # local maxima of |signed| per joint
    excess: float  # sum of |signed| over the bound
    peak: float  # max |signed|


class _Window:
    """The torque SQP with only the correction coefficients [a, b) of every joint free: the frames,
    grid points, end conditions and position rows that those coefficients move, nothing else
    (grid points from `grid_end` on excepted: a later chunk, free to move them all, takes those)."""

    def __init__(self, ctx: _Context, n_joints: int, a: int, b: int, grid_end: float | None) -> None:
        problem, basis, space, tgt, config = ctx.problem, ctx.basis, ctx.space, ctx.tgt, ctx.config
        self.ctx, self.a, self.b, self.J = ctx, a, b, n_joints
        self.nw = b - a
        self.nx = self.nw * n_joints
        t_lo, t_hi = float(space.knots[a]), float(space.knots[b + space.degree])  # where these coefficients act
        g_in = (ctx.grid >= t_lo) & (ctx.grid <= t_hi)
        if grid_end is not None:
            g_in &= ctx.grid < grid_end
        self.grid, self.at_bp = ctx.grid[g_in], ctx.at_bp[g_in]
        f_in = (tgt.times >= t_lo) & (tgt.times <= t_hi)
        self.local = Target(tgt.times[f_in], tgt.q[f_in], tgt.qdd[f_in], tgt.weight, tgt.B0[f_in], tgt.B2[f_in])
        self.S0 = space.design(self.local.times, 0)[:, a:b]
        self.S2 = space.design(self.local.times, 2)[:, a:b]
        self.H = sp.csc_matrix(2.0 * (self.S0.T @ self.S0 + self.local.weight * (self.S2.T @ self.S2)))
        self.eye = sp.identity(self.nw, format="csc")
        self.ends = []  # (space row restricted to the window, basis row, target value per joint)
        if config.rest_ends:
            zeros = np.zeros(n_joints)
            for t, q_end in ((basis.t_start, problem.q_start), (basis.t_end, problem.q_end)):
                for nu, value in enumerate((q_end, zeros, zeros)):
                    row = space.design([t], nu)[:, a:b]
                    if row.nnz:
                        self.ends.append((row, basis.design([t], nu), np.asarray(value, dtype=float)))
        self.pos_w = ctx.pos_times[(ctx.pos_times >= t_lo) & (ctx.pos_times <= t_hi)]
        self.kron_pos = self.pos_B = None
        if config.keep_position_limits and len(self.pos_w):
            self.kron_pos = sp.kron(sp.identity(n_joints), space.design(self.pos_w, 0)[:, a:b])
            self.pos_B = basis.design(self.pos_w, 0)

    def assess(self, c: np.ndarray) -> _Point:
        spline = self.ctx.basis.spline(c)
        model, tau_max = self.ctx.problem.model, self.ctx.problem.limits.tau_max
        signed = torques(model, spline(self.grid), spline(self.grid, nu=1), spline(self.grid, nu=2)) / tau_max
        ratio = np.abs(signed)
        padded = np.pad(ratio, ((1, 1), (0, 0)), constant_values=-1.0)
        peaks = (ratio >= padded[:-2]) & (ratio >= padded[2:])
        return _Point(c, signed, peaks, _excess(ratio, self.ctx.bound), float(ratio.max()))

    def merit(self, point: _Point, price: float) -> float:
        """The l1 merit: objective + price x excess over the bound."""
        return objective(self.ctx.basis, point.coefs, self.local) + price * point.excess

    def to_basis(self, x: np.ndarray) -> np.ndarray:
        space, basis = self.ctx.space, self.ctx.basis
        step = np.zeros((space.n_coef, self.J))
        step[self.a : self.b] = x.reshape(self.J, self.nw).T
        return step if space is basis else basis.refit(space, step)

    def rows(self, point: _Point, ever: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(grid index, joint) of the torque rows: every peak once over the bound, anything near
        it, and breakpoints or peaks that are active."""
        config, ratio = self.ctx.config, np.abs(point.signed)
        active = (self.at_bp[:, None] | point.peaks) & (ratio >= config.active_fraction)
        return np.nonzero(ever | (ratio >= config.near_fraction) | active)

    def linearise(self, coefs: np.ndarray, g_idx: np.ndarray, j_idx: np.ndarray) -> Linear:
        ctx = self.ctx
        tau_max = ctx.problem.limits.tau_max
        return linearise(
            ctx.problem.model, ctx.basis, coefs, ctx.space, self.grid[g_idx], j_idx, tau_max, window=(self.a, self.b)
        )

    def qp(self, coefs: np.ndarray, lin: Linear, damping: float, price: float) -> _TorqueQP:
        """The QP of one step: unknowns [x (correction, joint-major), s (slacks >= 0), y]."""
        lim, J = self.ctx.problem.limits, self.J
        r0 = self.local.B0 @ coefs - self.local.q
        r2 = self.local.B2 @ coefs - self.local.qdd
        g = 2.0 * (self.S0.T @ r0 + self.local.weight * (self.S2.T @ r2))
        # Levenberg-Marquardt in the objective's own metric (its acceleration term dominates, as
        # torque's sensitivity does), plus a whisker of identity for definiteness
        damped = (1.0 + damping) * self.H + 2e-6 * damping * self.eye
        fixed_lo, fixed_hi = [], []
        if self.kron_pos is not None:
            qpos = (self.pos_B @ coefs).T.ravel()
            fixed_lo.append(np.repeat(lim.q_min, len(self.pos_w)) - qpos)
            fixed_hi.append(np.repeat(lim.q_max, len(self.pos_w)) - qpos)
        E_all = e_all = None
        if self.ends:
            E = sp.vstack([row for row, _, _ in self.ends], format="csr")
            E_all = sp.kron(sp.identity(J), E)
            e_all = np.stack([value - (full @ coefs)[0] for _, full, value in self.ends]).T.ravel()
        H = sp.kron(sp.identity(J), damped)
        args = (E_all, e_all, self.kron_pos, fixed_lo, fixed_hi, price, self.ctx.bound)
        return _TorqueQP.build(H, np.asarray(g).T.ravel(), lin.G, *args)


class _Step(NamedTuple):
    point: _Point  # the trial (or its second-order correction, when that one was accepted)
    merit: float
    accepted: bool
    how: str
    qp_time_s: float  # of the second-order correction's QP


def _try_step(
    w: _Window, qp: _TorqueQP, lin: Linear, rows: tuple, x: np.ndarray, trial_coefs: np.ndarray, args: tuple
) -> _Step:
    """The full step to `trial_coefs` (the current point plus `x`), else its second-order
    correction (Nocedal & Wright 18.3), accepted when the merit falls to `enough` (args: the
    current point, the excess's price, `enough` = the merit less a tenth of the predicted decrease)."""
    at, price, enough = args
    trial = w.assess(trial_coefs)
    merit = w.merit(trial, price)
    if merit <= enough:
        return _Step(trial, merit, True, "step", 0.0)
    # model the rows by their values at the trial point, keeping the Jacobian, to undo the
    # curvature the full step ran into
    g_idx, j_idx = rows
    soc = qp.solve(trial.signed[g_idx, j_idx] - lin.G @ x)
    if soc.status in _SOLVED:
        second = w.assess(at.coefs + w.to_basis(soc.x[: w.nx]))
        merit2 = w.merit(second, price)
        if merit2 <= enough:
            return _Step(second, merit2, True, "second-order correction", soc.solve_time_s)
    return _Step(trial, merit, False, "step", soc.solve_time_s)


def _torque_window(
    ctx: _Context, coefs: np.ndarray, a: int, b: int, grid_end: float | None = None
) -> tuple[np.ndarray, WindowResult]:
    """The torque SQP on one window (see `_Window`), from `coefs`."""
    config = ctx.config
    w = _Window(ctx, coefs.shape[1], a, b, grid_end)
    price, damping = config.slack_weight, config.damping  # the excess's price; the LM damping
    at = w.assess(coefs)
    merit = w.merit(at, price)
    ever = np.zeros((len(w.grid), w.J), dtype=bool)  # peaks once over the bound stay rows
    iterations, converged, message, max_rows, qp_time = 0, False, "", 0, 0.0
    while iterations < config.max_iterations:
        iterations += 1
        ever |= at.peaks & (np.abs(at.signed) > ctx.bound)
        g_idx, j_idx = w.rows(at, ever)
        lin = w.linearise(at.coefs, g_idx, j_idx)
        max_rows = max(max_rows, len(g_idx))
        qp = w.qp(at.coefs, lin, damping, price)
        sol = qp.solve(lin.ratio)
        qp_time += sol.solve_time_s
        if sol.status not in _SOLVED:
            damping *= 10.0
            message = f"torque QP {sol.status}"
            if damping > 1e6:
                break
            continue
        message = ""
        x = sol.x[: w.nx]
        # every grid point over the bound is a row, so the model's excess is the merit's
        trial = at.coefs + w.to_basis(x)
        predicted = merit - (objective(ctx.basis, trial, w.local) + price * _excess(lin.ratio + lin.G @ x, ctx.bound))
        # a tiny step that removes excess is not negligible (torque can be that sensitive)
        tiny = float(np.max(np.abs(x))) < config.step_tol and at.peak <= ctx.feasible
        negligible = predicted <= config.objective_tol * merit or tiny
        if negligible and at.peak <= ctx.feasible:  # within the limit, and no step would gain much: done
            converged = True
            break
        if negligible and (damping <= 0.1 or config.raise_price_damped):  # stationary with excess left
            if price >= 1e6:
                message = f"the excess stays at a stationary point (peak ratio {at.peak:.3f})"
                break
            price *= 10.0  # too cheap an excess: price it higher and go on
            damping = max(config.damping, damping / 100.0)
            merit = w.merit(at, price)
            continue
        step = _try_step(w, qp, lin, (g_idx, j_idx), x, trial, (at, price, merit - 0.1 * predicted))
        qp_time += step.qp_time_s
        if _DEBUG:
            _debug_step(w, lin, (g_idx, j_idx), x, step, (iterations, damping, price, merit, predicted, sol))
        if step.accepted:
            at, merit = step.point, step.merit
            damping = max(damping / 10.0, 1e-2)
        else:
            # the points the rejected step pushed over the bound are rows from now on: a peak that
            # moved to a neighbouring grid point cannot be missed twice
            ever |= np.abs(step.point.signed) > ctx.bound
            damping *= 10.0
            if damping > 1e6:
                message = f"no step lowers the merit function any more (peak ratio {at.peak:.3f})"
                break
    if not converged and not message:
        message = f"torque SQP stopped after {iterations} iterations (peak ratio {at.peak:.3f})"
    return at.coefs, WindowResult(converged, iterations, max_rows, qp_time, at.peak, message)


def _debug_step(w: _Window, lin: Linear, rows: tuple, x: np.ndarray, step: _Step, state: tuple) -> None:
    """Two lines per SQP step on stderr (MIMICBENCH_SEQUENTIAL_DEBUG=1)."""
    iterations, damping, price, merit, predicted, sol = state
    g_idx, j_idx = rows
    t_signed = step.point.signed
    model_err = float(np.max(np.abs(t_signed[g_idx, j_idx] - lin.ratio - lin.G @ x), initial=0.0))
    off_rows = np.abs(t_signed).copy()
    off_rows[g_idx, j_idx] = 0.0
    print(
        f"  model error {model_err:.2e}, max off rows {off_rows.max():.4f}, "
        f"model peak {np.max(np.abs(lin.ratio + lin.G @ x), initial=0.0):.4f}",
        file=sys.stderr,
    )
    print(
        f"  torque [{w.a}, {w.b}) it {iterations}: rows {len(g_idx)}, damping {damping:.0e}, price {price:.0e}, "
        f"merit {merit:.6g} -> {step.merit:.6g} (predicted -{predicted:.3g}), peak {step.point.peak:.4f}, |x| "
        f"{np.max(np.abs(x)):.1e}, QP {sol.iterations} it {sol.solve_time_s:.2f} s, "
        f"{step.how + ' accepted' if step.accepted else 'rejected'}",
        file=sys.stderr,
    )


def limit_torque(
    problem: Problem, basis: SplineBasis, prev: np.ndarray, config: Config
) -> tuple[np.ndarray, StageReport]:
    """Closest curve to `prev` with |tau| <= (1 - margin) tau+ on the check grid: a sequential QP.

    Torque is local in time (tau(t) depends on the k + 1 coefficients around t; the objective's
    frame residuals too), so the stage works on windows: the coefficient ranges around the grid
    points over the bound, padded by `torque_window_s` either side (0: the whole curve is one
    window) and merged where they would share a frame or a torque sample. The windows are
    independent problems, each solved by its own SQP; what is left over the limit afterwards (a
    window too narrow to fix its peak) gets a second round with twice the padding, and so on.

    Each SQP iteration linearises tau/tau+ at the rows (time, joint) that can bind: every
    breakpoint and every grid-local peak whose ratio is at least `active_fraction`, plus every peak
    that was ever over the bound, and every grid point over it. Excess is elastic (slacks at a
    price, from `slack_weight`), so each QP is feasible; a step is accepted when it lowers the l1
    merit (objective + price x excess over the window's grid) by a tenth of what the QP predicted
    (or after a second-order correction), else the damping grows tenfold. At a stationary point
    with excess left, the price grows tenfold (up to 1e6).
    """
    start = time.perf_counter()
    model, lim = problem.model, problem.limits
    if config.rest_ends:
        gravity_certificate(problem)
    step_frames = max(1, int(round(config.torque_knot_spacing_s * problem.fps)))
    space = basis.coarser(step_frames) if step_frames > 1 else basis
    grid = check_times(basis, config.check_rate_hz)
    at_bp = np.zeros(len(grid), dtype=bool)
    at_bp[np.searchsorted(grid, basis.breakpoints)] = True
    ctx = _Context(
        problem=problem,
        basis=basis,
        space=space,
        tgt=target(basis, prev, problem.times, config.smooth_weight),
        grid=grid,
        at_bp=at_bp,
        pos_times=np.unique(np.concatenate([problem.times, basis.breakpoints])),
        bound=1.0 - config.margin,
        feasible=1.0 - 0.5 * config.margin,
        config=config,
    )
    coefs = np.array(prev, dtype=float)
    spline = basis.spline(coefs)
    ratio = np.abs(torques(model, spline(grid), spline(grid, nu=1), spline(grid, nu=2)) / lim.tau_max)
    peak = float(ratio.max())
    span = basis.t_end - basis.t_start
    chunk = int(np.ceil(config.torque_chunk_s * problem.fps / step_frames)) if config.torque_chunk_s > 0 else 0
    pad_s = config.torque_window_s if config.torque_window_s > 0 else 2.0 * span + 1.0
    results: list[WindowResult] = []  # the last round's
    every: list[WindowResult] = []
    rounds, converged = 0, True
    # round 0 imposes the margin wherever the curve exceeds it; later rounds only where the
    # accepted level is still exceeded
    over = ratio.max(axis=1) > ctx.bound
    while np.any(over) and rounds < config.max_window_rounds:
        rounds += 1
        pad = int(np.ceil(pad_s * (2 ** (rounds - 1)) * problem.fps / step_frames))
        overlap = max(pad, space.degree + 1)
        windows = torque_windows(space, grid[over], pad)
        results = []
        for a, b in windows:
            for lo, hi, grid_end in chunks(space, a, b, chunk, overlap):
                coefs, res = _torque_window(ctx, coefs, lo, hi, grid_end)
                results.append(res)
        every.extend(results)
        spline = basis.spline(coefs)
        ratio = np.abs(torques(model, spline(grid), spline(grid, nu=1), spline(grid, nu=2)) / lim.tau_max)
        peak = float(ratio.max())
        converged = all(r.converged for r in results)
        if peak <= ctx.feasible:
            break
        over = ratio.max(axis=1) > ctx.feasible
    converged = converged and peak <= ctx.feasible
    iterations = sum(r.iterations for r in every)
    failed = [r.message for r in results if not r.converged]
    if converged:
        message = (
            f"SQP converged: {len(every)} window(s)/chunk(s) over {rounds} round(s), {iterations} "
            f"iterations in all, at most {max((r.iterations for r in every), default=0)} and "
            f"{max((r.rows for r in every), default=0)} torque rows in one, correction knots every "
            f"{step_frames} frame(s), {sum(r.qp_time_s for r in every):.1f} s in QPs"
        )
    else:
        message = failed[0] if failed else f"peak ratio {peak:.3f} left after {rounds} window round(s)"
    rep = report(
        "torque",
        problem,
        basis,
        coefs,
        config,
        converged=converged,
        iterations=iterations,
        time_s=time.perf_counter() - start,
        message=message,
    )
    return coefs, rep


# ---------------------------------------------------------------------------------------------
# Stage 1 and the method


def kinematic_stage(problem: Problem, config: Config) -> tuple[SplineBasis, np.ndarray, StageReport]:
    """Eq. (1) per frame under position limits, as the kinematic method solves it (bench.frameik)."""
    start = time.perf_counter()
    ik = solve_frames(problem, config.ik_max_iterations, config.ik_tol, config.ik_damping, config.sigma)
    spline = ik.spline
    basis = SplineBasis(knots=np.asarray(spline.t, dtype=float), degree=int(spline.k))
    coefs = np.asarray(spline.c, dtype=float)
    rep = report(
        "kinematic",
        problem,
        basis,
        coefs,
        config,
        converged=True,
        iterations=ik.iterations,
        time_s=time.perf_counter() - start,
        message=f"{problem.n_frames} frames, {ik.at_cap} at the Gauss-Newton cap",
    )
    return basis, coefs, rep


STAGE_FUNCTIONS = {"velocity": limit_velocity, "torque": limit_torque}


def run_stages(
    problem: Problem, basis: SplineBasis, coefs: np.ndarray, config: Config, reports: list[StageReport]
) -> tuple[np.ndarray, str, str]:
    """Stages 2 and 3 in `config.order` from `coefs`; appends their reports. -> coefs, status, message."""
    status, message = "ok", ""
    for stage in config.order.split(","):
        try:
            coefs, rep = STAGE_FUNCTIONS[stage](problem, basis, coefs, config)
        except Infeasible as exc:
            return coefs, "infeasible", f"{stage} stage: {exc}"
        reports.append(rep)
        if status == "ok" and not (rep.converged and rep.constraint_met):
            status, message = "not_converged", f"{stage} stage: {rep.message or 'its own limit is not met'}"
    return coefs, status, message


def re_violations(reports: list[StageReport], tolerance: float = 1e-6) -> list[str]:
    """Which limit a later stage broke again after the stage that imposed it had met it."""
    field = {"velocity": "max_velocity_ratio", "torque": "max_torque_ratio"}
    out = []
    for i, rep in enumerate(reports):
        if not rep.constraint_met:
            continue
        for later in reports[i + 1 :]:
            if rep.stage == "kinematic":
                value, broken = later.max_position_violation_rad, later.max_position_violation_rad > 1e-6
                text = f"{value:.4f} rad"
            else:
                value = getattr(later, field[rep.stage])
                broken, text = value > 1.0 + tolerance, f"{value:.3f}x"
            if broken:
                name = "position" if rep.stage == "kinematic" else rep.stage
                out.append(f"{name} limit broken again by the {later.stage} stage ({text})")
                break
    return out


def retarget(problem: Problem, config: Config) -> MethodResult:
    start = time.perf_counter()
    if config.order not in ("velocity,torque", "torque,velocity"):
        raise BadInput(f"sequential: order must be velocity,torque or torque,velocity, not {config.order!r}")
    basis, coefs, rep1 = kinematic_stage(problem, config)
    reports = [rep1]
    coefs, status, message = run_stages(problem, basis, coefs, config, reports)
    motion = Motion(
        joint_names=problem.joint_names,
        spline=basis.spline(coefs),
        interpolation=(
            "cubic B-spline, a knot at every frame (C2): the very curve the sequential stages "
            f"({config.order}) constrained"
        ),
        frame_times=np.asarray(problem.times, dtype=float),
        robot=problem.robot,
        method=METHOD.name,
        clip=problem.clip,
        meta={"config": config_dict(config)},
    )
    log: dict[str, Any] = {
        "order": config.order,
        "stages": [r._asdict() for r in reports],
        "re_violated": re_violations(reports, config.tolerance),
    }
    return MethodResult(
        status=status,
        motion=motion,
        iterations=sum(r.iterations for r in reports),
        solve_time_s=time.perf_counter() - start,
        message=message,
        log=log,
    )


class Sequential:
    name = "sequential"
    description = "Ruchanurucks-style: kinematics, then velocity limits, then torque limits, one stage at a time"
    tags = ("baseline", "sequential", "physical")
    Config = Config

    def retarget(self, problem: Problem, config: Config) -> MethodResult:
        return retarget(problem, config)


METHOD = Sequential()
