"""One chain's bone-orientation residuals and their Jacobians, many configurations at once (numpy).

The joint solver (joints.py) and the refinement (temporal.py) evaluate, per frame, the weighted
errors r_b = sqrt(w_b) log3(R_b*^T L_b(q)) of a chain's bones and dr/dq on the chain's joints.
Done one frame at a time through pinocchio that is some 40 small calls a frame (most of the
reference's cost); here the same rotations are composed for a batch of configurations with
stacked 3x3 products: the model's revolute joints only (rotations, no translations), in the
model's own topological order.

- L_f(q) = R_i(q) M_f, R_i = R_parent(i) M_i Rot(a_i, q_i) (M: the placements' rotations, a_i the
  joint's axis in its own frame);
- the LOCAL angular Jacobian of frame f: column i = L_f^T R_i a_i for each joint i supporting f;
- E = target^T L_b, target = L_p Lp_rest^T Rel_b L_rest (or Rel_b L_rest under the pelvis): its
  body rate is L_b^T (w_b - w_p) (world angular velocities), so dr/dq = sqrt(w) Jlog3(E) L_b^T (W_b - W_p),
  W: the world joint axes of the frame's supporting joints.

log3 and Jlog3 are pinocchio's closed forms, vectorised; within 1e-2 of pi (rare: a start on the
wrong branch) the rows go to pinocchio's own functions.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin


class ChainResidual(NamedTuple):
    r: np.ndarray  # [B, 3 * bones] weighted orientation errors
    J: np.ndarray | None  # [B, 3 * bones, n] their Jacobian on the chain's joints (None: not asked for)


class ChainKinematics:
    """The rotation kinematics one chain needs (its bones' and their parents' frames)."""

    def __init__(self, model: pin.Model, chain) -> None:
        self.chain = chain
        frames = {b.frame for b in chain.bones} | {b.parent_frame for b in chain.bones if b.parent_frame >= 0}
        joints: set[int] = set()
        for f in frames:
            j = model.frames[f].parentJoint
            while j > 0:
                joints.add(j)
                j = model.parents[j]
        data = model.createData()
        pin.forwardKinematics(model, data, pin.neutral(model))
        self.joints = sorted(joints)  # pinocchio numbers joints parents first
        for j in self.joints:
            if model.joints[j].nq != 1 or model.joints[j].nv != 1 or np.any(data.joints[j].S[:3] != 0):
                raise ValueError(f"joint {model.names[j]!r}: the chain kinematics handle revolute joints only")
        self.parent = {j: model.parents[j] for j in self.joints}
        self.place = {j: model.jointPlacements[j].rotation.copy() for j in self.joints}
        self.axis = {j: np.array(data.joints[j].S[3:]).ravel() for j in self.joints}
        self.q_index = {j: model.joints[j].idx_q for j in self.joints}
        self.frame_joint = {f: model.frames[f].parentJoint for f in frames}
        self.frame_place = {f: model.frames[f].placement.rotation.copy() for f in frames}
        col = {int(i): c for c, i in enumerate(chain.idx)}
        self.support = {}  # frame -> [(joint, column in chain.idx)] of the chain's joints moving it
        for f in frames:
            out, j = [], self.frame_joint[f]
            while j > 0:
                if self.q_index[j] in col:
                    out.append((j, col[self.q_index[j]]))
                j = model.parents[j]
            self.support[f] = out

    def rotations(self, Q: np.ndarray) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
        """({frame: [B, 3, 3]} frame rotations, {joint: [B, 3, 3]} joint rotations) at Q [B, nq]."""
        B = len(Q)
        R = {0: np.broadcast_to(np.eye(3), (B, 3, 3))}
        for j in self.joints:
            R[j] = R[self.parent[j]] @ self.place[j] @ _rot(self.axis[j], Q[:, self.q_index[j]])
        return {f: R[self.frame_joint[f]] @ self.frame_place[f] for f in self.frame_joint}, R

    def residual(self, Q: np.ndarray, rel: list[np.ndarray], jacobian: bool = True) -> ChainResidual:
        """At Q [B, nq], with rel[k] [B, 3, 3] the k-th bone's anatomical rotation for each row."""
        frames, joints = self.rotations(Q)
        n = len(self.chain.idx)
        world = {}  # joint -> [B, 3] world axis
        rs, Js = [], []
        for b, rel_b in zip(self.chain.bones, rel, strict=True):
            Rb = frames[b.frame]
            target = rel_b @ b.L_rest if b.parent_frame < 0 else frames[b.parent_frame] @ b.Lp_rest_T @ rel_b @ b.L_rest
            E = np.swapaxes(target, 1, 2) @ Rb
            e, theta = log3(E)
            w = np.sqrt(b.weight)
            rs.append(w * e)
            if not jacobian:
                continue
            W = np.zeros((len(Q), 3, n))
            for sign, f in ((1.0, b.frame), (-1.0, b.parent_frame)):
                for j, c in self.support.get(f, ()):
                    if j not in world:
                        world[j] = joints[j] @ self.axis[j]
                    W[:, :, c] += sign * world[j]
            Js.append(w * (jlog3(E, e, theta) @ (np.swapaxes(Rb, 1, 2) @ W)))
        r = np.concatenate(rs, axis=1)
        return ChainResidual(r, np.concatenate(Js, axis=1) if jacobian else None)


def _rot(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """[B, 3, 3] rotations about a unit axis by the angles [B] (Rodrigues)."""
    K = pin.skew(axis)
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _vee(A: np.ndarray) -> np.ndarray:
    return np.stack([A[:, 2, 1] - A[:, 1, 2], A[:, 0, 2] - A[:, 2, 0], A[:, 1, 0] - A[:, 0, 1]], axis=1)


NEAR_PI = 1e-2  # as pinocchio's log3: closer to pi than this, the antisymmetric part is too small


def log3(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(log [B, 3], angle [B]) of rotations [B, 3, 3], as pin.log3."""
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    sin = np.sin(theta)
    small = theta < 1e-8
    t = np.where(small, 1.0, theta / np.where(small, 1.0, sin)) * 0.5
    out = t[:, None] * _vee(R)
    for i in np.flatnonzero(theta >= np.pi - NEAR_PI):
        out[i] = pin.log3(R[i])
        theta[i] = np.linalg.norm(out[i])
    return out, theta


def jlog3(R: np.ndarray, log: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """[B, 3, 3] pin.Jlog3 of rotations R with their log and angle (from log3)."""
    B = len(theta)
    small = theta < 1e-4
    th = np.where(small, 1.0, theta)
    st, ct = np.sin(th), np.cos(th)
    diag = np.where(small, 1.0 - theta**2 / 12.0, 0.5 * th * st / (1.0 - ct))
    alpha = np.where(small, 1.0 / 12.0, 1.0 / th**2 - st / (2.0 * th * (1.0 - ct)))
    K = np.zeros((B, 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -log[:, 2], log[:, 1], -log[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = log[:, 2], -log[:, 1], log[:, 0]
    out = diag[:, None, None] * np.eye(3) + alpha[:, None, None] * (log[:, :, None] * log[:, None, :]) + 0.5 * K
    for i in np.flatnonzero(theta >= np.pi - NEAR_PI):
        out[i] = pin.Jlog3(R[i])
    return out
