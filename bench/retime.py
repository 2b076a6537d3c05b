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
