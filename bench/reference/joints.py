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
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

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
    iterations: int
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
    """
    data = model.createData()
    T = len(next(iter(rel.values())))
    q = (q_tpose if q_init is None else q_init).astype(float).copy()
    out = np.empty((T, model.nq))
    residual = np.empty(T)
    total = 0
    limited = q_min is not None and q_max is not None
    next_try = [0] * len(tasks)
    switches = 0
    for t in range(T):
        sq = 0.0
        for c, chain in enumerate(tasks):
            idx = chain.idx
            limit = first_iterations if t == 0 else max_iterations
            soft = (limit_weight, q_min[idx], q_max[idx]) if limited and limit_weight > 0 else None
            q, r2, its = _lm(
                model, data, chain, rel, t, q, q_tpose, limit, damping, prior, tol, smooth if t else 0.0, soft
            )
            total += its
            if t == 0 and q_rest is not None:
                q, r2, its = _first_from_rest(
                    model, data, chain, rel, q, r2, q_rest, q_tpose, limit, soft, damping, prior, tol
                )
                total += its
            if limited and switch_excess is not None and t >= next_try[c]:
                lo, hi = q_min[idx], q_max[idx]
                excess = _excess(q[idx], lo, hi)
                if np.max(excess) > switch_excess:
                    best = (r2 + float(excess @ excess), q, r2)
                    for start in _starts(q, idx, lo, hi, q_tpose):
                        qc, r2c, its = _lm(
                            model, data, chain, rel, t, start, q_tpose, 30, damping, prior, tol, 0.0, soft
                        )
                        total += its
                        if np.max(np.abs(qc[idx] - q[idx])) > 1.5 * np.pi:
                            continue  # a joint went (nearly) a whole turn: the 2 pi twin, not a branch
                        ex = _excess(qc[idx], lo, hi)
                        if r2c + float(ex @ ex) < best[0] - 0.01:
                            best = (r2c + float(ex @ ex), qc, r2c)
                    if best[1] is q:
                        next_try[c] = t + cooldown
                    else:
                        switches += 1
                    q, r2 = best[1], best[2]
            sq += r2
        out[t] = q
        residual[t] = np.sqrt(sq / max(1, sum(len(c.bones) for c in tasks)))
    return JointSolution(out, residual, total, switches)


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
