"""Gravity at rest: the torque a posture needs just to be held (qd = qdd = 0), against the limits.
A posture every trajectory must hold (the problem's q_start / q_end) that needs more than a
joint's limit makes the problem infeasible whatever the method: the certificate both alm and
sequential give."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from bench.problem import Problem


def gravity_torques(problem: Problem, poses: np.ndarray) -> np.ndarray:
    """|gravity torque| (N·m) for each pose: [n, J]."""
    m, d = problem.model, problem.model.createData()
    return np.abs(np.array([pin.computeGeneralizedGravity(m, d, np.asarray(q, dtype=float)) for q in poses]))


def static_ratio(problem: Problem, poses: np.ndarray) -> np.ndarray:
    """|gravity torque| / tau_max for each pose: [n, J]."""
    return gravity_torques(problem, poses) / problem.limits.tau_max


class RestOverload(NamedTuple):
    posture: str  # "q_start" or "q_end"
    joint: int
    torque_nm: float  # |gravity torque| there
    ratio: float  # torque_nm / the joint's limit


def rest_overload(problem: Problem) -> RestOverload | None:
    """The worst joint of the first rest posture that gravity alone pushes past its torque limit,
    None when both rest postures can be held."""
    g = gravity_torques(problem, np.stack([problem.q_start, problem.q_end]))
    tau_max = problem.limits.tau_max
    for i, label in enumerate(("q_start", "q_end")):
        if np.any(g[i] > tau_max):
            j = int(np.argmax(g[i] / tau_max))
            return RestOverload(label, j, float(g[i, j]), float(g[i, j] / tau_max[j]))
    return None
