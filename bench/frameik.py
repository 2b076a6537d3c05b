"""The per-frame inverse kinematics every method that starts from eq. (1) runs: each clip frame
solved by bench.ik's FrameSolver (Gauss-Newton box QPs under the position limits), warm started
from the frame before, the first and last frames set to the problem's rest postures (clipped to
the limits), and the frames joined by bench.ik.box_spline (C2, within the limits)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.interpolate import BSpline

from bench.ik import FrameSolver, box_spline
from bench.problem import Problem


class FrameIK(NamedTuple):
    q: np.ndarray  # [N, J] one posture a clip frame
    spline: BSpline  # the frames joined within the limits (box_spline)
    iterations: int  # Gauss-Newton steps over all frames
    at_cap: int  # frames that stopped at max_iterations
    sigma: float  # the keypoint weight used


def solve_frames(
    problem: Problem, max_iterations: int, tol: float, damping: float, sigma: float | None = None
) -> FrameIK:
    """Eq. (1) frame by frame (`sigma`: the keypoint weight, None for the problem's)."""
    lim = problem.limits
    sigma = problem.sigma if sigma is None else sigma
    solver = FrameSolver(problem.model, problem.keypoint_frames, lim.q_min, lim.q_max, sigma, damping)
    q = np.empty((problem.n_frames, problem.n_joints))
    q_prev = np.asarray(problem.q_start, dtype=float)
    iterations = at_cap = 0
    for n in range(problem.n_frames):
        res = solver.solve(problem.q_ref[n], problem.keypoints_ref[n], q_prev, max_iterations, tol)
        iterations += res.iterations
        at_cap += res.iterations >= max_iterations
        q[n] = q_prev = res.q
    q[0] = np.clip(problem.q_start, lim.q_min, lim.q_max)
    q[-1] = np.clip(problem.q_end, lim.q_min, lim.q_max)
    return FrameIK(q, box_spline(problem.times, q, lim.q_min, lim.q_max), iterations, int(at_cap), sigma)
