"""Whole-clip refinement of q_c: a little orientation fidelity traded for the velocity limits.

The per-frame solver (joints.py) follows the human's bone rotations frame by frame. Near a
singular posture that asks for fast joint motion: with a hanging arm on a ZXZ-like shoulder
(Talos' arm_1 and arm_3 aligned) a small swing of the human arm past the pole turns the first
joint by up to pi in a few frames, far beyond a slow robot's velocity limit. Where the arm is
near the pole the turn buys almost no orientation, so a reference that takes its time there
loses little. For each chain whose per-frame solution moves a joint faster than `ratio` times
its velocity limit, this solves, over the frames around those (`window_s`) at once,

    min_Q  sum_t |r_t(q_t)|^2 + prior |q_t - q_T|^2 + w_lim |limit excess(q_t)|^2 + smooth |q_t+1 - q_t|^2
    s.t.   |q_t+1,j - q_t,j| <= ratio dt qd_max_j          for every joint j of the chain

(r_t: the weighted bone-orientation errors of joints.py, against the targets given: the
reference passes the low-passed per-frame solution's own link rotations, `own_rotations`, so the
refinement changes that solution as little as the bounds allow) by sequential quadratic programming from
the per-frame solution: each step linearises r_t (Gauss-Newton, Levenberg-damped) and solves the
sparse QP (block-tridiagonal Hessian, the velocity bounds linear and exact) with clarabel. The
first step makes the trajectory feasible; later ones keep it so (the bounds are convex) and are
accepted only if they lower the cost. The bound is each joint's own limit, so slow joints (wrists,
head) give way first; frames the robot can follow are untouched. It is a local solve from the
per-frame branches: deterministic, continuous, and it never takes a joint to another branch or to
its 2 pi twin (a branch switch the per-frame solve made is spread over the time the limits need).
"""

from __future__ import annotations

from typing import NamedTuple

import clarabel
import numpy as np
import pinocchio as pin
import scipy.sparse as sp

from bench.reference.chainkin import ChainKinematics
from bench.reference.joints import ChainTask, JointSolution, _excess


class VelocityTerms(NamedTuple):
    """Settings of the refinement (the same for every robot)."""

    # q_c's joints move at most this times their velocity limit between frames; a little under 1:
    # Algorithm 1 (bench.retime) doubles a frame interval whose speed is over the limit by 1e-9
    ratio: float = 0.95
    smooth: float = 3e-3  # rad^-2 on frame differences (as the per-frame solver's smoothness)
    iterations: int = 12
    rtol: float = 1e-3  # stop when a step lowers the cost by less than this fraction
    window_s: float = 1.0  # frames this close to a too-fast one are refined; the rest stay as they are


class ChainCost(NamedTuple):
    cost: float
    r: list  # per frame: residual vector
    J: list  # per frame: residual Jacobian [m, n] (None when not asked for)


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
    too_fast = np.any(velocity_ratio(Q[:, idx], dt, qd_max) > terms.ratio, axis=1)
    segments = _segments(too_fast, round(terms.window_s / dt))
    if len(Q) < 3 or not segments:
        return Q, 0
    data = model.createData()
    weights = (q_tpose[idx], dt * qd_max, lo, hi, terms, prior, limit_weight)
    Q = Q.copy()
    its = 0
    for a, b in segments:
        Q[a:b], n = _refine_segment(model, data, chain, rel, Q[a:b], a, weights, (a > 0, b < len(Q)))
        its += n
    return Q, its


def _segments(active: np.ndarray, pad: int) -> list[tuple[int, int]]:
    """[a, b) frame ranges around the too fast frame differences, `pad` frames wider
    each side (and one more: the frame at each inner end is held, joining the rest of the clip)."""
    T = len(active) + 1
    mask = np.zeros(T, bool)
    hit = np.flatnonzero(active)
    for t in hit:
        mask[max(0, t - pad - 1) : min(T, t + pad + 3)] = True
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(int), 0]))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _refine_segment(model, data, chain, rel, Q, t0: int, weights, held: tuple[bool, bool]) -> tuple[np.ndarray, int]:
    """SQP on the frames of Q (clip frames t0...), its first / last frame held if `held` says so."""
    terms, cap = weights[4], weights[1] * weights[4].ratio
    idx = chain.idx
    Q = Q.copy()
    T, n = len(Q), len(idx)
    D = sp.diags([-np.ones(T - 1), np.ones(T - 1)], [0, 1], shape=(T - 1, T)).tocsc()
    D = sp.kron(D, sp.eye(n)).tocsc()  # time-major unknowns: row (t, j) is q_t+1,j - q_t,j
    hold = [k for frame, h in zip((0, T - 1), held, strict=True) if h for k in range(frame * n, (frame + 1) * n)]
    A = sp.vstack([sp.csc_matrix((np.ones(len(hold)), (np.arange(len(hold)), hold)), shape=(len(hold), T * n)), D, -D])
    cones = [clarabel.ZeroConeT(len(hold)), clarabel.NonnegativeConeT(2 * D.shape[0])]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    current = _evaluate(model, data, chain, rel, Q, t0, weights, jacobian=True)
    feasible, lam, its = False, 1e-4, 0
    while its < terms.iterations:
        its += 1
        blocks, c, g = _normal_equations(Q[:, idx], current, weights)
        P = sp.triu(_hessian(blocks, c) + lam * sp.eye(T * n), format="csc")
        d = np.diff(Q[:, idx], axis=0)
        b = np.r_[np.zeros(len(hold)), (cap - d).ravel(), (cap + d).ravel()]
        sol = clarabel.DefaultSolver(P, g.ravel(), A, b, cones, settings).solve()
        dx = np.asarray(sol.x, float).reshape(T, n)
        if not np.all(np.isfinite(dx)):
            break
        trial = Q.copy()
        trial[:, idx] += dx
        new = _evaluate(model, data, chain, rel, trial, t0, weights, jacobian=False)
        if not feasible or new.cost < current.cost:
            done = feasible and current.cost - new.cost < terms.rtol * current.cost
            Q, feasible, lam = trial, True, max(lam / 3.0, 1e-9)
            if done:
                break
            current = _evaluate(model, data, chain, rel, Q, t0, weights, jacobian=True)
        else:
            lam *= 10.0
            if lam > 1e3:
                break
    return Q, its


def _evaluate(model, data, chain: ChainTask, rel, Q: np.ndarray, t0: int, weights, jacobian: bool) -> ChainCost:
    """The cost of the frames Q (clip frames t0...) and per frame its residual (and Jacobian), all
    frames at once (bench.reference.chainkin; `data` is not used, kept for the callers)."""
    q_t, _, lo, hi, terms, prior, limit_weight = weights
    idx = chain.idx
    frames = np.arange(t0, t0 + len(Q))
    res = ChainKinematics(model, chain).residual(Q, [rel[b.bone][frames] for b in chain.bones], jacobian)
    ex = _excess(Q[:, idx], lo, hi)
    d = Q[:, idx] - q_t
    diff = np.diff(Q[:, idx], axis=0)
    cost = float(np.sum(res.r**2)) + prior * float(np.sum(d**2)) + limit_weight * float(np.sum(ex**2))
    J = list(res.J) if jacobian else [None] * len(Q)
    return ChainCost(cost + terms.smooth * float(np.sum(diff**2)), list(res.r), J)


def _normal_equations(q: np.ndarray, current: ChainCost, weights) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Gauss-Newton model of the cost (halved): per-frame blocks [T, n, n], the curvature of
    the frame differences [T-1, n] and the gradient g [T, n]."""
    q_t, _, lo, hi, terms, prior, limit_weight = weights
    T, n = q.shape
    J, r = np.stack(current.J), np.stack(current.r)
    Jt = np.swapaxes(J, 1, 2)
    blocks = Jt @ J
    over = np.maximum(q - hi, 0.0) + np.minimum(q - lo, 0.0)
    blocks[:, np.arange(n), np.arange(n)] += prior + limit_weight * (over != 0)
    g = (Jt @ r[:, :, None])[:, :, 0] + prior * (q - q_t) + limit_weight * over
    diff = np.diff(q, axis=0)
    g[:-1] -= terms.smooth * diff
    g[1:] += terms.smooth * diff
    return blocks, np.full((T - 1, n), terms.smooth), g


def _hessian(blocks: np.ndarray, c: np.ndarray) -> sp.csc_matrix:
    """blockdiag(blocks) + D' diag(c) D (D: frame differences, time-major unknowns), sparse."""
    T, n, _ = blocks.shape
    D = sp.kron(sp.diags([-np.ones(T - 1), np.ones(T - 1)], [0, 1], shape=(T - 1, T)), sp.eye(n))
    diag = sp.bsr_array((blocks, np.arange(T), np.arange(T + 1)), shape=(T * n, T * n))  # one block a frame
    return (diag.tocsr() + D.T @ sp.diags(c.ravel()) @ D).tocsc()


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
    n_bones = max(1, sum(len(c.bones) for c in tasks))
    sq = np.zeros(len(Q))
    for chain in tasks:
        r = ChainKinematics(model, chain).residual(Q, [rel[b.bone] for b in chain.bones], jacobian=False).r
        sq += np.einsum("ij,ij->i", r, r)
    return np.sqrt(sq / n_bones)


def own_rotations(model: pin.Model, tasks: tuple[ChainTask, ...], Q: np.ndarray) -> dict[str, np.ndarray]:
    """{bone: [T, 3, 3]} the relative rotations the robot itself makes along Q: as targets (in place
    of the human's), the trajectory Q fits them exactly, so a refinement from Q changes its link
    orientations, each relative to its parent's, as little as the velocity bounds allow."""
    out = {}
    for chain in tasks:
        frames, _ = ChainKinematics(model, chain).rotations(Q)
        for b in chain.bones:
            Lb = frames[b.frame]
            if b.parent_frame < 0:
                out[b.bone] = Lb @ b.L_rest.T
            else:
                Lp_T = np.swapaxes(frames[b.parent_frame], 1, 2)
                out[b.bone] = b.Lp_rest_T.T @ Lp_T @ Lb @ b.L_rest.T
    return out
