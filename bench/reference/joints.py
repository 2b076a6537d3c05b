"""q_c: robot joint angles whose links turn, relative to their parents, as the human's bones do.

For a human bone b bound to robot frame L_b, with anatomical rotation Rel_b(t) relative to its
nearest bound ancestor (anatomy.py; identity in the T-pose), the robot frame's target is

    R_b*(q, t) = Phi_p(q) Rel_b(t) L_b(q_T),   Phi_p(q) = L_p(q) L_p(q_T)^T

where q_T is the robot's T-pose and L_p the ancestor's frame (the pelvis: Phi = I). Each chain's
joints minimise sum_b w_b |log3(R_b*^T L_b(q))|^2 by damped Gauss-Newton (Levenberg-Marquardt)
on pinocchio's frame Jacobians, chains in order (the parent chain is solved first, so a child's
target uses the robot's own parent pose). Warm started from the previous frame, damped, with a
faint pull towards the T-pose so that redundant directions at singular postures (a straight or
hanging arm) do not drift. Joint limits are not imposed (q_c is the human's target); a soft
penalty only picks, among IK solutions that fit the human about equally, the one within them.

Solved frame after frame that is one small LM per frame and chain, most of the reference's cost.
`solve_joints(coarse=N)` reaches the same frames (to AGREE_RAD, the same branch switches) with
most frames solved together: the chain tracked over every N-th frame and interpolated, then
relaxed over the whole clip at once (Gauss-Newton on every frame's condition, the smoothness
coupling solved exactly front to back), each relaxed frame checked against what the
frame-by-frame LM would make of it, and followed frame by frame wherever it would not agree
(bench/reference/chainkin.py evaluates many frames in one go).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from bench.reference.chainkin import ChainKinematics
from bench.reference.spec import RetargetSpec


class BoneTask(NamedTuple):
    bone: str
    frame: int
    parent_frame: int  # -1: the pelvis (model root)
    L_rest: np.ndarray  # frame rotation at the T-pose
    Lp_rest_T: np.ndarray  # parent frame rotation at the T-pose, transposed
    weight: float


class ChainTask(NamedTuple):
    name: str
    idx: np.ndarray  # joint indices in q (model.nq order, 1-DoF joints)
    bones: tuple[BoneTask, ...]


class JointSolution(NamedTuple):
    q: np.ndarray  # [T, J]
    residual_rad: np.ndarray  # [T] RMS orientation error over the bones
    iterations: int  # LM steps, per frame (a step of many frames at once counts once for each)
    branch_switches: int = 0  # chain solves that moved to another IK branch (a jump in q_c)


def effective_parent(bone: str, bound: set[str]) -> str | None:
    """Nearest anatomical ancestor of `bone` bound to a robot frame (None: the pelvis)."""
    from bench.reference.anatomy import BONE_BY_NAME

    parent = BONE_BY_NAME[bone].parent
    while parent is not None and parent not in bound:
        parent = BONE_BY_NAME[parent].parent
    return parent


def chain_tasks(model: pin.Model, spec: RetargetSpec, q_tpose: np.ndarray) -> tuple[ChainTask, ...]:
    from bench.ik import frame_ids

    data = model.createData()
    pin.framesForwardKinematics(model, data, q_tpose)
    bound = spec.bone_frames
    tasks = []
    for chain in spec.chains:
        idx = np.array([model.joints[model.getJointId(j)].idx_q for j in chain.joints])
        bones = []
        for bone, frame, weight in chain.bones:
            (fid,) = frame_ids(model, [frame])
            parent = effective_parent(bone, set(bound))
            pid = -1 if parent is None else frame_ids(model, [bound[parent]])[0]
            Lp = np.eye(3) if pid < 0 else data.oMf[pid].rotation
            bones.append(BoneTask(bone, fid, pid, data.oMf[fid].rotation.copy(), Lp.T.copy(), weight))
        tasks.append(ChainTask(chain.name, idx, tuple(bones)))
    return tuple(tasks)


def solve_joints(
    model: pin.Model,
    tasks: tuple[ChainTask, ...],
    rel: dict[str, np.ndarray],
    q_tpose: np.ndarray,
    q_init: np.ndarray | None = None,
    q_min: np.ndarray | None = None,
    q_max: np.ndarray | None = None,
    damping: float = 1e-4,
    prior: float = 1e-5,
    max_iterations: int = 5,
    first_iterations: int = 200,
    tol: float = 1e-5,
    smooth: float = 3e-3,
    limit_weight: float = 0.1,
    switch_excess: float | None = 0.3,
    cooldown: int = 8,
    q_rest: np.ndarray | None = None,
    coarse: int = 16,
) -> JointSolution:
    """Per-frame LM on each chain; `rel[bone]` [T, 3, 3]. Joints outside every chain stay at q_init.

    Each frame minimises sum_b w_b |orientation error_b|^2 + `smooth` |q - q_prev|^2
    + `limit_weight` |excess over [q_min, q_max]|^2 (+ `prior` |q - q_T|^2):
    - the smoothness term costs ~smooth/sigma^2 of a frame's motion where the chain's Jacobian
      has singular value sigma ~ 1 (1e-4 rad at 120 fps), and damps the spin of aligned axes near
      a singular posture (a hanging arm on a ZXZ shoulder, a straight elbow), where sigma -> 0;
    - the soft limit term steers the solution, continuously, towards the IK branch the robot can
      reach (a ZXZ shoulder reaches every arm direction twice) when both fit the human about as
      well; q_c still leaves the limits wherever the human does (by ~1/(1 + limit_weight) of the
      way for a well-conditioned joint).
    - where a chain still ends up more than `switch_excess` rad outside its limits (the branch
      was lost at a singular posture, where the branches meet), it is also solved from other
      starts (the warm start clipped to the limits, the T-pose) and the candidate with the least
      squared orientation error + squared excess is kept if it beats the tracked one by 0.01 (a
      chain whose search found nothing better waits `cooldown` frames). A switch is a jump in
      q_c: the robot cannot get there otherwise. An angle's 2 pi twin is never taken: a joint
      cannot wrap, so a human twist past the range is held near the limit, continuously, instead
      of making the robot spin the other way round.
    - the first frame is also solved from `q_rest` (the robot's rest posture) and the start with
      the least squared orientation error + squared excess is kept: on a robot whose T-pose is
      outside its limits the T-pose start lands on a branch the robot cannot reach.

    `coarse` > 1 gives the same solution (to AGREE_RAD) for a third or less of the cost: see
    `_solve_chain`; coarse = 1 solves frame after frame (the definition). Chains are solved one
    after the other over all frames (a chain's frame t needs its parents' frame t only).
    """
    T = len(next(iter(rel.values())))
    q0 = (q_tpose if q_init is None else q_init).astype(float)
    Q = np.tile(q0, (T, 1))
    r2 = np.zeros((len(tasks), T))
    limited = q_min is not None and q_max is not None
    ctx = _Context(
        model, model.createData(), rel, q_tpose, damping, prior, tol, smooth, max_iterations, first_iterations,
        q_min, q_max, limit_weight if limited else 0.0, switch_excess if limited else None, cooldown, q_rest,
    )  # fmt: skip
    total = switches = 0
    for c, chain in enumerate(tasks):
        state = _ChainState(ChainKinematics(model, chain) if coarse > 1 else None)
        _solve_chain(ctx, chain, Q, r2[c], 0, coarse, state)
        total, switches = total + state.iterations, switches + state.switches
    residual = np.sqrt(r2.sum(axis=0) / max(1, sum(len(c.bones) for c in tasks)))
    return JointSolution(Q, residual, total, switches)


class _Context(NamedTuple):
    """What every chain's solve shares (solve_joints' arguments)."""

    model: pin.Model
    data: pin.Data
    rel: dict
    q_tpose: np.ndarray
    damping: float
    prior: float
    tol: float
    smooth: float
    max_iterations: int
    first_iterations: int
    q_min: np.ndarray | None
    q_max: np.ndarray | None
    limit_weight: float  # 0: no soft limits
    switch_excess: float | None  # None: no branch search
    cooldown: int
    q_rest: np.ndarray | None

    def soft(self, idx):
        return (self.limit_weight, self.q_min[idx], self.q_max[idx]) if self.limit_weight > 0 else None


class _ChainState:
    """One chain's running figures: when it may search again, its switches and LM steps."""

    def __init__(self, kin):
        self.kin = kin
        self.next_try = 0
        self.switches = 0
        self.iterations = 0


def _solve_chain(ctx: _Context, chain: ChainTask, Q, r2, t0: int, coarse: int, state: _ChainState) -> None:
    """This chain's columns of Q (and its squared residual r2) for frames t0..T-1, the frames
    before (and the parent chains' columns) already solved.

    coarse <= 1: frame after frame (`_track`). Otherwise the same answer, cheaper: the chain is
    tracked over every `coarse`-th frame, interpolated in between, then every frame is relaxed
    at once (`_relax`: the frame-by-frame LM's own fixed point, each frame anchored to the one
    before it); then the branch search runs over the frames in order as the frame-by-frame solve
    would, and a switch solves the frames after it again from the switched frame."""
    T = len(Q)
    if coarse <= 1 or T - t0 <= 2 * coarse:
        _track(ctx, chain, Q, r2, range(t0, T), state)
        return
    _track(ctx, chain, Q, r2, [t0], state)
    idx = chain.idx
    knots = np.r_[np.arange(t0 + coarse, T - 1, coarse), T - 1]
    _track(ctx, chain, Q, r2, knots, state, search=False, previous=t0, iterations=KNOT_ITERATIONS)
    grid = np.r_[t0, knots]
    inner = np.arange(t0 + 1, T)
    for j in range(len(idx)):
        Q[inner, idx[j]] = np.interp(inner, grid, Q[grid, idx[j]])
    _relax(ctx, chain, Q, r2, t0 + 1, T, state)
    X = Q[:, idx].copy()  # the relaxed frames
    agree = _agrees(ctx, chain, Q, t0 + 1, state)
    t = t0 + 1
    while t < T:
        if agree[t - t0 - 1]:
            end = t + int(np.argmin(np.r_[agree[t - t0 - 1 :], False]))  # this run of agreeing frames
            switched = _search_run(ctx, chain, Q, r2, t, end, state)
            if switched is not None:
                _solve_chain(ctx, chain, Q, r2, switched + 1, coarse, state)
                return
            t = end
            continue
        # the frame-by-frame solve would not land on the relaxed frame here (an LM that stops at
        # its step limit, another basin): follow it frame by frame until it meets the relaxed
        # frames, then make that run's branch searches at once (as over a relaxed run)
        begin = t
        while t < T:
            _track(ctx, chain, Q, r2, [t], state, search=False)
            t += 1
            if np.max(np.abs(Q[t - 1, idx] - X[t - 1])) < AGREE_RAD:
                break
        switched = _search_run(ctx, chain, Q, r2, begin, t, state)
        if switched is not None:
            _solve_chain(ctx, chain, Q, r2, switched + 1, coarse, state)
            return


def _search_run(ctx: _Context, chain, Q, r2, a: int, b: int, state) -> int | None:
    """The branch searches the frame-by-frame solve makes over the solved frames a..b-1 (see
    solve_joints), all at once: each searched frame's result does not depend on the others until
    one switches. The frame of the first switch (Q, r2 updated there), or None."""
    if ctx.switch_excess is None:
        return None
    idx = chain.idx
    lo, hi = ctx.q_min[idx], ctx.q_max[idx]
    excess = _excess(Q[a:b, idx], lo, hi)
    due, ready = [], state.next_try
    for t in a + np.flatnonzero(excess.max(axis=1) > ctx.switch_excess):
        if t >= ready:
            due.append(int(t))
            ready = t + ctx.cooldown  # if this one finds nothing better
    if not due:
        return None
    starts = np.concatenate([np.stack(_starts(Q[t], idx, lo, hi, ctx.q_tpose)) for t in due])
    frames = np.repeat(due, 2)
    cand, cand_r2, its = _lm_rows(ctx, chain, state.kin, starts, frames, None, 0.0, 30)
    state.iterations += its
    for k, t in enumerate(due):
        rows = slice(2 * k, 2 * k + 2)  # frame t's two starts
        pick = _best_branch(Q[t, idx], float(r2[t]), cand[rows, idx], cand_r2[rows], lo, hi)
        if pick is None:
            state.next_try = t + ctx.cooldown
            continue
        Q[t, idx], r2[t] = cand[2 * k + pick, idx], cand_r2[2 * k + pick]
        state.switches += 1
        return t
    return None


def _lm_rows(ctx: _Context, chain, kin, X0, frames, anchor, smooth: float, cap: int):
    """The frame-by-frame LM (`_lm`) on independent rows at once: row i at clip frame frames[i],
    from X0[i], smoothed towards anchor[i] (None with smooth = 0), at most `cap` steps, each row
    stopping at its first step under the tolerance. (X, squared residual per row, row steps)."""
    idx = chain.idx
    rel = [ctx.rel[bone.bone][frames] for bone in chain.bones]
    X = X0.copy()
    active = np.ones(len(X), bool)
    its = 0
    for _ in range(cap):
        rows = np.flatnonzero(active)
        if len(rows) == 0:
            break
        res = kin.residual(X[rows], [r[rows] for r in rel])
        x = X[rows][:, idx]
        H, g = _normal_equations(ctx, idx, res, x, smooth, None if anchor is None else anchor[rows])
        dq, step = _capped(-np.linalg.solve(H, g[:, :, None])[:, :, 0])
        X[np.ix_(rows, idx)] = x + dq
        its += len(rows)
        active[rows[step < ctx.tol]] = False
    r = kin.residual(X, rel, jacobian=False).r
    return X, np.einsum("ij,ij->i", r, r), its


def _normal_equations(ctx: _Context, idx, res, x, smooth: float, anchor) -> tuple[np.ndarray, np.ndarray]:
    """`_lm`'s damped Gauss-Newton system for many frames at once: H [N, n, n], g [N, n] at the
    chain's joints x [N, n], smoothed towards `anchor` [N, n] (unused where smooth = 0)."""
    diag = np.arange(len(idx))
    Jt = np.swapaxes(res.J, 1, 2)
    H = Jt @ res.J
    H[:, diag, diag] += ctx.damping + ctx.prior + smooth
    g = (Jt @ res.r[:, :, None])[:, :, 0] + ctx.prior * (x - ctx.q_tpose[idx])
    if smooth:
        g += smooth * (x - anchor)
    soft = ctx.soft(idx)
    if soft is not None:
        w, lo, hi = soft
        over = np.maximum(x - hi, 0.0) + np.minimum(x - lo, 0.0)
        H[:, diag, diag] += w * (over != 0)
        g += w * over
    return H, g


def _capped(dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each row's step scaled to at most 0.5 rad in any joint (as `_lm`), and its largest entry before."""
    step = np.abs(dq).max(axis=1)
    return dq * np.minimum(1.0, 0.5 / np.maximum(step, 1e-300))[:, None], step


KNOT_ITERATIONS = 5  # LM steps at each coarse frame: only the start of the relaxation
AGREE_RAD = 3e-5  # a frame-by-frame LM from the relaxed frame before lands this close: the same solution


def _agrees(ctx: _Context, chain, Q, a: int, state) -> np.ndarray:
    """[T - a] for each frame t >= a: whether the frame-by-frame LM (its step limit, started from and
    smoothed towards the relaxed frame t - 1) lands within AGREE_RAD of the relaxed frame t."""
    idx = chain.idx
    X0 = Q[a:].copy()
    anchor = Q[a - 1 : -1, idx].copy()
    X0[:, idx] = anchor
    X, _, its = _lm_rows(ctx, chain, state.kin, X0, np.arange(a, len(Q)), anchor, ctx.smooth, ctx.max_iterations)
    state.iterations += its
    return np.abs(X[:, idx] - Q[a:, idx]).max(axis=1) < AGREE_RAD


def _track(ctx: _Context, chain, Q, r2, frames, state, search=True, previous=None, iterations=None) -> None:
    """Frame after frame: each frame's LM starts from (and is smoothed towards) the frame before it
    in `frames` (the first: `previous`, default the frame before it); the first frame of the clip
    from the initial posture and from the rest posture (see solve_joints)."""
    idx = chain.idx
    for t in frames:
        t = int(t)
        q = Q[t].copy()
        soft = ctx.soft(idx)
        if t == 0:
            limit = ctx.first_iterations
            q, r, its = _lm(ctx.model, ctx.data, chain, ctx.rel, 0, q, ctx.q_tpose, limit, *_lm_terms(ctx), 0.0, soft)
            state.iterations += its
            if ctx.q_rest is not None:
                q, r, its = _first_from_rest(
                    ctx.model, ctx.data, chain, ctx.rel, q, r, ctx.q_rest, ctx.q_tpose, limit, soft, *_lm_terms(ctx)
                )
                state.iterations += its
        else:
            q[idx] = Q[(t - 1) if previous is None else previous, idx]
            limit = ctx.max_iterations if iterations is None else iterations
            q, r, its = _lm(
                ctx.model, ctx.data, chain, ctx.rel, t, q, ctx.q_tpose, limit, *_lm_terms(ctx), ctx.smooth, soft
            )
            state.iterations += its
        due = search and ctx.switch_excess is not None and t >= state.next_try
        if due and np.max(_excess(q[idx], ctx.q_min[idx], ctx.q_max[idx])) > ctx.switch_excess:
            q, r, _ = _search(ctx, chain, t, q, r, state)
        Q[t, idx] = q[idx]
        r2[t] = r
        if previous is not None:
            previous = t


def _lm_terms(ctx: _Context) -> tuple:
    return ctx.damping, ctx.prior, ctx.tol


def _search(ctx: _Context, chain, t: int, q, r2: float, state) -> tuple:
    """The branch search at frame t (see solve_joints): (q, r2, switched)."""
    idx = chain.idx
    lo, hi = ctx.q_min[idx], ctx.q_max[idx]
    found = []
    for start in _starts(q, idx, lo, hi, ctx.q_tpose):
        qc, r2c, its = _lm(
            ctx.model, ctx.data, chain, ctx.rel, t, start, ctx.q_tpose, 30, *_lm_terms(ctx), 0.0, ctx.soft(idx)
        )
        state.iterations += its
        found.append((qc, r2c))
    pick = _best_branch(q[idx], r2, np.array([qc[idx] for qc, _ in found]), [r for _, r in found], lo, hi)
    if pick is None:
        state.next_try = t + ctx.cooldown
        return q, r2, False
    state.switches += 1
    return found[pick][0], found[pick][1], True


def _best_branch(x, r2: float, candidates, cand_r2, lo, hi) -> int | None:
    """The candidate (chain joints [K, n], squared residuals [K]) that beats x (r2) by more than
    0.01 in squared residual + squared excess over the limits, the best of those; None if none."""
    ex = _excess(x, lo, hi)
    best, pick = r2 + float(ex @ ex), None
    for i, (xc, rc) in enumerate(zip(candidates, cand_r2, strict=True)):
        if np.max(np.abs(xc - x)) > 1.5 * np.pi:
            continue  # a joint went (nearly) a whole turn: the 2 pi twin, not a branch
        exc = _excess(xc, lo, hi)
        if rc + float(exc @ exc) < best - 0.01:
            best, pick = rc + float(exc @ exc), i
    return pick


RELAX_SWEEPS = 10  # LM steps of the whole-clip relaxation (the frame-by-frame solve: at most 5 a frame)


def _forward_substitution(H: np.ndarray, g: np.ndarray, smooth: float) -> np.ndarray:
    """The Gauss-Newton step of every frame at once: frame t's condition g_t + smooth (q_t - q_t-1) = 0
    couples it to the frame before, so H_t dq_t - smooth dq_t-1 = -g_t (H_t holds the smooth I),
    lower block-bidiagonal: solved front to back. (Frame by frame, Jacobi-like, the slow
    directions of a singular posture, held by the smoothness alone, would move one frame a step.)"""
    A = np.linalg.inv(H)
    dq = -(A @ g[:, :, None])[:, :, 0]
    for t in range(1, len(dq)):
        dq[t] += smooth * (A[t] @ dq[t - 1])
    return dq


def _relax(ctx: _Context, chain, Q, r2, a: int, b: int, state) -> None:
    """Frames a..b-1 of this chain at once: LM steps on every frame together, each frame's
    smoothness anchored to the current frame before it (frame a - 1 fixed), until every step is
    under the tolerance (or RELAX_SWEEPS): the fixed point of the frame-by-frame solve."""
    idx = chain.idx
    kin, frames = state.kin, np.arange(a, b)
    rel = [ctx.rel[bone.bone][frames] for bone in chain.bones]
    X = Q[a:b].copy()
    for _ in range(RELAX_SWEEPS):
        res = kin.residual(X, rel)
        x = X[:, idx]
        previous = np.vstack([Q[a - 1, idx][None], x[:-1]])
        H, g = _normal_equations(ctx, idx, res, x, ctx.smooth, previous)
        dq, step = _capped(_forward_substitution(H, g, ctx.smooth))
        X[:, idx] = x + dq
        state.iterations += len(X)
        if step.max() < ctx.tol:
            break
    Q[a:b, idx] = X[:, idx]
    r = kin.residual(X, rel, jacobian=False).r
    r2[a:b] = np.einsum("ij,ij->i", r, r)


def _first_from_rest(model, data, chain, rel, q, r2, q_rest, q_tpose, iterations, soft, damping, prior, tol):
    """The first frame's chain solved from the rest posture too; the better of the two (q, r2, its)."""
    start = q.copy()
    start[chain.idx] = q_rest[chain.idx]
    qr, r2r, its = _lm(model, data, chain, rel, 0, start, q_tpose, iterations, damping, prior, tol, 0.0, soft)
    if soft is None:
        return (qr, r2r, its) if r2r < r2 - 1e-9 else (q, r2, its)
    _, lo, hi = soft
    ex, exr = _excess(q[chain.idx], lo, hi), _excess(qr[chain.idx], lo, hi)
    if r2r + float(exr @ exr) < r2 + float(ex @ ex) - 1e-9:
        return qr, r2r, its
    return q, r2, its


def _excess(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.maximum(q - hi, lo - q).clip(min=0.0)


def _starts(q: np.ndarray, idx: np.ndarray, lo: np.ndarray, hi: np.ndarray, q_tpose: np.ndarray):
    clipped, tpose = q.copy(), q.copy()
    clipped[idx] = np.clip(q[idx], lo, hi)
    tpose[idx] = q_tpose[idx]
    return clipped, tpose


def _lm(
    model, data, chain: ChainTask, rel, t: int, q0, q_tpose, iterations, damping, prior, tol, smooth=0.0, soft=None
):
    """Levenberg-Marquardt on one chain from q0 (+ smooth |q - q0|^2, + w |limit excess|^2 with
    soft = (w, lo, hi)); returns (q, squared orientation residual, iterations)."""
    q = q0.copy()
    anchor = q0[chain.idx].copy()
    idx = chain.idx
    eye = np.eye(len(idx))
    its = 0
    for _ in range(iterations):
        its += 1
        pin.computeJointJacobians(model, data, q)
        r, J = _residual(model, data, chain, rel, t)
        H = J.T @ J + (damping + prior + smooth) * eye
        g = J.T @ r + prior * (q[idx] - q_tpose[idx]) + smooth * (q[idx] - anchor)
        if soft is not None:
            w, lo, hi = soft
            over = np.maximum(q[idx] - hi, 0.0) + np.minimum(q[idx] - lo, 0.0)
            H.flat[:: len(idx) + 1] += w * (over != 0)
            g = g + w * over
        dq = -np.linalg.solve(H, g)
        step = np.max(np.abs(dq))
        if step > 0.5:
            dq *= 0.5 / step
        q[idx] += dq
        if step < tol:
            break
    pin.forwardKinematics(model, data, q)
    r, _ = _residual(model, data, chain, rel, t, jacobian=False)
    return q, float(r @ r), its


def _residual(model, data, chain: ChainTask, rel, t: int, jacobian: bool = True):
    rs, Js = [], []
    for b in chain.bones:
        Rb = pin.updateFramePlacement(model, data, b.frame).rotation
        if b.parent_frame < 0:
            target = rel[b.bone][t] @ b.L_rest
        else:
            Rp = pin.updateFramePlacement(model, data, b.parent_frame).rotation
            target = Rp @ b.Lp_rest_T @ rel[b.bone][t] @ b.L_rest
        E = target.T @ Rb
        e = pin.log3(E)
        w = np.sqrt(b.weight)
        rs.append(w * e)
        if jacobian:
            # E = M^T Rp^T Rb: its body-frame rate is w_b - Rb^T Rp w_p (the parent may be in the chain)
            Jf = pin.getFrameJacobian(model, data, b.frame, pin.LOCAL)[3:, chain.idx]
            if b.parent_frame >= 0:
                Jp = pin.getFrameJacobian(model, data, b.parent_frame, pin.LOCAL)[3:, chain.idx]
                Jf = Jf - Rb.T @ Rp @ Jp
            Js.append(w * (pin.Jlog3(E) @ Jf))
    r = np.concatenate(rs)
    return (r, np.vstack(Js)) if jacobian else (r, None)
