"""The seed paper's Fig. 2 for one joint (default: chosen by motion range, the right elbow when the
clip moves it).

(a) the human-derived q_c on the clip's own time axis, (b) q_c on the re-timed axis t_n of
Algorithm 1 and the torque stretch (the motion's frame_times), (c) the optimised q(t), each with the joint's position
limits; (c) also shows the joint speed against its limit. matplotlib, Agg backend, one PNG.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from bench.motion import Motion
from bench.problem import Problem
from bench.robots import landmarks


def right_elbow(joint_names: tuple[str, ...] | list[str], robot: str = "") -> str:
    """The robot's right-elbow joint (bench.robots.landmarks: from the robot's TOML, else a name
    with right + elbow), else the first joint."""
    return landmarks.right_elbow(joint_names, robot) or list(joint_names)[0]


MOVES_RAD = 0.8  # the right elbow "moves" when its range is at least this share of the left's


class JointChoice(NamedTuple):
    joint: str
    range_rad: float  # max - min of the human-derived q_c
    why: str  # one phrase for the caption


def _elbow(names: list[str], robot: str, side: str) -> str | None:
    from bench.robots.landmarks import bound_joint

    known = bound_joint(robot, f"{side}_elbow")  # from the robot's TOML, not a per-robot list
    if known in names:
        return known
    hits = [n for n in names if side in n.lower() and "elbow" in n.lower()]
    return hits[0] if hits else None


def choose_joint(
    joint_names: tuple[str, ...] | list[str], q_c: np.ndarray, robot: str = "", prefer: str | None = None
) -> JointChoice:
    """The joint Fig. 2 shows, by motion range of the human-derived q_c [N, J]: `prefer` when
    given; else the right elbow (the seed's choice) when the clip moves it about as much as the
    left one (at least MOVES_RAD of the left's range), else the elbow that moves more; a robot with
    no elbow: the joint with the largest range."""
    names = list(joint_names)
    rng = np.ptp(np.asarray(q_c, dtype=float), axis=0) if len(q_c) else np.zeros(len(names))
    if prefer:
        if prefer not in names:
            raise ValueError(f"no joint {prefer!r} among {', '.join(names)}")
        return JointChoice(prefer, float(rng[names.index(prefer)]), "chosen")
    right, left = _elbow(names, robot, "right"), _elbow(names, robot, "left")
    if right and left:
        r, lft = rng[names.index(right)], rng[names.index(left)]
        if r >= MOVES_RAD * lft:
            return JointChoice(right, float(r), "right elbow, the seed's joint")
        return JointChoice(left, float(lft), f"left elbow: the clip moves it {lft:.2f} rad, the right {r:.2f} rad")
    if right or left:
        j = right or left
        return JointChoice(j, float(rng[names.index(j)]), "the elbow")
    k = int(np.argmax(rng))
    return JointChoice(names[k], float(rng[k]), "the joint with the largest range")


def caption(problem: Problem, motion: Motion, choice: JointChoice) -> str:
    """Fig. 2's caption from the data: joint and why, clip, robot, method, range, stretch."""
    stretch = motion.duration_s / problem.duration_s if problem.duration_s > 0 else float("nan")
    return (
        f"Seed Fig. 2: {choice.joint} ({choice.why}; q_c range {choice.range_rad:.2f} rad), "
        f"{problem.clip} on {problem.robot}, {motion.method or 'method'} (x{stretch:.2f} in time)"
    )


def fig2(problem: Problem, motion: Motion, path: str | Path, joint: str | None = None, title: str = "") -> Path:
    """Draw Fig. 2 of `motion` (a method's result for `problem`) for `joint` (default: by motion
    range, `choose_joint`); returns the PNG path. The title is the caption from the data."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    choice = choose_joint(problem.joint_names, problem.q_ref, problem.robot, joint)
    joint = choice.joint
    j = list(problem.joint_names).index(joint)
    lim = problem.limits
    q_c = problem.q_ref[:, j]
    t = np.linspace(motion.t_start, motion.t_end, max(2000, int(motion.duration_s * 200)))
    s = motion.sample(t)
    ft = np.asarray(motion.frame_times, float)

    fig, axes = plt.subplots(4, 1, figsize=(9, 9.5), sharex=True, gridspec_kw={"height_ratios": [2, 2, 2, 1.3]})
    a, b, c, v = axes
    a.plot(problem.times, q_c, color="k", lw=1.0)
    a.set_title("(a) human-derived q_c, clip timing", fontsize=9, loc="left")
    b.plot(ft, q_c, color="tab:blue", lw=1.0)
    stretch = motion.duration_s / problem.duration_s if problem.duration_s > 0 else float("nan")
    b.set_title(f"(b) q_c re-timed (Algorithm 1 and rest lead-in/out; x{stretch:.2f})", fontsize=9, loc="left")
    c.plot(ft, q_c, color="tab:blue", lw=0.8, alpha=0.35, label="q_c re-timed")
    c.plot(t, s.q[:, j], color="tab:green", lw=1.2, label="optimised q")
    c.set_title(f"(c) optimised q ({motion.method or 'method'})", fontsize=9, loc="left")
    c.legend(fontsize=8, loc="best")
    for ax in (a, b, c):
        for val in (lim.q_min[j], lim.q_max[j]):
            ax.axhline(float(val), color="tab:red", lw=0.8, ls="--")
        ax.set_ylabel("rad")
        ax.grid(alpha=0.3)
    v.plot(t, s.qd[:, j], color="tab:green", lw=1.0)
    for val in (-lim.qd_max[j], lim.qd_max[j]):
        v.axhline(float(val), color="tab:red", lw=0.8, ls="--")
    v.set_ylabel("rad/s")
    v.set_xlabel("time (s)")
    v.set_title("joint speed of the optimised q", fontsize=9, loc="left")
    v.grid(alpha=0.3)
    fig.suptitle((title or caption(problem, motion, choice)) + "\n(dashed red: limits)", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
