"""Kinematic-only baseline: the seed paper's eq. (1), frame by frame, position limits only.

At each clip frame n: min_q ||q - q_c[n]||^2 + sigma ||P(q) - P_c[n]||^2, q_min <= q <= q_max,
by Gauss-Newton steps solved as box-constrained QPs (clarabel, bench/ik.py), warm started from
frame n-1 (bench.frameik, the loop sequential's first stage runs too). The first and last frames
are the problem's q_start / q_end (the same optimum). The clip's own timing is kept; the frames
are joined by a C2 cubic B-spline whose control points stay within the position limits
(bench.ik.box_spline), so the curve does too. Velocity and torque limits are ignored on purpose:
this is motion retargeting as computer graphics does it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from bench.frameik import solve_frames
from bench.motion import Motion
from bench.problem import Problem
from methods import MethodResult


@dataclass(frozen=True)
class Config:
    max_iterations: int = 10  # Gauss-Newton steps per frame
    tol: float = 1e-5  # stop a frame when max |dq| < tol (rad)
    damping: float = 1e-6  # Levenberg damping added to the QP's Hessian
    sigma: float | None = None  # override the problem's keypoint weight


class Kinematic:
    name = "kinematic"
    description = "eq. (1) per frame under position limits (Gauss-Newton box QPs), clip timing kept"
    tags = ("baseline", "kinematic", "per-frame")
    Config = Config

    def retarget(self, problem: Problem, config: Config) -> MethodResult:
        t0 = time.perf_counter()
        ik = solve_frames(problem, config.max_iterations, config.tol, config.damping, config.sigma)
        N, iterations = problem.n_frames, ik.iterations
        motion = Motion(
            joint_names=problem.joint_names,
            spline=ik.spline,
            interpolation="cubic B-spline, knots at the frames, control points within the position limits (C2)",
            frame_times=np.asarray(problem.times, float),
            robot=problem.robot,
            method=self.name,
            clip=problem.clip,
            meta={"config": vars(config) | {"sigma_used": ik.sigma}},
        )
        elapsed = time.perf_counter() - t0
        log = {
            "frames": N,
            "gauss_newton_steps": iterations,
            "frames_at_max_iterations": ik.at_cap,
            "ms_per_frame": 1e3 * elapsed / max(N, 1),
        }
        return MethodResult("ok", motion, iterations, elapsed, "", log)


METHOD = Kinematic()
