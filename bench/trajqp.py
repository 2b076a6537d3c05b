"""Trajectory-level QP pieces: a B-spline trajectory's linear operators and one sparse QP solve.

A joint trajectory q(t) = sum_i c_i B_i(t) is linear in its coefficients, and so are qd(t) and
qdd(t): `SplineBasis.design(x, nu)` is the sparse matrix that maps the coefficients to the nu-th
derivative at the times x (each row has degree + 1 nonzeros). `SplineBasis.clamped(times)` has a
knot at every time (the knots of bench.ik.box_spline), `SplineBasis.interpolating(times)` the
not-a-knot knots `Motion.from_samples` uses; `coarser(step)` keeps every step-th knot, so its
curves are curves of the finer basis too (`refit` converts them exactly).
`solve_qp` solves min 1/2 x'Px + c'x s.t. A_eq x = b_eq, lo <= A_in x <= hi with clarabel.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import NamedTuple

import clarabel
import numpy as np
import scipy.sparse as sp
from scipy.interpolate import BSpline, make_interp_spline


@dataclass(frozen=True, eq=False)
class SplineBasis:
    """B-spline basis of `degree` on `knots` (len n_coef + degree + 1)."""

    knots: np.ndarray
    degree: int

    @classmethod
    def interpolating(cls, times: np.ndarray, degree: int = 3) -> SplineBasis:
        """The knots `make_interp_spline(times, ., k=degree)` uses (not-a-knot): one coefficient a time."""
        times = np.asarray(times, dtype=float)
        knots = make_interp_spline(times, np.zeros(len(times)), k=degree).t
        return cls(knots=np.asarray(knots, dtype=float), degree=degree)

    @classmethod
    def clamped(cls, times: np.ndarray, degree: int = 3) -> SplineBasis:
        """A knot at every time, degree + 1 fold at the ends."""
        times = np.asarray(times, dtype=float)
        return cls(knots=np.r_[[times[0]] * degree, times, [times[-1]] * degree], degree=degree)

    def coarser(self, step: int) -> SplineBasis:
        """Clamped, keeping every `step`-th distinct knot (and the last): a sub-space of this basis."""
        bp = self.breakpoints
        keep = bp[::step] if (len(bp) - 1) % step == 0 else np.r_[bp[::step], bp[-1]]
        return SplineBasis.clamped(keep, self.degree)

    @property
    def n_coef(self) -> int:
        return len(self.knots) - self.degree - 1

    @property
    def t_start(self) -> float:
        return float(self.knots[self.degree])

    @property
    def t_end(self) -> float:
        return float(self.knots[-self.degree - 1])

    @property
    def breakpoints(self) -> np.ndarray:
        """The distinct knots in [t_start, t_end]: the curve is one polynomial between two of them."""
        k = self.degree
        return np.unique(self.knots[k : len(self.knots) - k])

    def design(self, x: np.ndarray, nu: int = 0) -> sp.csr_matrix:
        """[len(x), n_coef] sparse: coefficients -> nu-th derivative at x (x inside [t_start, t_end])."""
        x = np.clip(np.asarray(x, dtype=float).reshape(-1), self.t_start, self.t_end)
        if len(x) == 0:
            return sp.csr_matrix((0, self.n_coef))
        knots, k = self.knots, self.degree
        chain = sp.identity(self.n_coef, format="csr")
        for _ in range(nu):
            # d/dt sum c_i B_{i,k} = sum k (c_{i+1} - c_i) / (t_{i+k+1} - t_{i+1}) B_{i,k-1} on t[1:-1]
            n = len(knots) - k - 1
            width = knots[k + 1 : n + k] - knots[1:n]
            scale = np.divide(k, width, out=np.zeros_like(width), where=width > 0)
            diff = sp.diags([-scale, scale], [0, 1], shape=(n - 1, n), format="csr")
            chain = diff @ chain
            knots, k = knots[1:-1], k - 1
        return sp.csr_matrix(BSpline.design_matrix(x, knots, k) @ chain)

    def fit(self, times: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Coefficients [n_coef, ...] of the curve through `values` at `times` (square system)."""
        B = sp.csc_matrix(self.design(times))
        if B.shape[0] != B.shape[1]:
            raise ValueError(f"fit needs {self.n_coef} samples, got {B.shape[0]}")
        return np.asarray(sp.linalg.splu(B).solve(np.asarray(values, dtype=float)))

    def refit(self, other: SplineBasis, coefs: np.ndarray) -> np.ndarray:
        """This basis' coefficients of `other`'s curve (exact when `other` is a sub-space of this
        basis, as from `coarser`): least squares on degree + 1 points per piece."""
        bp = self.breakpoints
        frac = np.linspace(0.0, 1.0, self.degree + 2)[None, :-1]
        x = np.unique(np.r_[(bp[:-1, None] + np.diff(bp)[:, None] * frac).ravel(), bp[-1]])
        B = sp.csc_matrix(self.design(x))
        rhs = other.design(x) @ np.asarray(coefs, dtype=float)
        return np.asarray(sp.linalg.splu(sp.csc_matrix(B.T @ B)).solve(np.asarray(B.T @ rhs)))

    def spline(self, coefs: np.ndarray) -> BSpline:
        return BSpline(self.knots, np.asarray(coefs, dtype=float), self.degree)


class QPSolution(NamedTuple):
    x: np.ndarray
    status: str  # "solved", "infeasible" (primal), or another clarabel status in lower case
    iterations: int
    solve_time_s: float


def solve_qp(
    P: sp.spmatrix,
    c: np.ndarray,
    *,
    A_eq: sp.spmatrix | None = None,
    b_eq: np.ndarray | None = None,
    A_in: sp.spmatrix | None = None,
    lo: np.ndarray | None = None,
    hi: np.ndarray | None = None,
    max_iter: int = 200,
) -> QPSolution:
    """min 1/2 x'Px + c'x  s.t.  A_eq x = b_eq,  lo <= A_in x <= hi  (infinite bounds dropped)."""
    n = len(c)
    blocks: list[sp.spmatrix] = []
    rhs: list[np.ndarray] = []
    cones = []
    if A_eq is not None and A_eq.shape[0]:
        blocks.append(sp.csr_matrix(A_eq))
        rhs.append(np.asarray(b_eq, dtype=float))
        cones.append(clarabel.ZeroConeT(A_eq.shape[0]))
    if A_in is not None and A_in.shape[0]:
        A_in = sp.csr_matrix(A_in)
        m = A_in.shape[0]
        hi = np.full(m, np.inf) if hi is None else np.asarray(hi, dtype=float)
        lo = np.full(m, -np.inf) if lo is None else np.asarray(lo, dtype=float)
        up, dn = np.isfinite(hi), np.isfinite(lo)
        rows = [A_in[up], -A_in[dn]]
        vals = [hi[up], -lo[dn]]
        count = int(up.sum() + dn.sum())
        if count:
            blocks.extend(rows)
            rhs.extend(vals)
            cones.append(clarabel.NonnegativeConeT(count))
    A = sp.vstack(blocks, format="csc") if blocks else sp.csc_matrix((0, n))
    b = np.concatenate(rhs) if rhs else np.zeros(0)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = max_iter
    P_upper = sp.csc_matrix(sp.triu(sp.csc_matrix(P), format="csc"))
    start = time.perf_counter()
    solution = clarabel.DefaultSolver(P_upper, np.asarray(c, dtype=float), sp.csc_matrix(A), b, cones, settings).solve()
    elapsed = time.perf_counter() - start
    status = str(solution.status)
    name = {"Solved": "solved", "AlmostSolved": "almost_solved", "PrimalInfeasible": "infeasible"}.get(
        status, status.lower()
    )
    return QPSolution(np.asarray(solution.x, dtype=float), name, int(solution.iterations), elapsed)
