"""Building blocks of the seed paper's eq. (1), one frame at a time.

    min_q ||q - q_c||^2 + sigma ||P(q) - P_c||^2   s.t.  q_min <= q <= q_max

`Keypoints` evaluates P(q) (frame positions in the pelvis frame) and its Jacobian with pinocchio;
`BoxQP` solves a dense, box-constrained convex QP with clarabel, keeping the solver (and its
sparsity structure) between calls; `gauss_newton_step` linearises P around q and returns the
step of the resulting QP; `FrameSolver` iterates those steps to the per-frame optimum, warm
started by the caller (the previous frame). Shared by methods/kinematic.py and
methods/sequential.py.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import clarabel
import numpy as np
import pinocchio as pin
import scipy.linalg
import scipy.sparse as sp

from bench.errors import BadInput


def frame_ids(model: pin.Model, names: Sequence[str]) -> list[int]:
    """pinocchio frame ids of `names` (BadInput for an unknown frame)."""
    ids = []
    for name in names:
        if not model.existFrame(name):
            raise BadInput(f"robot model has no frame {name!r}")
        ids.append(model.getFrameId(name))
    return ids


class Keypoints:
    """P(q): positions of some frames of a fixed-base model, stacked [K, 3], and dP/dq [3K, nv]."""

    def __init__(self, model: pin.Model, frames: Sequence[str]):
        if model.nq != model.nv:
            raise BadInput("Keypoints needs a model whose joints are all 1-DoF (nq == nv)")
        self.model = model
        self.data = model.createData()
        self.frames = tuple(frames)
        self.ids = frame_ids(model, frames)

    def positions(self, q: np.ndarray) -> np.ndarray:
        pin.forwardKinematics(self.model, self.data, q)
        return np.array([pin.updateFramePlacement(self.model, self.data, i).translation for i in self.ids])

    def positions_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)  # also runs forward kinematics
        pin.updateFramePlacements(model, data)
        P = np.array([data.oMf[i].translation for i in self.ids])
        J = np.vstack([pin.getFrameJacobian(model, data, i, pin.LOCAL_WORLD_ALIGNED)[:3] for i in self.ids])
        return P, J

    def trajectory(self, q: np.ndarray) -> np.ndarray:
        """P(q) for every row of q [T, nq] -> [T, K, 3]."""
        return np.array([self.positions(qi) for qi in np.asarray(q, dtype=float)])


class BoxQP:
    """min 1/2 x'Hx + g'x  s.t.  lb <= x <= ub, for a dense symmetric H >= 0 of fixed size n.

    One clarabel solver is built once; each `solve` updates H, g and the bounds in place.
    """

    def __init__(self, n: int):
        self.n = n
        upper = sp.csc_matrix(np.triu(np.ones((n, n))))
        self._rows = upper.indices.copy()
        self._cols = np.repeat(np.arange(n), np.diff(upper.indptr))
        A = sp.vstack([sp.eye(n), -sp.eye(n)]).tocsc()
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False  # keeps the data updatable (bounds may be +-inf-free only)
        settings.tol_gap_abs = 1e-10
        settings.tol_gap_rel = 1e-10
        settings.tol_feas = 1e-10
        self._solver = clarabel.DefaultSolver(
            upper, np.zeros(n), A, np.ones(2 * n), [clarabel.NonnegativeConeT(2 * n)], settings
        )
        self.iterations = 0

    def solve(self, H: np.ndarray, g: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
        if np.any(lb > ub):
            raise ValueError("BoxQP: lower bound above upper bound")
        self._solver.update(P=H[self._rows, self._cols], q=np.asarray(g, float), b=np.r_[ub, -lb])
        sol = self._solver.solve()
        self.iterations = int(sol.iterations)
        x = np.asarray(sol.x, dtype=float)
        if not np.all(np.isfinite(x)) or len(x) != self.n:
            raise RuntimeError(f"clarabel returned no solution ({sol.status})")
        return np.clip(x, lb, ub)  # interior-point solutions sit within ~1e-10 of the bounds


class StepTerms(NamedTuple):
    """The QP of one Gauss-Newton step in dq: min 1/2 dq'H dq + g'dq, lb <= dq <= ub."""

    H: np.ndarray
    g: np.ndarray
    lb: np.ndarray
    ub: np.ndarray


def step_terms(
    q: np.ndarray,
    q_ref: np.ndarray,
    P: np.ndarray,
    J: np.ndarray,
    P_ref: np.ndarray,
    sigma: float,
    q_min: np.ndarray,
    q_max: np.ndarray,
    damping: float = 0.0,
    joint_weight: np.ndarray | float = 1.0,
) -> StepTerms:
    """Linearise eq. (1) at q: P(q + dq) ~ P + J dq. Cost ||q + dq - q_ref||^2_W +
    sigma ||P + J dq - P_ref||^2 + damping ||dq||^2 (times 1/2 after dividing by 2)."""
    w = np.broadcast_to(np.asarray(joint_weight, float), q.shape)
    e = np.asarray(P - P_ref, float).reshape(-1)
    H = np.diag(w + damping) + sigma * (J.T @ J)
    g = w * (q - q_ref) + sigma * (J.T @ e)
    return StepTerms(H, g, q_min - q, q_max - q)


def gauss_newton_step(qp: BoxQP, terms: StepTerms, shortcut: bool = True) -> np.ndarray:
    """The box-constrained Gauss-Newton step dq.

    The QP is convex, so any point meeting its KKT conditions is its solution. Two cheap guesses
    are checked first: the unconstrained minimiser -H^-1 g (no bound active: most frames), then
    the same with the bounds it crosses held active (the free part re-solved, the multipliers'
    signs checked). Only when both fail does clarabel solve the box QP. `shortcut=False` always
    calls clarabel."""
    if shortcut:
        H, g, lb, ub = terms
        dq = unconstrained_step(terms)
        low, high = dq < lb, dq > ub
        if not (low.any() or high.any()):
            return dq
        x = np.where(low, lb, np.where(high, ub, 0.0))
        free = ~(low | high)
        if free.any():
            x[free] = -scipy.linalg.solve(
                H[np.ix_(free, free)], g[free] + H[np.ix_(free, ~free)] @ x[~free], assume_a="pos", check_finite=False
            )
        grad = H @ x + g
        if (
            np.all(x[free] >= lb[free])
            and np.all(x[free] <= ub[free])
            and np.all(grad[low] >= 0.0)
            and np.all(grad[high] <= 0.0)
        ):
            return x
    return qp.solve(terms.H, terms.g, terms.lb, terms.ub)


def unconstrained_step(terms: StepTerms) -> np.ndarray:
    """Closed form of the same step without bounds: dq = -H^-1 g."""
    return -scipy.linalg.solve(terms.H, terms.g, assume_a="pos", check_finite=False)


class FrameResult(NamedTuple):
    q: np.ndarray
    iterations: int
    cost: float


class FrameSolver:
    """Eq. (1) at one frame: Gauss-Newton on the keypoint term, a box QP per step.

    The joint term is quadratic already, so each step is exact in it; with a warm start from the
    previous frame two or three steps reach |dq| < tol.
    """

    def __init__(
        self,
        model: pin.Model,
        keypoint_frames: Sequence[str],
        q_min: np.ndarray,
        q_max: np.ndarray,
        sigma: float,
        damping: float = 1e-6,
    ):
        self.kp = Keypoints(model, keypoint_frames)
        self.qp = BoxQP(model.nv)
        self.q_min = np.asarray(q_min, float)
        self.q_max = np.asarray(q_max, float)
        self.sigma = float(sigma)
        self.damping = float(damping)

    def cost(self, q: np.ndarray, q_ref: np.ndarray, P_ref: np.ndarray) -> float:
        d = q - q_ref
        e = self.kp.positions(q) - P_ref
        return float(d @ d + self.sigma * np.sum(e * e))

    def solve(
        self,
        q_ref: np.ndarray,
        P_ref: np.ndarray,
        q0: np.ndarray,
        max_iterations: int = 10,
        tol: float = 1e-6,
    ) -> FrameResult:
        q = np.clip(np.asarray(q0, float), self.q_min, self.q_max)
        cost = self.cost(q, q_ref, P_ref)
        it = 0
        while it < max_iterations:
            it += 1
            P, J = self.kp.positions_and_jacobian(q)
            terms = step_terms(q, q_ref, P, J, P_ref, self.sigma, self.q_min, self.q_max, self.damping)
            dq = gauss_newton_step(self.qp, terms)
            for _ in range(6):  # backtrack only where the linearisation overshoots (rare)
                q_new = np.clip(q + dq, self.q_min, self.q_max)
                new_cost = self.cost(q_new, q_ref, P_ref)
                if new_cost <= cost + 1e-12:
                    break
                dq = 0.5 * dq
            else:
                break
            q, cost = q_new, new_cost
            if np.max(np.abs(dq)) < tol:
                break
        return FrameResult(q, it, cost)


def box_spline(times: np.ndarray, q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray, refine: int = 4):
    """A C2 cubic B-spline through (nearly through) the samples that never leaves the box.

    An interpolating cubic overshoots between samples that sit on a limit. This one has the
    frames as knots and its control points inside [q_min, q_max], so by the convex-hull property
    the whole curve stays inside. Control points start as the samples at the Greville abscissae
    (Schoenberg's spline) and are corrected `refine` times towards interpolation, each time clipped
    to the box; it starts at q[0] and ends at q[-1] exactly. Returns a scipy BSpline.
    """
    from scipy.interpolate import BSpline

    times = np.asarray(times, float)
    q = np.asarray(q, float)
    k = 3
    knots = np.r_[[times[0]] * k, times, [times[-1]] * k]
    greville = np.array([knots[i + 1 : i + k + 1].mean() for i in range(len(knots) - k - 1)])

    def at_greville(values: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(greville, times, values[:, j]) for j in range(values.shape[1])])

    c = np.clip(at_greville(q), q_min, q_max)
    spline = BSpline(knots, c, k)
    for _ in range(refine):
        c = np.clip(c + at_greville(q - spline(times)), q_min, q_max)
        spline = BSpline(knots, c, k)
    return spline
