"""The house's recursive Newton-Euler calls (pinocchio), for many rows at once: inverse dynamics
tau(q, qd, qdd) and its analytic derivatives. The plan check, the methods and the importers all
use these, so a torque means the same thing everywhere."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin


def torques(
    model: pin.Model,
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
    data: pin.Data | None = None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """RNEA inverse dynamics for every row: tau [T, nv] (into `out` when given). The rows go to
    pinocchio in one call (`rneaInParallel` on one thread: the same RNEA, bit for bit, without a
    Python call per row, ~1.5x faster); `data` is kept for the callers' signature."""
    q, qd, qdd = (np.ascontiguousarray(a, dtype=float) for a in (q, qd, qdd))
    tau = np.empty((len(q), model.nv)) if out is None else out
    if len(q) == 0:
        return tau
    # [T, n] C-ordered rows are pinocchio's [n, T] column-major batches: views, no copies
    target = tau.T if tau.flags.c_contiguous and tau.dtype == float else np.empty((model.nv, len(q)), order="F")
    pin.rneaInParallel(1, _pool(model), q.T, qd.T, qdd.T, target)
    if target.base is not tau:
        tau[:] = target.T
    return tau


_POOLS: dict[int, tuple[pin.Model, pin.ModelPool]] = {}


def _pool(model: pin.Model) -> pin.ModelPool:
    """One single-thread ModelPool (a copy of the model and a data) per model; built again when the
    model was changed since (gravity, inertias, ...: the copy is compared, ~10 us)."""
    hit = _POOLS.get(id(model))
    if hit is None or hit[0] is not model or hit[1].getModel(0) != model:
        hit = _POOLS[id(model)] = (model, pin.ModelPool(model, 1))
    return hit[1]


class RneaDerivatives(NamedTuple):
    tau: np.ndarray  # [T, nv]
    dtau_dq: np.ndarray  # [T, nv, nv]
    dtau_dv: np.ndarray  # [T, nv, nv]
    M: np.ndarray  # [T, nv, nv] dtau/dqdd, the joint-space inertia (symmetric)


def rnea_derivatives(
    model: pin.Model, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, data: pin.Data | None = None
) -> RneaDerivatives:
    """tau and its partial derivatives for every row (pinocchio's computeRNEADerivatives). M is
    made whole from its upper triangle: some pinocchio versions fill only that half (4.1 fills both,
    identically, so this changes nothing there)."""
    data = model.createData() if data is None else data
    n, nv = len(q), model.nv
    tau = np.empty((n, nv))
    dq, dv, M = (np.empty((n, nv, nv)) for _ in range(3))
    for i in range(n):
        d_q, d_v, d_a = pin.computeRNEADerivatives(model, data, q[i], qd[i], qdd[i])
        dq[i], dv[i], M[i] = d_q, d_v, d_a  # copies: pinocchio hands back its own buffers
        tau[i] = data.tau
    M = np.triu(M) + np.swapaxes(np.triu(M, 1), 1, 2)
    return RneaDerivatives(tau, dq, dv, M)
