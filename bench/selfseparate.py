"""A collision-free reference: every frame of q_c moved the least out of self-collision.

Why (issue 16): the human's hands rest on and swing past the thighs, and a robot's arms are
thicker than a human's, so q_c itself collides (on 18 of 24 public clip x robot cases, down to
-74 mm); an optimiser that tracks it starts infeasible and fights its own objective all the way
(alm's constraint on that reference: not converged on 5 of 8 runs, 9-283x the time). Moving only
the start posture put a step into the motion; here every frame moves, each by the least
correction, so a frame clear of every pair by the target is not touched and the correction grows
continuously from zero where a pair comes close: no step appears between frames.

Per frame: Gauss-Newton on the active rows d_k(q) >= target_k (the pairs under their target),
least-norm steps in the joint RMSE's own metric (the plan tracks the separated q_c, so its
fidelity is the separation's; the rest posture's joint inertias as the metric, tried first, moved
the light distal joints by many radians and cost more), clipped to the joint bounds; repeated
while a pair is under its target (a step that pushes another pair in is seen in the next round,
which screens the pairs again, for the frames that moved; the exact distances of the last round,
less how far the pair can have moved since, spare most distance calls: bench.selfcollision's
DistanceBounds). The keypoint targets of a moved frame are
the moved posture's own (its forward kinematics): the human's hand sits where the robot's thigh
is, and a target kept there (even shifted by the hands' displacement) pulled alm's plan 80 mm
back into the body (Talos, punch) although the reference was clear. The
start and end postures (the IK of the first and last frames, where the plan rests) move the same
way, so the lead-in blends two collision-free postures.

Limit: a body driven straight through another (the arm swung head-on through a ball) gets
corrections of opposite sign either side of the centre: the separated reference jumps there, and
the solver's constraint, not the reference, has to find the way round.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from scipy.ndimage import gaussian_filter1d

from bench.problem import Problem
from bench.selfcollision import DistanceBounds, SelfCollision

SEPARATE_ITERATIONS = 12
SEPARATE_RATE_HZ = 30.0  # frames separated at about this rate, the correction interpolated between
SMOOTH_S = 0.05  # s: the low-pass of the correction between passes (Gaussian sigma)
SMOOTH_PASSES = 2
# Levenberg damping of the least-norm step, (m/rad)^2 in the unit metric: a pair whose distance the
# joints hardly change (two links built next to each other) gets a small step, not a 1/|gradient| one
DAMPING = 1e-3


class Separated(NamedTuple):
    q: np.ndarray  # [N, J] the frames, each at least its pairs' targets apart (or as near as it got)
    moved_frames: int  # frames changed
    max_change_rad: float  # largest change of one joint
    worst_m: float  # least (distance - target) at the last screening (>= -1e-4: met; before the last step)
    exact_calls: int  # coal distance evaluations


def separate_frames(
    col: SelfCollision,
    q: np.ndarray,
    target: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    weight: np.ndarray,
    iterations: int = SEPARATE_ITERATIONS,
    bounds: DistanceBounds | None = None,
) -> Separated:
    """Each row of q [N, J] moved the least (metric diag(weight)) so that every pair k is at least
    target[k] apart, within [lo, hi]. `bounds`: the distance bounds of earlier configurations of
    these rows (moved to q here), so that pairs known to be clear are not computed again."""
    q = np.clip(np.asarray(q, float), lo, hi)
    q0 = q.copy()
    if bounds is None:
        bounds = DistanceBounds(col, q)
    else:
        bounds.move(np.arange(len(q)), q)
    calls0 = bounds.calls
    todo = np.arange(len(q))
    calls, worst = 0, 0.0
    winv = 1.0 / np.asarray(weight, float)
    below = float(target.max()) if len(target) else 0.0
    for _ in range(iterations):
        rows, pairs, d = bounds.below(todo, below)
        bad = d < target[pairs] - 1e-4
        rows, pairs = rows[bad], pairs[bad]
        worst = float((d[bad] - target[pairs]).min(initial=0.0))
        if not len(rows):
            worst = 0.0
            break
        dist, grad = col.row_distances(q[rows], pairs, gradient=True)
        calls += len(rows)
        for f in np.unique(rows):
            sel = rows == f
            G, r = grad[sel], target[pairs[sel]] - dist[sel] + 1e-3  # a millimetre past: no creeping
            GW = G * winv
            dq = GW.T @ np.linalg.solve(GW @ G.T + DAMPING * np.eye(len(r)), r)
            q[f] = np.clip(q[f] + np.clip(dq, -0.2, 0.2), lo, hi)
        todo = np.unique(rows)
        bounds.move(todo, q[todo])
    moved = np.abs(q - q0).max(axis=1) > 0
    calls += bounds.calls - calls0
    return Separated(q, int(moved.sum()), float(np.abs(q - q0).max(initial=0.0)), worst, calls)


def separate_smoothly(
    col: SelfCollision,
    q: np.ndarray,
    fps: float,
    target: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    weight: np.ndarray,
) -> Separated:
    """separate_frames on the frames at about SEPARATE_RATE_HZ, the correction low-passed
    (SMOOTH_S) and separated again, SMOOTH_PASSES times, then interpolated onto every frame: where
    two pairs' corrections disagree from one frame to the next (another normal), the smoothed
    correction is the start the next pass moves from, so the correction does not jump there."""
    base = np.clip(np.asarray(q, float), lo, hi)
    n = len(base)
    stride = max(1, int(round(fps / SEPARATE_RATE_HZ)))
    idx = np.unique(np.r_[np.arange(0, n, stride), n - 1])
    sub = base[idx]
    dq = np.zeros_like(sub)
    calls = 0
    sigma = SMOOTH_S * fps / stride
    bounds = None  # kept from pass to pass: the smoothing moves most frames only a little
    for p in range(SMOOTH_PASSES + 1):
        start = np.clip(sub + dq, lo, hi)
        if bounds is None:
            bounds = DistanceBounds(col, start)
        sep = separate_frames(col, start, target, lo, hi, weight, bounds=bounds)
        calls += sep.exact_calls
        dq = sep.q - sub
        if p < SMOOTH_PASSES and len(dq) > 1:
            dq = gaussian_filter1d(dq, sigma, axis=0, mode="nearest")
    t = np.arange(n)
    full = np.stack([np.interp(t, idx, dq[:, j]) for j in range(base.shape[1])], axis=1)
    out = np.clip(base + full, lo, hi)
    change = np.abs(out - base)
    return Separated(out, int((change.max(axis=1) > 0).sum()), float(change.max(initial=0.0)), sep.worst_m, calls)


def separated_problem(
    problem: Problem, col: SelfCollision, target: np.ndarray, weight: np.ndarray | None = None
) -> tuple[Problem, dict]:
    """`problem` with q_c made collision-free (separate_frames, clipped to the bounds) and the
    keypoint targets of the moved frames from the moved postures; and a log of what changed.
    `weight` [J]: the metric of the least correction; default the unit metric, the joint RMSE's
    own (the plan tracks the separated q_c, so its fidelity is about the separation's: measured
    on the first 6 s of 5 public clips, the rest postures' joint inertias as the metric cost
    1.07-3.5x alm's joint RMSE, the unit metric 0.81-3.3x, at the same solve time)."""
    lim = problem.limits
    weight = np.ones(problem.n_joints) if weight is None else np.asarray(weight, float)
    sep = separate_smoothly(col, problem.q_ref, problem.fps, target, lim.q_min, lim.q_max, weight)
    log = {
        "frames": problem.n_frames,
        "moved_frames": sep.moved_frames,
        "max_change_rad": sep.max_change_rad,
        "worst_left_m": sep.worst_m,
        "exact_calls": sep.exact_calls,
    }
    # the start and end postures (the IK of the first and last frames) too: the plan rests there
    ends = separate_frames(col, np.stack([problem.q_start, problem.q_end]), target, lim.q_min, lim.q_max, weight)
    log["moved_rest_postures"] = ends.moved_frames
    if sep.moved_frames == 0 and ends.moved_frames == 0:
        return problem, log
    moved = np.flatnonzero(np.abs(sep.q - np.clip(problem.q_ref, lim.q_min, lim.q_max)).max(axis=1) > 0)
    kp = problem.keypoints_ref.copy()
    kp[moved] = _keypoints(problem, sep.q[moved])
    new = dataclasses.replace(problem, q_ref=sep.q, keypoints_ref=kp, q_start=ends.q[0], q_end=ends.q[1])
    return new, log


def _keypoints(problem: Problem, q: np.ndarray) -> np.ndarray:
    """[N, K, 3] the keypoint frames' positions at each row of q."""
    model = problem.model
    data = model.createData()
    fids = [model.getFrameId(f) for f in problem.keypoint_frames]
    out = np.empty((len(q), len(fids), 3))
    for i, qi in enumerate(q):
        pin.framesForwardKinematics(model, data, qi)
        for k, f in enumerate(fids):
            out[i, k] = data.oMf[f].translation
    return out
