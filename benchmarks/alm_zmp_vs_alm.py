"""alm_zmp against alm on the same clips: status, whole-body plan ZMP margin at 1 kHz, limits,
upper-body fidelity and solve time (the figures of issue 15).

    python benchmarks/alm_zmp_vs_alm.py [--clips cmu_02_05,cmu_05_12] [--robots talos,g1] [--window 0:4] [--plot DIR]
                                        [--replay held,wbc]

Per clip x robot: alm's status, time and fidelity, its upper-body-only plan ZMP margin
(bench.planzmp, pelvis and legs at standing); alm_zmp's status, time, fidelity, the whole-body
check (bench.wholebodycheck: ZMP margin, every joint's torque / speed / position, legs included)
and the ratios fidelity_zmp / fidelity_alm, time_zmp / time_alm; whether alm_zmp's plan falls when
replayed under each --replay controller (both follow the plan's pelvis and legs). --window a:b cuts every clip to
[a, b] s (small runs on a shared machine). Solve times are CPU seconds (time.process_time).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import methods  # noqa: E402
from bench.clips import find_clips, load_clip  # noqa: E402
from bench.paths import clip_search_path  # noqa: E402
from bench.plancheck import fidelity  # noqa: E402
from bench.planzmp import plan_zmp  # noqa: E402
from bench.reference import build_problem  # noqa: E402
from bench.robots import load_robot  # noqa: E402
from bench.wholebody import StandingBody  # noqa: E402


def run(problem, name):
    m = methods.get(name)
    t = time.process_time()  # CPU time: the machine is shared (one BLAS thread, as the methods run)
    r = m.retarget(problem, methods.make_config(m, []))
    return r, time.process_time() - t, fidelity(problem, r.motion)


def falls(robot, motion, controllers):
    """ "fell@s" or "stands" per controller: the replay (bench.replay) of the plan, which follows
    a whole-body plan's pelvis and legs."""
    from bench.replay import replay

    out = []
    for c in controllers:
        m = replay(robot, motion, controller=c).metrics
        out.append(f"{c}: fell@{m['fall_time_s']:.2f}" if m["fell"] else f"{c}: stands")
    return "; ".join(out)


def row(clip, robot, problem, plot_dir=None, controllers=()):
    a, ta, fa = run(problem, "alm")
    t = np.linspace(a.motion.t_start, a.motion.t_end, int(a.motion.duration_s * 1000) + 1)
    s = a.motion.sample(t)
    alm_pz = plan_zmp(robot, t, s.q, s.qd, s.qdd)
    alm_zmp_margin = alm_pz.min_margin_m
    z, tz, fz = run(problem, "alm_zmp")
    nan = float("nan")  # an infeasible rest posture returns before any certification
    c = z.log.get("certification") or dict.fromkeys(
        ("zmp_min_margin_m", "max_torque_ratio", "max_velocity_ratio", "max_position_violation_rad"), nan
    )
    if plot_dir is not None and "certification" in z.log:
        plot(Path(plot_dir) / f"{clip}_{robot.name}_zmp.png", robot, alm_pz, z.motion, f"{clip} on {robot.name}")
    return (
        f"| {clip} | {robot.name} | {a.status} | {alm_zmp_margin * 1000:+.0f} | {ta:.1f} | {z.status} | "
        f"{c['zmp_min_margin_m'] * 1000:+.1f} | {c['max_torque_ratio']:.3f} | {c['max_velocity_ratio']:.3f} | "
        f"{c['max_position_violation_rad']:.1e} | {tz:.1f} | {fz.joint_rmse_rad / fa.joint_rmse_rad:.3f} | "
        f"{fz.keypoint_rmse_m / fa.keypoint_rmse_m:.3f} | {tz / ta:.1f} | {falls(robot, z.motion, controllers)} | "
        f"{z.message} |"
    )


def plot(path: Path, robot, alm_pz, motion, title: str) -> None:
    """The plan's ZMP over time: alm's (upper body only, pelvis and legs standing) and alm_zmp's
    (whole body, bench.wholebodycheck), with the soles' hull extent; alm_zmp's pelvis offsets."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bench.wholebodycheck import check_whole_body, pelvis_spline

    _, wb = check_whole_body(robot, motion, pelvis_spline(motion), 1000.0)
    hull = StandingBody(robot).hull
    fig, ax = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for k, name in enumerate("xy"):
        ax[k].plot(alm_pz.times, alm_pz.zmp_xy[:, k], lw=0.8, label="alm (upper body only)")
        ax[k].plot(wb.times, wb.zmp_xy[:, k], lw=0.8, label="alm_zmp (whole body)")
        for v in (hull[:, k].min(), hull[:, k].max()):
            ax[k].axhline(v, color="k", lw=0.6, ls="--")
        ax[k].set_ylabel(f"ZMP {name} (m)")
    ax[0].legend(loc="upper right", fontsize=8)
    off = motion.extras["pelvis_offset"]
    for k, name in enumerate("xyz"):
        ax[2].plot(motion.frame_times, off[:, k], lw=0.8, label=f"pelvis {name}")
    ax[2].set_ylabel("pelvis offset (m)")
    ax[2].set_xlabel("time (s)")
    ax[2].legend(loc="upper right", fontsize=8)
    fig.suptitle(title + " (plan ZMP; dashed: the soles' hull)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", default="cmu_02_05,cmu_05_12", help="name prefixes, run in this order ('' = all)")
    ap.add_argument("--robots", default="talos,g1")
    ap.add_argument("--window", default=None, help="a:b seconds of every clip")
    ap.add_argument("--plot", default=None, help="folder for one ZMP-over-time PNG per clip x robot")
    ap.add_argument("--replay", default="held,wbc", help="controllers to replay alm_zmp's plan with ('' = none)")
    args = ap.parse_args()
    wanted = [c for c in args.clips.split(",") if c] or [""]
    found = find_clips(clip_search_path())
    clips = [p for w in wanted for p in found if p.name.startswith(w)]  # in the order asked
    print(
        "| clip | robot | alm | alm upper-only ZMP mm | alm s | alm_zmp | whole-body ZMP mm | torque | speed | "
        "position rad | alm_zmp s | joint RMSE / alm | keypoint RMSE / alm | time / alm | alm_zmp replays | message |"
    )
    print("|" + "---|" * 16)
    for path in clips:
        human = load_clip(path)
        if args.window:
            a, b = (float(v) for v in args.window.split(":"))
            human = human.window(a, min(b, human.duration_s))
        for name in args.robots.split(","):
            robot = load_robot(name)
            ctl = [c for c in args.replay.split(",") if c]
            print(row(path.stem, robot, build_problem(human, robot), args.plot, ctl), flush=True)


if __name__ == "__main__":
    main()
