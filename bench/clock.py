"""A path re-timed: a C2 clock s(t) built from a grid profile, and q(s(t)) as a B-spline.

Time-optimal path parameterisation (TOPP-RA and kin) returns, at grid points s_0 < ... < s_N of
the path parameter, the squared path speed x_i = sd_i^2, with a constant path acceleration
u_i = (x_{i+1} - x_i) / (2 (s_{i+1} - s_i)) in between: s(t) is piecewise quadratic, C1 only,
and the joint accelerations jump wherever u does. `Clock` averages that s(t) over a sliding
window of `window_s` (a box filter): the average of a C1 function whose second derivative is
piecewise constant is C2 (its acceleration is piecewise linear), and an average never leaves
the range of what it averages, so the smoothed path speed keeps sd <= 1 wherever the profile
did, and the path acceleration stays within the profile's own bounds nearby. The clock starts
at rest at s_0 (time 0) and ends at rest at s_N (time `duration_s`), with zero acceleration at
both ends: the window reaches into the rest held before and after.

`retimed_spline` samples q(s(t)), its velocity and acceleration exactly (chain rule) at nodes
that include the times of chosen path points (the clip frames, where the path has its knots)
and the clock's kinks (`spline_nodes`), and joins them by quintic Hermite pieces (C2: position,
velocity and acceleration match at every node), as a scipy BSpline; the pieces' Bernstein
coefficients are clipped to the position box, so (convex hull) it never leaves it, and the
curve is then stored in its C2 form (`c2_form`, the same curve with fewer coefficients).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.interpolate import BSpline, PPoly, make_interp_spline


class Profile(NamedTuple):
    """A grid profile: path points s [N+1] and squared path speeds x [N+1] (>= 0)."""

    s: np.ndarray
    x: np.ndarray

    def times(self) -> np.ndarray:
        """The time at each grid point, from 0 (constant path acceleration within a segment)."""
        sd = np.sqrt(np.clip(self.x, 0.0, None))
        pair = sd[:-1] + sd[1:]
        if np.any(pair <= 0.0):
            i = int(np.flatnonzero(pair <= 0.0)[0])
            raise ValueError(f"the profile stops between s = {self.s[i]:.4g} and {self.s[i + 1]:.4g}")
        return np.concatenate([[0.0], np.cumsum(2.0 * np.diff(self.s) / pair)])


class Clock:
    """s(t), C2, from a Profile smoothed by a box window of `window_s` seconds."""

    def __init__(self, profile: Profile, window_s: float):
        if window_s <= 0:
            raise ValueError("the clock's window must be > 0 s")
        s = np.asarray(profile.s, float)
        x = np.clip(np.asarray(profile.x, float), 0.0, None)
        t = profile.times()
        sd = np.sqrt(x)
        u = np.diff(x) / (2.0 * np.diff(s))  # consistent with x, whatever rounding the solver made
        w = float(window_s)
        # s(t) as a PPoly on [t_0 - w, t_N + w], held at rest before the start and after the end
        breaks = np.concatenate([[t[0] - w], t, [t[-1] + w]])
        coefs = np.zeros((3, len(breaks) - 1))
        coefs[:, 0] = (0.0, 0.0, s[0])
        coefs[:, 1:-1] = np.vstack([u / 2.0, sd[:-1], s[:-1]])
        coefs[:, -1] = (0.0, 0.0, s[-1])
        self._s = PPoly(coefs, breaks, extrapolate=True)
        self._S = self._s.antiderivative()
        self._sd = self._s.derivative()
        self.window_s = w
        self.offset = t[0] - w / 2.0  # clock time 0 is profile time t_0 - w / 2
        self.duration_s = float(t[-1] - t[0] + w)
        self.s_start, self.s_end = float(s[0]), float(s[-1])
        self.grid_times = t - self.offset  # the profile's grid points on the clock's time axis

    def __call__(self, tau: np.ndarray, nu: int = 0) -> np.ndarray:
        """s (nu = 0), sd (1) or sdd (2) at clock times `tau`, clamped to [0, duration_s]."""
        tau = np.clip(np.asarray(tau, float), 0.0, self.duration_s)
        a, b = tau + self.offset - self.window_s / 2.0, tau + self.offset + self.window_s / 2.0
        f = (self._S, self._s, self._sd)[nu]
        return (f(b) - f(a)) / self.window_s

    def times_at(self, s_values: np.ndarray, tol: float = 1e-12) -> np.ndarray:
        """The clock times at which s reaches `s_values` (bisection: s(t) is nondecreasing)."""
        target = np.asarray(s_values, float)
        lo = np.zeros_like(target)
        hi = np.full_like(target, self.duration_s)
        for _ in range(int(np.ceil(np.log2(max(self.duration_s, 1e-9) / tol))) + 1):
            mid = 0.5 * (lo + hi)
            below = self(mid) < target
            lo = np.where(below, mid, lo)
            hi = np.where(below, hi, mid)
        out = 0.5 * (lo + hi)
        out[target <= self.s_start] = 0.0
        out[target >= self.s_end] = self.duration_s
        return out


def nodes_between(times: np.ndarray, max_dt: float) -> np.ndarray:
    """`times` (increasing) with each interval split evenly into pieces no longer than max_dt."""
    times = np.asarray(times, float)
    pieces = np.maximum(1, np.ceil(np.diff(times) / max_dt - 1e-9)).astype(int)
    parts = [a + (b - a) * np.arange(n) / n for a, b, n in zip(times[:-1], times[1:], pieces, strict=True)]
    return np.concatenate([*parts, times[-1:]])


def spline_nodes(clock: Clock, keep: np.ndarray, max_dt: float, min_dt: float = 1e-4) -> np.ndarray:
    """Nodes for `retimed_spline`: the times `keep` (the frames), the clock's kinks (its
    acceleration is linear between the grid times +- half the window, so q(s(t)) is smooth between
    these nodes and the path's own knots), none closer than min_dt to a kept one, and more where
    two are further apart than max_dt."""
    keep = np.asarray(keep, float)
    w = clock.window_s / 2.0
    kinks = np.concatenate([clock.grid_times - w, clock.grid_times + w])
    kinks = np.unique(kinks[(kinks > min_dt) & (kinks < clock.duration_s - min_dt)])
    i = np.clip(np.searchsorted(keep, kinks), 1, len(keep) - 1)
    far = np.minimum(np.abs(kinks - keep[i - 1]), np.abs(kinks - keep[i])) >= min_dt
    kinks = kinks[far]
    if len(kinks) > 1:  # and none closer than min_dt to each other
        kinks = kinks[np.concatenate([[True], np.diff(kinks) >= min_dt])]
    return nodes_between(np.union1d(keep, kinks), max_dt)


def retimed_spline(
    path: BSpline,
    clock: Clock,
    nodes: np.ndarray,
    q_min: np.ndarray,
    q_max: np.ndarray,
) -> BSpline:
    """q(s(t)) through `nodes` (clock times, increasing, from 0 to the clock's end) as C2 quintic
    Hermite pieces (built in Bernstein form, each interior node a knot five times, coefficients
    clipped to [q_min, q_max]), returned in C2 form (each interior node three times)."""
    tau = np.asarray(nodes, float)
    s, sd, sdd = clock(tau), clock(tau, 1), clock(tau, 2)
    p, dp, ddp = path(s), path(s, nu=1), path(s, nu=2)
    q = p
    qd = dp * sd[:, None]
    qdd = ddp * (sd**2)[:, None] + dp * sdd[:, None]
    h = np.diff(tau)[:, None]
    a, b = slice(None, -1), slice(1, None)
    bern = np.stack(
        [
            q[a],
            q[a] + h * qd[a] / 5.0,
            q[a] + 2.0 * h * qd[a] / 5.0 + h**2 * qdd[a] / 20.0,
            q[b] - 2.0 * h * qd[b] / 5.0 + h**2 * qdd[b] / 20.0,
            q[b] - h * qd[b] / 5.0,
        ],
        axis=1,
    )  # [m, 5, J]: the first five Bernstein coefficients of each piece (the sixth is the next's first)
    coefs = np.concatenate([bern.reshape(-1, q.shape[1]), q[-1:]])
    coefs = np.clip(coefs, q_min, q_max)
    knots = np.concatenate([[tau[0]] * 6, np.repeat(tau[1:-1], 5), [tau[-1]] * 6])
    return c2_form(BSpline(knots, coefs, 5), tau)


def c2_form(spline: BSpline, nodes: np.ndarray) -> BSpline:
    """The same quintic with each interior knot three times instead of five (it is C2 there, so
    the smaller space holds it exactly): 3 coefficients a node instead of 5. Found by
    interpolating the curve at three points of every interval and two more (Schoenberg-Whitney
    holds); the result equals the input to rounding (the file is 40 % smaller)."""
    tau = np.asarray(nodes, float)
    h = np.diff(tau)
    x = np.sort(
        np.concatenate(
            [tau[:-1], tau[:-1] + h / 3, tau[:-1] + 2 * h / 3, tau[-1:], [tau[0] + h[0] / 6, tau[-1] - h[-1] / 6]]
        )
    )
    knots = np.concatenate([[tau[0]] * 6, np.repeat(tau[1:-1], 3), [tau[-1]] * 6])
    return make_interp_spline(x, spline(x), k=5, t=knots)
