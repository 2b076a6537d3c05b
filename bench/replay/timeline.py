"""The replay's timeline: settle (rest -> the motion's start posture, then still), play, stop
(a plan that ends moving comes to rest), hold. The upper-body reference q, qd, qdd at 1 kHz that
every controller tracks.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from bench.motion import Motion


class Timeline(NamedTuple):
    """The reference at the replay's steps: row k is t_k = k dt from the start of the replay."""

    q: np.ndarray  # [T, J] tracked (upper-body) joints, the replay model's tracked order
    qd: np.ndarray
    qdd: np.ndarray
    dt: float
    n_settle: int  # steps before the motion starts
    n_motion: int
    n_blend: int  # steps of the move from rest to the start posture (inside the settling)
    n_stop: int  # steps of the stop after a motion that ends moving (0 if it ends at rest)
    end_speed: np.ndarray  # [J] |qd| where the motion ends

    @property
    def steps(self) -> int:
        return len(self.q)


def timeline(
    robot: Any,
    names: tuple[str, ...],
    motion: Motion,
    dt: float,
    settle_s: float,
    hold_s: float,
    blend_s: float,
    blend_speed: float,
    stop_s: float,
) -> Timeline:
    """The reference of `motion` (joints `names`, which it must have) on `robot` (see
    bench.replay.replay for the protocol)."""
    cols = [motion.joint_names.index(j) for j in names]
    rest = np.asarray(robot.upper_rest_q, dtype=float)
    lim = robot.limits
    order = [list(robot.upper_joint_names).index(j) for j in names]
    start = motion.sample(np.array([motion.t_start])).q[0, cols]
    # the move to the start posture (a quintic peaks at 1.875 x its mean speed) at most at
    # `blend_speed` of each joint's velocity limit: a large posture change made in a fixed 0.6 s
    # kicked Talos over before its motion began
    needed = float(np.max(1.875 * np.abs(start - rest[order]) / (blend_speed * np.asarray(lim.qd_max)[order])))
    if settle_s > blend_s and needed > blend_s:
        settle_s, blend_s = settle_s + needed - blend_s, needed
    n_settle = int(round(settle_s / dt))
    n_motion = int(np.ceil(motion.duration_s / dt - 1e-9))
    n_hold = int(round(hold_s / dt))
    T = n_settle + n_motion + n_hold
    k = np.arange(T)
    s = motion.sample(motion.t_start + (k - n_settle) * dt)
    q_ref, qd_ref, qdd_ref = (np.array(a[:, cols]) for a in s)
    n_blend = int(round(blend_s / dt)) if n_settle > 1 else 0
    n_blend = min(n_blend, n_settle - 1)
    if n_blend > 0 and np.abs(q_ref[0] - rest).max() > 1e-9:
        # from the standing rest posture to the motion's start posture (quintic, rest to rest)
        tau = np.arange(n_blend + 1) / n_blend
        sb = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        sd = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / (n_blend * dt)
        sdd = (60 * tau - 180 * tau**2 + 120 * tau**3) / (n_blend * dt) ** 2
        delta = q_ref[0] - rest
        q_ref[: n_blend + 1] = rest + sb[:, None] * delta
        qd_ref[: n_blend + 1] = sd[:, None] * delta
        qdd_ref[: n_blend + 1] = sdd[:, None] * delta
    end_speed = np.abs(qd_ref[min(n_settle + n_motion, T - 1)]) if n_motion > 0 else np.zeros(len(names))
    n_stop = max(0, min(int(round(stop_s / dt)), n_hold - 1))  # its last sample inside the replay
    if n_stop > 1 and n_motion > 0 and end_speed.max() > 1e-6:
        # a plan that ends moving comes to rest (a quintic from its end state, stopping where a
        # constant deceleration would, within the position limits) instead of stopping dead
        k0 = n_settle + n_motion
        span = slice(k0, k0 + n_stop + 1)
        q_stop = np.clip(
            q_ref[k0] + 0.5 * stop_s * qd_ref[k0], np.asarray(lim.q_min)[order], np.asarray(lim.q_max)[order]
        )
        stop = _quintic_to_rest(q_ref[k0], qd_ref[k0], qdd_ref[k0], q_stop, n_stop * dt, dt)
        q_ref[span], qd_ref[span], qdd_ref[span] = stop
        q_ref[k0 + n_stop + 1 :] = q_stop
    if not (end_speed.max(initial=0.0) > 1e-6):
        n_stop = 0
    return Timeline(q_ref, qd_ref, qdd_ref, dt, n_settle, n_motion, n_blend, n_stop, end_speed)


def _quintic_to_rest(
    q0: np.ndarray, v0: np.ndarray, a0: np.ndarray, q1: np.ndarray, duration: float, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q, qd, qdd [n + 1, J] of the quintic from (q0, v0, a0) to (q1, 0, 0) over `duration`,
    sampled every dt from 0 to duration."""
    Tq = float(duration)
    t = np.linspace(0.0, Tq, int(round(Tq / dt)) + 1)[:, None]
    d = q1 - q0 - v0 * Tq - 0.5 * a0 * Tq**2  # what the cubic-and-up terms must add
    # c3, c4, c5 from q(T) = q1, q'(T) = 0, q''(T) = 0
    M = np.array([[Tq**3, Tq**4, Tq**5], [3 * Tq**2, 4 * Tq**3, 5 * Tq**4], [6 * Tq, 12 * Tq**2, 20 * Tq**3]])
    rhs = np.stack([d, -v0 - a0 * Tq, -a0])  # [3, J]
    c3, c4, c5 = np.linalg.solve(M, rhs)
    q = q0 + v0 * t + 0.5 * a0 * t**2 + c3 * t**3 + c4 * t**4 + c5 * t**5
    qd = v0 + a0 * t + 3 * c3 * t**2 + 4 * c4 * t**3 + 5 * c5 * t**4
    qdd = a0 + 6 * c3 * t + 12 * c4 * t**2 + 20 * c5 * t**3
    return q, qd, qdd
