"""Batched kinematics of the legs: both feet's placements, LOCAL Jacobians and the feet's
acceleration at zero joint acceleration (Jdot v), for many samples at once.

The legs' model (free flyer + leg joints, bench.wholebody) has chains of revolute RX/RY/RZ joints
from the pelvis to each foot; composing them joint by joint with batched 3 x 3 products (numpy
over the samples, as methods/alm.BatchKinematics does for the keypoints) replaces one pinocchio
call per sample and foot. The pelvis turns with no sample here (its orientation is the standing
one); tests/test_alm_zmp.py checks every output against pinocchio.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

AXES = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}


class FootKinematics(NamedTuple):
    R: np.ndarray  # [T, 3, 3] foot frame orientation (world)
    p: np.ndarray  # [T, 3] foot frame origin (world)
    J: np.ndarray  # [T, 6, 6 + n] LOCAL Jacobian: base (linear, angular; local base axes), chain joints
    axes: np.ndarray  # [T, n, 3] the chain's joint axes (world)
    origins: np.ndarray  # [T, n, 3] the chain's joint origins (world)


class BatchFoot:
    """One foot's chain in a pinocchio model whose joint 1 is the free flyer."""

    def __init__(self, model: pin.Model, frame_id: int):
        chain = [j for j in model.supports[model.frames[frame_id].parentJoint] if j > 1]
        if any(model.joints[j].shortname() not in AXES for j in chain):
            raise ValueError("legs other than revolute X/Y/Z chains")
        self.axis = [AXES[model.joints[j].shortname()] for j in chain]
        self.R0 = [model.jointPlacements[j].rotation.copy() for j in chain]
        self.p0 = [model.jointPlacements[j].translation.copy() for j in chain]
        self.idx_q = np.array([model.joints[j].idx_q for j in chain])
        self.idx_v = np.array([model.joints[j].idx_v for j in chain])
        self.fR = model.frames[frame_id].placement.rotation.copy()
        self.fp = model.frames[frame_id].placement.translation.copy()
        if model.parents[chain[0]] != 1:
            raise ValueError("a leg chain that does not start at the free flyer")

    def placement(self, q: np.ndarray, base_R: np.ndarray) -> FootKinematics:
        """q [T, nq] (legs' model); base orientation base_R [3, 3] (fixed)."""
        T, n = len(q), len(self.axis)
        R = np.tile(base_R, (T, 1, 1))
        p = q[:, :3]
        axes, origins = np.empty((T, n, 3)), np.empty((T, n, 3))
        for i in range(n):
            a = self.axis[i]
            p = p + (R.reshape(3 * T, 3) @ self.p0[i]).reshape(T, 3)  # one BLAS product each
            M = (R.reshape(3 * T, 3) @ self.R0[i]).reshape(T, 3, 3)
            qi = q[:, self.idx_q[i], None]
            c, s = np.cos(qi), np.sin(qi)
            u, w = (a + 1) % 3, (a + 2) % 3  # the rotation about the axis mixes the other two columns
            R = np.empty((T, 3, 3))
            R[:, :, a] = M[:, :, a]
            R[:, :, u] = c * M[:, :, u] + s * M[:, :, w]
            R[:, :, w] = c * M[:, :, w] - s * M[:, :, u]
            axes[:, i], origins[:, i] = R[:, :, a], p
        Rf = (R.reshape(3 * T, 3) @ self.fR).reshape(T, 3, 3)
        pf = p + (R.reshape(3 * T, 3) @ self.fp).reshape(T, 3)
        lwa = np.zeros((T, 6, 6 + n))
        lwa[:, :3, :3] = base_R
        r = pf - q[:, :3]
        lwa[:, :3, 3:6] = -np.einsum("tij,jk->tik", _skew(r), base_R)
        lwa[:, 3:, 3:6] = base_R
        lwa[:, :3, 6:] = _cross(axes, pf[:, None, :] - origins).transpose(0, 2, 1)
        lwa[:, 3:, 6:] = axes.transpose(0, 2, 1)
        Rt = Rf.transpose(0, 2, 1)
        J = np.concatenate([Rt @ lwa[:, :3], Rt @ lwa[:, 3:]], axis=1)
        return FootKinematics(Rf, pf, J, axes, origins)

    def drift(self, fk: FootKinematics, qd: np.ndarray) -> np.ndarray:
        """The foot's LOCAL acceleration [T, 6] (linear, angular) at zero joint and base
        acceleration with the chain at qd [T, n] and the base not turning (its translation adds
        nothing). Classical accelerations, link by link; where the foot stands still (J v = 0,
        as the legs keep it) they equal pinocchio's spatial ones."""
        T, n = len(qd), len(self.axis)
        w, alpha, acc = np.zeros((T, 3)), np.zeros((T, 3)), np.zeros((T, 3))
        for i in range(n):  # w, alpha: the parent link's; acc: the joint origin's
            if i:
                r = fk.origins[:, i] - fk.origins[:, i - 1]
                acc = acc + _cross(alpha, r) + _cross(w, _cross(w, r))
            wi = fk.axes[:, i] * qd[:, i : i + 1]
            alpha = alpha + _cross(w, wi)
            w = w + wi
        r = fk.p - fk.origins[:, -1]
        acc = acc + _cross(alpha, r) + _cross(w, _cross(w, r))
        Rt = fk.R.transpose(0, 2, 1)
        return np.concatenate([np.einsum("tij,tj->ti", Rt, acc), np.einsum("tij,tj->ti", Rt, alpha)], axis=1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross over the last axis (length 3), written out: np.cross's axis handling costs more
    than the product on these small batches."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _skew(r: np.ndarray) -> np.ndarray:
    S = np.zeros((len(r), 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -r[:, 2], r[:, 1], -r[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = r[:, 2], -r[:, 1], r[:, 0]
    return S


def pose_error(fk: FootKinematics, target: pin.SE3) -> np.ndarray:
    """[T, 6] the target's placement in the foot frame: translation, rotation vector (log6's
    first-order terms: zero exactly where log6 is)."""
    Rt = fk.R.transpose(0, 2, 1)
    lin = np.einsum("tij,tj->ti", Rt, target.translation[None, :] - fk.p)
    Re = Rt @ target.rotation
    vee = np.stack([Re[:, 2, 1] - Re[:, 1, 2], Re[:, 0, 2] - Re[:, 2, 0], Re[:, 1, 0] - Re[:, 0, 1]], axis=1)
    theta = np.arccos(np.clip((np.trace(Re, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0))
    small = theta < 1e-4
    factor = np.where(small, 0.5 + theta**2 / 12, theta / (2 * np.sin(np.where(small, 1.0, theta))))
    return np.concatenate([lin, factor[:, None] * vee], axis=1)  # log3 (angles below pi)
