"""Time re-parameterisation of a captured motion: the seed paper's Algorithm 1.

Each frame interval starts at 1/f and grows by 1/f until |q_c(n+1) - q_c(n)| / dt <= qd_max for
every joint (with `safety` < 1 the bound is safety * qd_max). The new frame times t_n are the
cumulative sums; `time_stretch` is the new duration over the old one.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Retiming(NamedTuple):
    times: np.ndarray  # [N] new frame times t_n, from 0
    steps: np.ndarray  # [N-1] each interval in multiples of 1/f (>= 1)
    time_stretch: float  # new duration / original duration
    worst_joint: int  # the joint that forced the largest stretch of one interval (-1 if none)


def retime(q_ref: np.ndarray, fps: float, qd_max: np.ndarray, safety: float = 1.0) -> Retiming:
    """Algorithm 1 on q_c [N, J] sampled at `fps`, joint speed bounds qd_max [J]."""
    q_ref = np.asarray(q_ref, dtype=float)
    qd_max = np.asarray(qd_max, dtype=float)
    if not 0 < safety <= 1:
        raise ValueError(f"safety factor must be in (0, 1], got {safety}")
    if q_ref.ndim != 2 or len(q_ref) < 2:
        raise ValueError("q_ref must be [N >= 2, J]")
    dq = np.abs(np.diff(q_ref, axis=0))  # [N-1, J]
    # smallest integer s >= 1 with dq / (s / f) <= safety * qd_max, i.e. s >= dq f / (safety qd_max);
    # the tiny relative slack keeps an exactly-at-limit interval at its own step, as the loop would
    need = dq * fps / (safety * qd_max)[None, :]
    per_joint = np.maximum(1, np.ceil(need * (1 - 1e-12)))
    steps = per_joint.max(axis=1).astype(int)
    worst = int(np.unravel_index(np.argmax(need), need.shape)[1]) if steps.max() > 1 else -1
    times = np.concatenate([[0.0], np.cumsum(steps) / fps])
    stretch = float(steps.sum() / (len(q_ref) - 1))
    return Retiming(times, steps, stretch, worst)


def torque_stretch(
    sample_times: np.ndarray,
    tau: np.ndarray,
    tau_static: np.ndarray,
    tau_max: np.ndarray,
    frame_times: np.ndarray,
    *,
    target: float = 0.9,
    window_s: float = 0.04,
    max_stretch: float = 2.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 1's idea applied to torque: stretch the frame intervals where a trajectory on the
    `frame_times` axis needs more than `target` x tau_max.

    tau [S, J] are its torques at `sample_times`, tau_static [S, J] the gravity part. Slowing a
    stretch of motion by s scales every velocity-product and acceleration term by 1 / s^2, so
    |tau_static + (tau - tau_static) / s^2| <= target tau_max holds once
    s^2 >= |tau - tau_static| / (target tau_max - |tau_static|); joints whose gravity torque alone
    is at the target cannot be helped by timing and are left to the optimiser. The per-sample
    factor is spread over +- window_s (a torque peak's neighbourhood slows with it), capped at
    max_stretch, and each frame interval takes the largest factor of the samples in it and of the
    two that bracket it.
    Returns (new frame times, the factor of each interval [N-1])."""
    dyn = np.abs(tau - tau_static)
    room = target * tau_max[None, :] - np.abs(tau_static)
    need = np.where((room > 0) & (dyn > room), dyn / np.where(room > 0, room, 1.0), 1.0)
    s = np.sqrt(np.clip(need.max(axis=1), 1.0, max_stretch**2))
    # spread over the window: running max over samples within window_s
    lo = np.searchsorted(sample_times, sample_times - window_s, side="left")
    hi = np.searchsorted(sample_times, sample_times + window_s, side="right")
    spread = np.array([s[a:b].max() for a, b in zip(lo, hi, strict=True)])
    # each frame interval: the largest factor of the samples in it and the two that bracket it
    a = np.clip(np.searchsorted(sample_times, frame_times[:-1], side="left") - 1, 0, len(s) - 1)
    b = np.searchsorted(sample_times, frame_times[1:], side="left") + 1
    b = np.clip(b, a + 1, len(s))
    factor = np.array([spread[i:j].max() for i, j in zip(a, b, strict=True)])
    dt = np.diff(frame_times) * factor
    return frame_times[0] + np.concatenate([[0.0], np.cumsum(dt)]), factor
