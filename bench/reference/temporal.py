"""Whole-clip refinement of q_c: a little orientation fidelity traded for the velocity limits.

The per-frame solver (joints.py) follows the human's bone rotations frame by frame. Near a
singular posture that asks for fast joint motion: with a hanging arm on a ZXZ-like shoulder
(Talos' arm_1 and arm_3 aligned) a small swing of the human arm past the pole turns the first
joint by up to pi in a few frames, far beyond a slow robot's velocity limit. Where the arm is
near the pole the turn buys almost no orientation, so a reference that takes its time there
loses little. For each chain whose per-frame solution leaves `velocity_ratio` of the velocity
limits, this solves, over all frames at once,

    min_Q  sum_t |r_t(q_t)|^2 + prior |q_t - q_T|^2 + w_lim |limit excess(q_t)|^2
         + sum_t smooth |q_t+1 - q_t|^2 + w_vel sum_j max(0, |q_t+1,j - q_t,j| / (dt qd_max_j) - rho)^2

(r_t: the weighted bone-orientation errors of joints.py) by Levenberg-Marquardt from the per-frame
solution. The velocity term is a hinge on each joint's velocity ratio: it costs nothing where the
robot can follow (slow clips, fast robots are untouched) and, beyond rho, weighs a joint's speed
against its own limit, so slow joints (wrists, head) give way first. Each Gauss-Newton system is
block-tridiagonal (frames coupled only to their neighbours): a banded Cholesky solve
(scipy.linalg.solveh_banded), O(T n^3). It is a local descent from the per-frame branches:
deterministic, continuous, and it never takes a joint to another branch or its 2 pi twin.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin
import scipy.linalg

from bench.reference.joints import ChainTask, JointSolution, _excess, _residual


class VelocityTerms(NamedTuple):
    """Weights of the refinement (defaults for every robot; `[retarget.velocity]` overrides)."""

    ratio: float = 1.0  # rho: velocity ratio |qd| / qd_max the hinge starts at
    weight: float = 0.01  # w_vel: one velocity ratio over rho costs as 0.1 rad of bone error
    smooth: float = 3e-3  # rad^-2 on frame differences (as the per-frame solver's smoothness)
    iterations: int = 30
    tol: float = 1e-4  # stop when max |dq| < tol (rad)
    rtol: float = 1e-3  # or when a step lowers the cost by less than this fraction
    window_s: float = 1.0  # frames this close to a too-fast one are refined; the rest stay as they are


class ChainCost(NamedTuple):
    cost: float
    r: list  # per frame: residual vector
    J: list  # per frame: residual Jacobian [m, n]


def velocity_ratio(q: np.ndarray, dt: float, qd_max: np.ndarray) -> np.ndarray:
    """|q_t+1 - q_t| / (dt qd_max) [T-1, n]."""
    return np.abs(np.diff(q, axis=0)) / (dt * qd_max)


def refine_chain(
    model: pin.Model,
    chain: ChainTask,
    rel: dict[str, np.ndarray],
    Q: np.ndarray,
    q_tpose: np.ndarray,
    dt: float,
    qd_max: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    terms: VelocityTerms | None = None,
    prior: float = 1e-5,
    limit_weight: float = 0.1,
) -> tuple[np.ndarray, int]:
    """Q [T, nq] with this chain's columns refined (the others as given); returns (Q, iterations).

    qd_max, lo, hi: the chain's joints' limits. Unchanged if no frame leaves `terms.ratio`."""
    terms = terms or VelocityTerms()
    idx = chain.idx
    if len(Q) < 3:
        return Q, 0
    data = model.createData()
    weights = (q_tpose[idx], dt * qd_max, lo, hi, terms, prior, limit_weight)
    Q = Q.copy()
    its = 0
    for a, b in _segments(velocity_ratio(Q[:, idx], dt, qd_max) > terms.ratio, round(terms.window_s / dt)):
        Q[a:b], n = _refine_segment(model, data, chain, rel, Q[a:b], a, weights, (a > 0, b < len(Q)))
        its += n
    return Q, its


def _segments(active: np.ndarray, pad: int) -> list[tuple[int, int]]:
    """[a, b) frame ranges around the frame differences where the hinge acts, `pad` frames wider
    each side (and one more: the frame at each inner end is held, joining the rest of the clip)."""
    T = len(active) + 1
    mask = np.zeros(T, bool)
    hit = np.flatnonzero(active)
    for t in hit:
        mask[max(0, t - pad - 1) : min(T, t + pad + 3)] = True
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(int), 0]))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _refine_segment(model, data, chain, rel, Q, t0: int, weights, held: tuple[bool, bool]) -> tuple[np.ndarray, int]:
    """Levenberg-Marquardt on the frames of Q (clip frames t0...), its first / last frame held if
    `held` says so."""
    terms = weights[4]
    idx = chain.idx
    Q = Q.copy()
    n = len(idx)
    current = _evaluate(model, data, chain, rel, Q, t0, weights, jacobian=True)
    lam = 1e-2  # the hinge's active set moves at the first steps: start cautious
    its = 0
    while its < terms.iterations:
        its += 1
        H, g = _normal_equations(Q[:, idx], current, weights)
        H[-1] += lam
        for frame, hold in zip((0, len(Q) - 1), held, strict=True):
            if hold:
                H[-1, frame * n : (frame + 1) * n] += 1e9
        dx = -scipy.linalg.solveh_banded(H, g.ravel(), check_finite=False).reshape(len(Q), n)
        dx[[0, -1]] *= ~np.array(held)[:, None]
        step = float(np.max(np.abs(dx)))
        if step > 0.5:
            dx *= 0.5 / step
        trial = Q.copy()
        trial[:, idx] += dx
        new = _evaluate(model, data, chain, rel, trial, t0, weights, jacobian=False)
        if new.cost < current.cost:
            done = step < terms.tol or current.cost - new.cost < terms.rtol * current.cost
            Q, lam = trial, max(lam / 3.0, 1e-9)
            if done:
                break
            current = _evaluate(model, data, chain, rel, Q, t0, weights, jacobian=True)
        else:
            lam *= 10.0
            if lam > 1e4:
                break
    return Q, its


def _evaluate(model, data, chain: ChainTask, rel, Q: np.ndarray, t0: int, weights, jacobian: bool) -> ChainCost:
    q_t, scale, lo, hi, terms, prior, limit_weight = weights
    idx = chain.idx
    rs, Js = [], []
    cost = 0.0
    for t in range(len(Q)):
        if jacobian:
            pin.computeJointJacobians(model, data, Q[t])
        else:
            pin.forwardKinematics(model, data, Q[t])
        r, J = _residual(model, data, chain, rel, t0 + t, jacobian=jacobian)
        rs.append(r)
        Js.append(J)
        ex = _excess(Q[t, idx], lo, hi)
        d = Q[t, idx] - q_t
        cost += float(r @ r) + prior * float(d @ d) + limit_weight * float(ex @ ex)
    diff = np.diff(Q[:, idx], axis=0)
    hinge = (np.abs(diff) / scale - terms.ratio).clip(min=0.0)
    cost += terms.smooth * float(np.sum(diff**2)) + terms.weight * float(np.sum(hinge**2))
    return ChainCost(cost, rs, Js)


def _normal_equations(q: np.ndarray, current: ChainCost, weights) -> tuple[np.ndarray, np.ndarray]:
    """The Gauss-Newton system in upper banded form (n + 1 rows, time-major unknowns) and g [T, n]."""
    q_t, scale, lo, hi, terms, prior, limit_weight = weights
    T, n = q.shape
    ab = np.zeros((n + 1, T * n))
    g = np.empty((T, n))
    for t in range(T):
        J, r = current.J[t], current.r[t]
        A = J.T @ J
        over = np.maximum(q[t] - hi, 0.0) + np.minimum(q[t] - lo, 0.0)
        A[np.diag_indices(n)] += prior + limit_weight * (over != 0)
        g[t] = J.T @ r + prior * (q[t] - q_t) + limit_weight * over
        for k in range(n):  # column t n + k holds A[a, k] for a <= k at row n + a - k
            ab[n - k :, t * n + k] = A[: k + 1, k]
    diff = np.diff(q, axis=0)  # [T-1, n]
    v = diff / scale
    active = np.abs(v) > terms.ratio
    c = terms.smooth + terms.weight * active / scale**2  # curvature of the difference terms
    grad = terms.smooth * diff + terms.weight * np.sign(v) * (np.abs(v) - terms.ratio).clip(min=0.0) / scale
    ab[n, : (T - 1) * n] += c.ravel()
    ab[n, n:] += c.ravel()
    ab[0, n:] = -c.ravel()  # q_t,j with q_t+1,j: n columns apart
    g[:-1] -= grad
    g[1:] += grad
    return ab, g


def refine_joints(
    model: pin.Model,
    tasks: tuple[ChainTask, ...],
    rel: dict[str, np.ndarray],
    solution: JointSolution,
    q_tpose: np.ndarray,
    dt: float,
    limits,
    terms: VelocityTerms | None = None,
) -> JointSolution:
    """The per-frame solution with each chain refined in order (parents first, so a child's
    targets use its parent's refined pose); residual recomputed, branch switches kept."""
    terms = terms or VelocityTerms()
    Q = solution.q
    total = solution.iterations
    for chain in tasks:
        idx = chain.idx
        Q, its = refine_chain(
            model, chain, rel, Q, q_tpose, dt, limits.qd_max[idx], limits.q_min[idx], limits.q_max[idx], terms
        )
        total += its
    if Q is solution.q:
        return solution
    return JointSolution(Q, orientation_residual(model, tasks, rel, Q), total, solution.branch_switches)


def orientation_residual(model: pin.Model, tasks: tuple[ChainTask, ...], rel, Q: np.ndarray) -> np.ndarray:
    """[T] RMS bone-orientation error (rad, weighted) of q_c, as JointSolution.residual_rad."""
    data = model.createData()
    n_bones = max(1, sum(len(c.bones) for c in tasks))
    out = np.empty(len(Q))
    for t in range(len(Q)):
        pin.forwardKinematics(model, data, Q[t])
        sq = 0.0
        for chain in tasks:
            r, _ = _residual(model, data, chain, rel, t, jacobian=False)
            sq += float(r @ r)
        out[t] = np.sqrt(sq / n_bones)
    return out
