"""Uniform clamped B-splines q(t) = Q_B B(t) (the seed's eq. 21-24) and their banded normal equations.

The coefficients of a J-joint spline are a [n_coef, J] array C; q(t) = sum_i B_i(t) C[i]. With
clamped knots (k + 1 repeated at each end) and degree k = 4, fixing C[0] = C[1] = C[2] = q0 gives
q = q0, qd = 0, qdd = 0 at the start (likewise the last three at the end): the boundary conditions of
eq. (3) hold exactly by construction.

Each time t in knot interval m touches the k + 1 coefficients m .. m + k. Ordering the unknowns
coefficient-major (x[i * J + j] = C[i, j]) makes every Gauss-Newton normal matrix banded with
half-bandwidth (k + 1) * J - 1; `BandAssembler` scatters per-interval dense blocks into LAPACK
upper band storage for `scipy.linalg.cholesky_banded`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import BSpline

DEGREE = 4
N_FIXED = 3  # coefficients fixed at each end by q = q0, qd = qdd = 0


def uniform_knots(duration: float, spacing: float, k: int = DEGREE) -> np.ndarray:
    """Clamped knots on [0, duration], interior spacing as close to `spacing` as divides it."""
    if duration <= 0 or spacing <= 0:
        raise ValueError("duration and knot spacing must be positive")
    m = max(1, int(np.ceil(duration / spacing - 1e-9)))
    inner = np.linspace(0.0, duration, m + 1)
    return np.concatenate([np.zeros(k), inner, np.full(k, duration)])


def n_coefficients(knots: np.ndarray, k: int = DEGREE) -> int:
    return len(knots) - k - 1


def n_intervals(knots: np.ndarray, k: int = DEGREE) -> int:
    return len(knots) - 2 * k - 1


class Basis(NamedTuple):
    """The k + 1 non-zero basis functions at each time: coefficients span[n] .. span[n] + k."""

    times: np.ndarray  # [n]
    span: np.ndarray  # [n] first coefficient index (= knot interval index)
    b: np.ndarray  # [n, k+1] B(t)
    bd: np.ndarray  # [n, k+1] dB/dt
    bdd: np.ndarray  # [n, k+1] d2B/dt2
    matrices: tuple[sp.csr_array, sp.csr_array, sp.csr_array]  # the same as sparse [n, n_coef]


def _derivative_operator(t: np.ndarray, k: int) -> sp.csr_array:
    """D with (D @ C) the coefficients of the derivative spline on t[1:-1] (degree k - 1):
    D[i] = k / (t[i+k+1] - t[i+1]) (e_{i+1} - e_i), sparse (scipy's derivative of the identity
    spline is dense, O(n_coef^2))."""
    nc = len(t) - k - 1
    i = np.arange(nc - 1)
    a = k / (t[i + k + 1] - t[i + 1])
    rows, cols = np.concatenate([i, i]), np.concatenate([i, i + 1])
    return sp.csr_array((np.concatenate([-a, a]), (rows, cols)), shape=(nc - 1, nc))


def basis(knots: np.ndarray, times: np.ndarray, k: int = DEGREE) -> Basis:
    """Values and first two derivatives of the basis at `times` (scipy design matrices of the
    spline and of its derivative splines, chained with the sparse derivative operators)."""
    times = np.clip(np.asarray(times, dtype=float), knots[k], knots[-k - 1])
    mats = [BSpline.design_matrix(times, knots, k)]
    t, op = knots, None
    for nu in (1, 2):
        d = _derivative_operator(t, k - nu + 1)
        op = d if op is None else d @ op
        t = t[1:-1]
        mats.append(sp.csr_array(BSpline.design_matrix(times, t, k - nu) @ op))
    span = spans(knots, times, k)
    return Basis(times, span, *(local_values(mat, span, k) for mat in mats), tuple(mats))


def spans(knots: np.ndarray, times: np.ndarray, k: int = DEGREE) -> np.ndarray:
    """The knot interval of each time = the first of the k + 1 coefficients whose basis functions
    are non-zero there."""
    return np.clip(np.searchsorted(knots, times, side="right") - k - 1, 0, n_intervals(knots, k) - 1)


def local_values(design, span: np.ndarray, k: int = DEGREE) -> np.ndarray:
    """The k + 1 non-zero entries of each row of a sparse design matrix [n, n_coef], in coefficient
    order from `span` on: [n, k + 1] (the banded form the per-interval blocks are built from)."""
    coo = sp.coo_array(design)
    loc = np.zeros((coo.shape[0], k + 1))
    off = coo.col - span[coo.row]
    keep = (off >= 0) & (off <= k)
    np.add.at(loc, (coo.row[keep], off[keep]), coo.data[keep])
    return loc


def derivative_coefficients(knots: np.ndarray, k: int = DEGREE) -> tuple[np.ndarray, np.ndarray]:
    """qd(t) is a degree k-1 B-spline whose coefficients are D @ C, D[i] = a_i (e_{i+1} - e_i) with
    a_i = k / (t_{i+k+1} - t_{i+1}) (scipy's derivative spline of the identity). Returns a [n_coef-1]
    and the derivative spline's knots. By the convex-hull property, |D @ C| <= v bounds |qd(t)|
    everywhere."""
    d = _derivative_operator(knots, k)  # tests/test_bspline.py checks it against scipy's derivative
    return d.diagonal(1).copy(), knots[1:-1]


def evaluate(bas: Basis, coefs: np.ndarray, nu: int = 0) -> np.ndarray:
    """q (nu=0), qd (1) or qdd (2) at the basis' times: [n, J]."""
    return bas.matrices[nu] @ coefs


def rest_coefficients(coefs_free: np.ndarray, q_start: np.ndarray, q_end: np.ndarray) -> np.ndarray:
    """Full [n_coef, J] coefficients: the free interior ones between three fixed at each end."""
    j = len(q_start)
    return np.concatenate([np.tile(q_start, (N_FIXED, 1)), coefs_free.reshape(-1, j), np.tile(q_end, (N_FIXED, 1))])


def spline(knots: np.ndarray, coefs: np.ndarray, k: int = DEGREE) -> BSpline:
    return BSpline(knots, coefs, k, extrapolate=False)


class BandAssembler:
    """Sums of per-interval blocks as one symmetric banded matrix over all n_coef * J unknowns
    (coefficient-major), in LAPACK lower band storage ab[d, c] = A[c + d, c] for cholesky_banded.

    Interval m's block covers unknowns m J .. m J + (k+1) J - 1: it is first gathered into its own
    local band [u + 1, (k+1) J], which lands on the columns m J .. of ab. Intervals m and m + k + 1
    never overlap, so the intervals of one phase (m mod k+1) are added with one slice (all intervals)
    or one duplicate-free fancy index (a subset). Block layouts: "rsab" [.., k+1, k+1, J, J]
    (kron(B B^T, A)), "rasb" [.., (k+1)J, (k+1)J] (outer products of coefficient-major rows) and
    "rsa" [.., k+1, k+1, J] (blocks diagonal in the joints)."""

    def __init__(self, n_coef: int, n_joints: int, k: int = DEGREE):
        self.n_coef, self.j, self.k = n_coef, n_joints, k
        self.w = (k + 1) * n_joints  # block width
        self.u = self.w - 1  # half-bandwidth
        self.n = n_coef * n_joints
        self.m_int = n_coef - k
        j, kp, w = n_joints, k + 1, self.w
        d, cl = np.meshgrid(np.arange(self.u + 1), np.arange(w), indexing="ij")
        rl = cl + d  # local row of each local-band entry; >= w is outside the block
        inside = rl < w
        rl = np.where(inside, rl, 0)
        r, a, s_, b = rl // j, rl % j, cl // j, cl % j
        self._gather = {}
        for name, flat, size in (
            ("rasb", rl * w + cl, w * w),
            ("rsab", ((r * kp + s_) * j + a) * j + b, w * w),
            ("rsa", ((r * kp + s_) * j + a), kp * kp * j),
        ):
            ok = inside if name != "rsa" else inside & (a == b)
            self._gather[name] = (np.where(ok, flat, size).reshape(-1), size)

    def zeros(self) -> np.ndarray:
        return np.zeros((self.u + 1, self.n))

    def add(self, ab: np.ndarray, blocks: np.ndarray, layout: str, intervals: np.ndarray | None = None) -> None:
        """ab += blocks (one per interval in `intervals`, default all), read in `layout`."""
        idx, size = self._gather[layout]
        nb = len(blocks)
        padded = np.zeros((nb, size + 1))
        padded[:, :size] = blocks.reshape(nb, -1)
        local = padded[:, idx].reshape(nb, self.u + 1, self.w)
        kp, j, w = self.k + 1, self.j, self.w
        if intervals is None:
            for p in range(kp):
                part = local[p::kp]
                if len(part):
                    ab[:, p * j : p * j + len(part) * w] += part.transpose(1, 0, 2).reshape(self.u + 1, -1)
            return
        phase = intervals % kp
        for p in range(kp):
            rows = np.flatnonzero(phase == p)
            if len(rows):
                cols = (intervals[rows, None] * j + np.arange(w)[None, :]).reshape(-1)
                ab[:, cols] += local[rows].transpose(1, 0, 2).reshape(self.u + 1, -1)

    def kron_weights(self, span: np.ndarray, b: np.ndarray) -> list[sp.csr_array]:
        """The sparse [n_coef, n] products B_n[i] B_n[i + delta] of add_kron, one per delta: a
        fixed sample grid can build them once."""
        n, kp = b.shape
        rows = np.arange(n)
        out = []
        for delta in range(kp):
            r = np.arange(kp - delta)
            w = (b[:, : kp - delta] * b[:, delta:]).reshape(-1)
            coef = (span[:, None] + r[None, :]).reshape(-1)
            out.append(sp.csr_array((w, (coef, np.repeat(rows, kp - delta))), shape=(self.n_coef, n)))
        return out

    def add_kron(
        self, ab: np.ndarray, span: np.ndarray, b: np.ndarray, mats: np.ndarray, weights: list | None = None
    ) -> None:
        """ab += sum_n kron(b_n b_n^T, mats_n) (mats_n [J, J] symmetric), straight into the band.

        The entry between coefficients i and i + delta is sum_n B_n[i] B_n[i + delta] mats_n: for each
        delta one sparse [n_coef, n] x [n, J*J] product; each band entry comes from exactly one
        (delta, joint pair), so one duplicate-free fancy add writes them all."""
        n, kp = b.shape
        j = self.j
        if not hasattr(self, "_kron_idx"):
            self._kron_idx = []
            for delta in range(kp):
                a, bb = np.meshgrid(np.arange(j), np.arange(j), indexing="ij")
                d = delta * j + bb - a
                ok = (d >= 0) & (d <= self.u)
                cols = np.arange(self.n_coef)[:, None] * j + a[ok][None, :]
                flat = d[ok][None, :] * self.n + cols
                keep = cols < self.n  # row (i + delta) must exist too
                keep &= (np.arange(self.n_coef)[:, None] + delta) < self.n_coef
                # precomputed: which entries of P[:, sel] (flattened) land where in ab
                self._kron_idx.append((np.flatnonzero(ok.reshape(-1)), flat[keep], np.flatnonzero(keep)))
        flat_ab = ab.reshape(-1)
        mflat = mats.reshape(n, j * j)
        if weights is None:
            weights = self.kron_weights(span, b)
        for delta in range(kp):
            P = weights[delta] @ mflat  # [n_coef, J*J]
            sel, dest, src = self._kron_idx[delta]
            flat_ab[dest] += P[:, sel].reshape(-1)[src]

    def add_kron_diag(self, ab: np.ndarray, span: np.ndarray, b: np.ndarray, weights: np.ndarray) -> None:
        """ab += sum_n kron(b_n b_n^T, diag(weights_n)), weights [n, J]: the same sparse products
        as add_kron, only the joint-diagonal entries."""
        n, kp = b.shape
        j = self.j
        rows = np.arange(n)
        for delta in range(kp):
            r = np.arange(kp - delta)
            w = (b[:, : kp - delta] * b[:, delta:]).reshape(-1)
            coef = (span[:, None] + r[None, :]).reshape(-1)
            W = sp.csr_array((w, (coef, np.repeat(rows, kp - delta))), shape=(self.n_coef, n))
            P = (W @ weights).reshape(-1)  # entry (i, a) couples (i, a) with (i + delta, a)
            m = self.n - delta * j
            ab[delta * j, :m] += P[:m]

    def free(self, ab: np.ndarray, n_fixed: int = N_FIXED) -> np.ndarray:
        """The band over the unknowns without the first and last n_fixed coefficients (in lower
        storage a column's entries lie at or below it: slice the columns, drop what falls off)."""
        nf = n_fixed * self.j
        out = np.ascontiguousarray(ab[:, nf:-nf])
        for d in range(1, self.u + 1):
            out[d, out.shape[1] - d :] = 0.0
        return out


def grouped_products(span: np.ndarray, left: np.ndarray, right: np.ndarray, m_int: int) -> np.ndarray:
    """Sum over the samples n of each knot interval of outer(left[n], right[n]): [m_int, X, Y]."""
    out = np.zeros((m_int, left.shape[1], right.shape[1]))
    intervals, sums = grouped_products_compact(span, left, right)
    out[intervals] = sums
    return out


def grouped_products_compact(span: np.ndarray, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The same sums for the intervals that hold samples only: (intervals, [len, X, Y]).

    Samples are sorted by interval and padded, then one batched matrix product does the sums."""
    intervals, inverse, counts = np.unique(span, return_inverse=True, return_counts=True)
    n = len(span)
    if n == 0:
        return intervals, np.zeros((0, left.shape[1], right.shape[1]))
    order = np.argsort(inverse, kind="stable")
    grp = inverse[order]
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.arange(n) - starts[grp]
    r = int(counts.max())
    lp = np.zeros((len(intervals), r, left.shape[1]))
    rp = np.zeros((len(intervals), r, right.shape[1]))
    lp[grp, slot] = left[order]
    rp[grp, slot] = right[order]
    return intervals, np.matmul(lp.transpose(0, 2, 1), rp)


def kron_blocks(span: np.ndarray, b1: np.ndarray, b2: np.ndarray, mats: np.ndarray, m_int: int) -> np.ndarray:
    """Per-interval sums of kron(b1_n b2_n^T, mats_n) in "rsab" layout [m_int, k+1, k+1, J, J].

    b1, b2: [n, k+1] basis rows, mats: [n, J, J] (e.g. Jp^T Jp of the keypoint term). Grouped by
    interval with one batched product, never [n, (k+1)J, (k+1)J] per-sample blocks."""
    n, kp1 = b1.shape
    j = mats.shape[1]
    bb = (b1[:, :, None] * b2[:, None, :]).reshape(n, -1)
    return grouped_products(span, bb, mats.reshape(n, -1), m_int).reshape(m_int, kp1, kp1, j, j)


def diag_blocks(span: np.ndarray, b1: np.ndarray, b2: np.ndarray, weights: np.ndarray, m_int: int) -> np.ndarray:
    """Per-interval sums of kron(b1_n b2_n^T, diag(weights_n)), weights [n, J], in "rsa" layout
    [m_int, k+1, k+1, J]."""
    n, kp1 = b1.shape
    bb = (b1[:, :, None] * b2[:, None, :]).reshape(n, -1)
    return grouped_products(span, bb, weights, m_int).reshape(m_int, kp1, kp1, weights.shape[1])
