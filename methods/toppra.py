"""Keep the kinematic path, re-time it optimally: TOPP-RA (Pham & Pham 2018, the `toppra` package).

1. The path: the kinematic method's plan (eq. 1 frame by frame within the position limits, a C2
   cubic B-spline q(s) whose parameter s is the clip's own time), taken through the registry.
2. The constraints along it, on a grid of path points (the clip frames, `grid_per_frame`
   points per frame interval): joint speeds |q'(s) sd| <= margin qd_max, torques
   |RNEA(q, q' sd, q' sdd + q'' sd^2)| <= margin tau_max (pinocchio on the fixed-base upper
   body, toppra's joint-torque constraint), and never faster than the human: an extra path
   coordinate equal to s (the clip clock) with a speed limit of 1, so sd <= 1. TOPP-RA's
   interpolation discretisation, starting and ending at rest (sd = 0).
3. The profile becomes a C2 clock s(t) by a box window (bench.clock: the average keeps sd <= 1
   and ends at rest with zero acceleration), and q(s(t)) a quintic C2 B-spline through its exact
   position, velocity and acceleration at the re-timed frames and nodes between them.
4. Certification: the independent 1 kHz plan check (speed and torque <= 1.005 x the limits,
   position within 1e-6 rad, clock rate <= 1 + 1e-6). TOPP-RA holds its constraints at grid
   points only, and the window mixes neighbouring accelerations, so where a 1 kHz sample breaks
   a limit the grid is split finer (each interval there and its neighbours into 4) and, from the
   second retry on, the margin of the grid points the window reaches from there is divided by
   the ratio found (x `margin_step`): limits shrink only where they were broken. `max_tries`
   solves, then `not_converged`.
`infeasible` when holding some path point still needs more than a joint's torque limit (no
timing can help: at sd = 0 the torque is gravity alone), naming the joint and the clip time, or
when TOPP-RA finds no timing at all; the kinematic plan (clip timing) is then returned as is.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
import pinocchio as pin
import toppra
import toppra.algorithm
from toppra.constraint import DiscretizationType
from toppra.constraint.linear_constraint import LinearConstraint, canlinear_colloc_to_interpolate

import methods
from bench.clock import Clock, Profile, retimed_spline, spline_nodes
from bench.errors import BadInput
from bench.motion import Motion
from bench.plancheck import check_plan, sample_times, torques
from bench.problem import Problem
from bench.verdict import POSITION_TOL_RAD, RATIO_TOL
from methods import MethodResult

CERTIFY_TOL = RATIO_TOL  # plan ratios the certification accepts (CONTRACT: +0.5 %, bench.verdict)
CERTIFY_Q_TOL = POSITION_TOL_RAD  # rad
RATE_TOL = 1e-6  # the clock may not run faster than the clip by more than this

# toppra logs a warning for each failed stage; the status message reports a failure, once
logging.getLogger("toppra").setLevel(logging.ERROR)


@dataclass(frozen=True)
class Config:
    grid_per_frame: int = 1  # TOPP-RA grid points per clip frame interval (to start with)
    margin: float = 0.995  # first try: TOPP-RA aims at this fraction of each speed and torque limit
    refine_tries: int = 1  # tries that only refine the grid where the 1 kHz check breaks a limit
    margin_step: float = 0.99  # after those, also the margin there <- margin / ratio x margin_step
    min_margin: float = 0.5  # never shrink the limits below this fraction
    max_tries: int = 8
    window_s: float = 0.005  # the clock's box window, s (C2 smoothing of the path acceleration)
    node_dt: float = 0.02  # largest spacing of the output spline's nodes, s (beside the frames and kinks)
    check_rate_hz: float = 1000.0


class Attempt(NamedTuple):
    """One TOPP-RA solve and its certification."""

    motion: Motion | None
    clock: Clock | None
    margin: np.ndarray  # [len(grid)] the fraction of the limits TOPP-RA aimed at, per grid point
    grid: np.ndarray  # the path points TOPP-RA held the limits at
    torque_ratio: float
    velocity_ratio: float
    position_violation_rad: float
    max_rate: float
    message: str  # why TOPP-RA found no timing ("" when it did)
    t_over: np.ndarray  # times of the 1 kHz samples that break a limit (empty when none)
    s_over: np.ndarray  # and their path points
    r_over: np.ndarray  # and by how much: max over joints of value / limit there
    time_s: float  # this try's solve, smoothing, spline and check

    def passed(self) -> bool:
        return (
            self.motion is not None
            and self.torque_ratio <= CERTIFY_TOL
            and self.velocity_ratio <= CERTIFY_TOL
            and self.position_violation_rad <= CERTIFY_Q_TOL
            and self.max_rate <= 1.0 + RATE_TOL
        )

    def summary(self) -> dict:
        return {
            "min_margin": float(self.margin.min()),
            "shrunk_grid_points": int((self.margin < self.margin.max()).sum()),
            "grid_points": len(self.grid),
            "torque_ratio": self.torque_ratio,
            "velocity_ratio": self.velocity_ratio,
            "position_violation_rad": self.position_violation_rad,
            "max_clock_rate": self.max_rate,
            "message": self.message,
            "time_s": self.time_s,
        }


class ClipClockPath:
    """The kinematic path q(s) with one more coordinate equal to s (the clip's clock), as the
    geometric path toppra expects: __call__(s, order), dof, path_interval."""

    def __init__(self, spline):
        self.spline = spline
        self.J = int(np.asarray(spline.c).shape[1])
        self.interval = np.array([float(spline.t[spline.k]), float(spline.t[-spline.k - 1])])

    @property
    def dof(self) -> int:
        return self.J + 1

    @property
    def path_interval(self) -> np.ndarray:
        return self.interval

    def __call__(self, s, order: int = 0):
        s = np.asarray(s, float)
        q = self.spline(s, nu=order)
        clock = s if order == 0 else np.full_like(s, 1.0 if order == 1 else 0.0)
        return np.concatenate([q, clock[..., None]], axis=-1)

    def eval(self, s):
        return self(s, 0)

    def evald(self, s):
        return self(s, 1)

    def evaldd(self, s):
        return self(s, 2)


def path_grid(frame_s: np.ndarray, per_frame: int) -> np.ndarray:
    """The frames' path points with each interval split into `per_frame` equal parts."""
    frame_s = np.asarray(frame_s, float)
    steps = np.arange(per_frame) / per_frame
    inner = (frame_s[:-1, None] + np.diff(frame_s)[:, None] * steps[None, :]).ravel()
    return np.concatenate([inner, frame_s[-1:]])


def static_ratios(problem: Problem, q: np.ndarray) -> np.ndarray:
    """|gravity torque| / tau_max for every row of q [T, J]: what holding that posture needs."""
    data = problem.model.createData()
    g = np.array([pin.computeGeneralizedGravity(problem.model, data, qi) for qi in q])
    return np.abs(g) / problem.limits.tau_max


class SpeedLimits(LinearConstraint):
    """|q_j'(s) sd| <= m(s) qd_max_j at the grid points, and the clock coordinate's sd <= 1:
    toppra's first-order (x-bound) constraint, with a margin m_i per grid point."""

    def __init__(self, qd_max: np.ndarray, margin: np.ndarray):
        super().__init__()
        self.qd_max, self.margin = np.asarray(qd_max, float), np.asarray(margin, float)
        self.dof = len(qd_max) + 1

    def compute_constraint_params(self, path, gridpoints):
        dq = np.abs(path(gridpoints, 1))  # [N+1, J+1], the clock's column is 1
        lim = np.column_stack([self.margin[:, None] * self.qd_max[None, :], np.ones(len(gridpoints))])
        moving = dq > 0
        x_max = np.min(np.where(moving, (lim / np.where(moving, dq, 1.0)) ** 2, np.inf), axis=1)
        return None, None, None, None, None, None, np.column_stack([np.zeros(len(gridpoints)), x_max])


class TorqueLimits(LinearConstraint):
    """|tau_j| <= m(s) tau_max_j with tau = a(s) sdd + b(s) sd^2 + c(s) from pinocchio's RNEA on
    the fixed-base upper body (toppra's joint-torque constraint, each row divided by its own
    limit so that F and g are the same everywhere), interpolation discretisation."""

    def __init__(self, problem: Problem, margin: np.ndarray):
        super().__init__()
        self.model, self.data = problem.model, problem.model.createData()
        self.J = problem.n_joints
        self.tau_max, self.margin = problem.limits.tau_max, np.asarray(margin, float)
        self.dof = self.J + 1
        self.identical = True
        self.set_discretization_type(DiscretizationType.Interpolation)

    def compute_constraint_params(self, path, gridpoints):
        J, model, data = self.J, self.model, self.data
        p, dp, ddp = (path(gridpoints, k)[:, :J] for k in range(3))
        zero = np.zeros(J)
        c = np.array([pin.rnea(model, data, q, zero, zero) for q in p])
        a = np.array([pin.rnea(model, data, q, zero, d) for q, d in zip(p, dp, strict=True)]) - c
        b = np.array([pin.rnea(model, data, q, d, dd) for q, d, dd in zip(p, dp, ddp, strict=True)]) - c
        scale = 1.0 / (self.margin[:, None] * self.tau_max[None, :])
        F = np.vstack([np.eye(J), -np.eye(J)])
        g = np.ones(2 * J)
        return canlinear_colloc_to_interpolate(a * scale, b * scale, c * scale, F, g, None, None, gridpoints, True)


def solve_profile(
    problem: Problem, path: ClipClockPath, grid: np.ndarray, margin: np.ndarray
) -> tuple[Profile | None, str]:
    """TOPP-RA on `grid` with speed, torque and clock-rate limits (each limit x margin[i] at grid
    point i); (None, why) when it finds no timing."""
    cons = [SpeedLimits(problem.limits.qd_max, margin), TorqueLimits(problem, margin)]
    solver = toppra.algorithm.TOPPRA(cons, path, gridpoints=grid, solver_wrapper="seidel")
    _, sd, _, K = solver.compute_parameterization(0.0, 0.0, return_data=True)
    if sd is None or np.any(~np.isfinite(sd)):
        if K is not None and np.isnan(K).any():  # the backward pass: no speed at i reaches the end
            i = int(np.flatnonzero(np.isnan(K).any(axis=1)).max())
        elif sd is not None:  # the forward pass stalled
            i = max(int(np.flatnonzero(~np.isfinite(sd))[0]) - 1, 0)
        else:
            i = 0
        static = static_ratios(problem, path.spline(grid[i : i + 1]))[0]
        j = int(np.argmax(static))
        return None, (
            f"TOPP-RA finds no timing through clip time {grid[i]:.3f} s (tightest there: "
            f"{problem.joint_names[j]}, gravity alone {static[j]:.3f} x its limit, aimed at {margin[i]:.3f} x)"
        )
    return Profile(grid, sd**2), ""


def attempt(problem: Problem, path: ClipClockPath, grid: np.ndarray, margin: np.ndarray, cfg: Config) -> Attempt:
    """Solve, smooth, build the motion and check it at 1 kHz."""
    t0 = time.perf_counter()
    profile, why = solve_profile(problem, path, grid, margin)
    nan = float("nan")
    if profile is None:
        none = np.array([])
        return Attempt(None, None, margin, grid, nan, nan, nan, nan, why, none, none, none, time.perf_counter() - t0)
    try:
        clock = Clock(profile, cfg.window_s)
    except ValueError as exc:  # two grid points in a row at rest: the path cannot be traversed
        none = np.array([])
        return Attempt(None, None, margin, grid, nan, nan, nan, nan, f"TOPP-RA: {exc}", none, none, none, 0.0)
    lim = problem.limits
    frame_times = clock.times_at(problem.times)
    spline = retimed_spline(path.spline, clock, spline_nodes(clock, frame_times, cfg.node_dt), lim.q_min, lim.q_max)
    motion = Motion(
        joint_names=tuple(problem.joint_names),
        spline=spline,
        interpolation="quintic Hermite B-spline (C2) through the TOPP-RA re-timed kinematic path",
        frame_times=frame_times,
        robot=problem.robot,
        method="toppra",
        clip=problem.clip,
    )
    chk = check_plan(problem.model, lim, motion, cfg.check_rate_hz)
    tau = sample_times(motion, cfg.check_rate_hz)
    rate = float(clock(tau, 1).max())
    t_over = r_over = np.array([])
    if max(chk.max_torque_ratio, chk.max_velocity_ratio) > 1.0:
        ratio = limit_ratios(problem, motion, tau)
        t_over, r_over = tau[ratio > 1.0], ratio[ratio > 1.0]
    return Attempt(
        motion,
        clock,
        margin,
        grid,
        chk.max_torque_ratio,
        chk.max_velocity_ratio,
        chk.max_position_violation_rad,
        rate,
        "",
        t_over,
        clock(t_over),
        r_over,
        time.perf_counter() - t0,
    )


def limit_ratios(problem: Problem, motion: Motion, tau: np.ndarray) -> np.ndarray:
    """max over joints of |qd| / qd_max and |tau| / tau_max at each sample time `tau`."""
    smp = motion.sample(tau)
    lim = problem.limits
    trq = np.abs(torques(problem.model, smp.q, smp.qd, smp.qdd)) / lim.tau_max
    return np.maximum(trq, np.abs(smp.qd) / lim.qd_max).max(axis=1)


def _marked(grid: np.ndarray, s_over: np.ndarray) -> np.ndarray:
    """For each point of s_over, the grid intervals around it: [len(s_over), 3] interval indices."""
    hit = np.clip(np.searchsorted(grid, s_over, side="right") - 1, 0, len(grid) - 2)
    return np.clip(hit[:, None] + np.arange(-1, 2)[None, :], 0, len(grid) - 2)


def refine(grid: np.ndarray, margin: np.ndarray, s_over: np.ndarray, parts: int = 4):
    """Each grid interval that holds a point of `s_over`, and its two neighbours, split into
    `parts` equal pieces (TOPP-RA holds its constraints at grid points only); a new point takes
    the smaller margin of the interval's two ends. Returns (grid, margin)."""
    marked = np.unique(_marked(grid, s_over))
    steps = np.arange(1, parts) / parts
    new = (grid[marked, None] + np.diff(grid)[marked, None] * steps[None, :]).ravel()
    new_m = np.repeat(np.minimum(margin[marked], margin[marked + 1]), parts - 1)
    order = np.argsort(np.concatenate([grid, new]), kind="stable")
    return np.concatenate([grid, new])[order], np.concatenate([margin, new_m])[order]


def shrink(grid, margin, s_lo, s_hi, r_over, step: float, floor: float) -> np.ndarray:
    """The margins of the grid points from s_lo[k] to s_hi[k] (the path the clock's window mixes
    into violating sample k), and one interval beyond, divided by that sample's ratio, x step."""
    lo = np.clip(np.searchsorted(grid, s_lo, side="right") - 2, 0, len(grid) - 1)
    hi = np.clip(np.searchsorted(grid, s_hi, side="left") + 1, 0, len(grid) - 1)
    idx = np.concatenate([np.arange(a, b + 1) for a, b in zip(lo, hi, strict=True)])
    ratio = np.repeat(r_over, hi - lo + 1)
    out = margin.copy()
    np.minimum.at(out, idx, margin[idx] / ratio * step)
    return np.maximum(out, floor)


def _check_config(cfg: Config) -> None:
    bad = [
        (cfg.grid_per_frame >= 1, "grid_per_frame must be >= 1"),
        (0 < cfg.min_margin <= cfg.margin <= 1, "need 0 < min_margin <= margin <= 1"),
        (0 < cfg.margin_step <= 1, "margin_step must be in (0, 1]"),
        (cfg.max_tries >= 1 and cfg.refine_tries >= 0, "max_tries must be >= 1, refine_tries >= 0"),
        (min(cfg.window_s, cfg.node_dt, cfg.check_rate_hz) > 0, "window_s, node_dt, check_rate_hz must be > 0"),
    ]
    for ok, msg in bad:
        if not ok:
            raise BadInput(f"toppra: {msg}")


class Retimed(NamedTuple):
    status: str  # ok, not_converged or infeasible
    motion: Motion | None  # the re-timed path (None when infeasible)
    message: str
    attempts: list[Attempt]  # every try, the last one's motion is `motion`


def retime(problem: Problem, path_spline, cfg: Config) -> Retimed:
    """The path q(s), s the clip's time on [0, duration], re-timed by TOPP-RA until the 1 kHz
    check passes (see the module docstring)."""
    _check_config(cfg)
    path = ClipClockPath(path_spline)
    names = problem.joint_names
    grid = path_grid(problem.times, cfg.grid_per_frame)
    static = static_ratios(problem, path.spline(grid))
    if static.max() > 1.0:
        i, j = np.unravel_index(int(np.argmax(static)), static.shape)
        msg = (
            f"holding the path still at clip time {grid[i]:.3f} s needs {static[i, j]:.2f} x "
            f"the torque limit of {names[j]}: no timing can meet it"
        )
        return Retimed("infeasible", None, msg, [])
    margin = np.full(len(grid), cfg.margin)
    attempts: list[Attempt] = []
    for k in range(cfg.max_tries):
        a = attempt(problem, path, grid, margin, cfg)
        attempts.append(a)
        if a.motion is None:
            return Retimed("infeasible", None, a.message, attempts)
        if a.passed():
            return Retimed("ok", a.motion, "", attempts)
        # where a 1 kHz sample breaks a limit: first a finer grid there; from try `refine_tries`
        # on (what the grid cannot fix: the clock's window, the spline between nodes) also the
        # margins there, by the ratio found
        if k >= cfg.refine_tries:
            lo, hi = a.clock(a.t_over - cfg.window_s), a.clock(a.t_over + cfg.window_s)
            margin = shrink(grid, margin, lo, hi, a.r_over, cfg.margin_step, cfg.min_margin)
        grid, margin = refine(grid, margin, a.s_over)
    what = "torque" if a.torque_ratio >= a.velocity_ratio else "velocity"
    msg = (
        f"{what} limit not met at 1 kHz after {len(attempts)} TOPP-RA tries (torque x{a.torque_ratio:.3f}, "
        f"velocity x{a.velocity_ratio:.3f}, smallest margin {a.margin.min():.3f})"
    )
    return Retimed("not_converged", a.motion, msg, attempts)


def retarget(problem: Problem, cfg: Config) -> MethodResult:
    t0 = time.perf_counter()
    _check_config(cfg)
    kin = methods.get("kinematic")
    base = kin.retarget(problem, methods.make_config(kin))
    t_path = time.perf_counter() - t0
    out = retime(problem, base.motion.spline, cfg)
    motion = out.motion
    if motion is None:  # nothing to re-time: the kinematic plan as it is, on the clip's clock
        motion = replace(base.motion, method="toppra", meta={"not_retimed": out.message})
    stretch = motion.duration_s / problem.duration_s
    motion.meta.update({"solver": "toppra", "time_stretch": stretch, "config": vars(cfg)})
    log = {
        "tries": [a.summary() for a in out.attempts],
        "time_stretch": stretch,
        "clock_window_s": cfg.window_s,
        "spline_coefficients": int(np.asarray(motion.spline.c).size),
        "path_log": base.log,
        "timings_s": {"path": t_path, "total": time.perf_counter() - t0},
    }
    return MethodResult(out.status, motion, len(out.attempts), time.perf_counter() - t0, out.message, log)


class _Toppra:
    name = "toppra"
    description = "the kinematic path re-timed by TOPP-RA under speed and torque limits, never faster than the clip"
    tags = ("retiming", "time-optimal", "torque-limits", "velocity-limits", "path-kept")
    Config = Config

    def retarget(self, problem: Problem, config: Config) -> MethodResult:
        return retarget(problem, config)


METHOD = _Toppra()
