"""The house's recursive Newton-Euler calls (pinocchio), for many rows at once: inverse dynamics
tau(q, qd, qdd) and its analytic derivatives. The plan check, the methods and the importers all
use these, so a torque means the same thing everywhere."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin


def torques(model: pin.Model, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """RNEA inverse dynamics for every row: tau [T, nv]."""
    data = model.createData()
    q, qd, qdd = (np.ascontiguousarray(a, dtype=float) for a in (q, qd, qdd))
    tau = np.empty((len(q), model.nv))
    rnea = pin.rnea
    for i in range(len(q)):
        tau[i] = rnea(model, data, q[i], qd[i], qdd[i])
    return tau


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
