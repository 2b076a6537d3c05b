"""The seed paper's Fig. 2 for one joint (default: the right elbow).

(a) the human-derived q_c on the clip's own time axis, (b) q_c on the re-timed axis t_n of
Algorithm 1 and the torque stretch (the motion's frame_times), (c) the optimised q(t), each with the joint's position
limits; (c) also shows the joint speed against its limit. matplotlib, Agg backend, one PNG.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.motion import Motion
from bench.problem import Problem
from bench.robots import landmarks


def right_elbow(joint_names: tuple[str, ...] | list[str], robot: str = "") -> str:
    """The robot's right-elbow joint (bench.robots.landmarks: from the robot's TOML, else a name
    with right + elbow), else the first joint."""
    return landmarks.right_elbow(joint_names, robot) or list(joint_names)[0]


def fig2(problem: Problem, motion: Motion, path: str | Path, joint: str | None = None, title: str = "") -> Path:
    """Draw Fig. 2 of `motion` (a method's result for `problem`) for `joint`; returns the PNG path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    joint = joint or right_elbow(problem.joint_names, problem.robot)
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
    fig.suptitle(title or f"Seed Fig. 2: {joint}, {problem.clip} on {problem.robot} (dashed red: limits)", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
