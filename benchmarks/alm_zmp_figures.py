"""The report's figures for `alm_zmp` (issue 15): the seed's Fig. 3 strip (MuJoCo snapshots of the
replayed plan) and the ZMP over time, plan (the 1 kHz whole-body check) vs measured (the replay's
contact forces), for one clip on each robot.

    MUJOCO_GL=egl python benchmarks/alm_zmp_figures.py [--clip cmu_02_05] [--robots talos,g1]
                                                       [--window 0:6] [--controller held] [--out DIR]

writes DIR/alm_zmp_zmp_<clip>_<robot>.png and DIR/alm_zmp_fig3_<clip>_<robot>.png (default DIR:
results/plots). The replay follows the plan's pelvis and legs (bench.wholebody.timeline_legs).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import methods  # noqa: E402
from bench.clips import find_clips, load_clip  # noqa: E402
from bench.paths import clip_search_path  # noqa: E402
from bench.reference import build_problem  # noqa: E402
from bench.replay import replay  # noqa: E402
from bench.robots import load_robot  # noqa: E402
from bench.wholebody import StandingBody  # noqa: E402
from bench.wholebodycheck import check_whole_body, pelvis_spline  # noqa: E402

N_SNAPSHOTS = 8


def zmp_figure(path: Path, robot, motion, rep, title: str) -> None:
    """ZMP x, y over the motion: the plan's (whole body, 1 kHz) and the replay's measured one (from
    the contact forces, support samples only), the soles' hull extent dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _, plan = check_whole_body(robot, motion, pelvis_spline(motion), 1000.0)
    s = rep.series
    t_sim = s.times - s.settle_s + motion.t_start  # the replay's clock on the plan's
    inside = (t_sim >= motion.t_start) & (t_sim <= motion.t_end)
    hull = StandingBody(robot).hull
    fig, ax = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for k, name in enumerate("xy"):
        ax[k].plot(plan.times, plan.zmp_xy[:, k], lw=0.9, label="plan (whole-body RNEA)")
        ax[k].plot(t_sim[inside], s.zmp_xy[inside, k], lw=0.6, alpha=0.8, label="measured (replay contacts)")
        for v in (hull[:, k].min(), hull[:, k].max()):
            ax[k].axhline(v, color="k", lw=0.6, ls="--")
        ax[k].set_ylabel(f"ZMP {name} (m)")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[2].plot(plan.times, plan.zmp_margin_m * 1000, lw=0.9, label="plan")
    ax[2].plot(t_sim[inside], s.zmp_margin_m[inside] * 1000, lw=0.6, alpha=0.8, label="measured")
    ax[2].axhline(10, color="r", lw=0.6, ls=":")
    ax[2].set_ylabel("margin to the soles' hull (mm)")
    ax[2].set_ylim(-60, None)
    ax[2].set_xlabel("plan time (s)")
    ax[2].legend(loc="upper right", fontsize=8)
    m = rep.metrics
    fall = f"fell at {m['fall_time_s']:.2f} s" if m["fell"] else "stands"
    fig.suptitle(f"{title}: ZMP, plan vs measured ({m['controller']}: {fall}; dashed: the soles' hull)", fontsize=9)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig3(path: Path, robot, motion, rep, title: str) -> None:
    """The seed's Fig. 3: N_SNAPSHOTS MuJoCo states of the replay, evenly along the motion."""
    from bench.snapshots import render_strip

    s = rep.series
    t = np.linspace(s.settle_s, s.settle_s + s.motion_s, N_SNAPSHOTS)
    k = np.clip(np.searchsorted(s.times, t), 0, len(s.times) - 1)
    render_strip(robot.name, [("alm_zmp", s.times[k] - s.settle_s, s.qpos[k])], title, path)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clip", default="cmu_02_05")
    ap.add_argument("--robots", default="talos,g1")
    ap.add_argument("--window", default=None, help="a:b seconds of the clip")
    ap.add_argument("--controller", default="held")
    ap.add_argument("--out", default="results/plots")
    args = ap.parse_args()
    path = next(p for p in find_clips(clip_search_path()) if p.name.startswith(args.clip))
    human = load_clip(path)
    if args.window:
        a, b = (float(v) for v in args.window.split(":"))
        human = human.window(a, min(b, human.duration_s))
    out = Path(args.out)
    for name in args.robots.split(","):
        robot = load_robot(name)
        m = methods.get("alm_zmp")
        r = m.retarget(build_problem(human, robot), methods.make_config(m, []))
        rep = replay(robot, r.motion, controller=args.controller)
        span = f" [{args.window} s]" if args.window else ""
        title = f"alm_zmp, {path.stem}{span} on {name} ({r.status})"
        zmp_figure(out / f"alm_zmp_zmp_{path.stem}_{name}.png", robot, r.motion, rep, title)
        fig3(out / f"alm_zmp_fig3_{path.stem}_{name}.png", robot, r.motion, rep, title + f", {args.controller} replay")
        print(name, r.status, r.message, "fell" if rep.metrics["fell"] else "stands", flush=True)


if __name__ == "__main__":
    main()
