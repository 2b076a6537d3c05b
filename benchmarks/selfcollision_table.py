"""Self-collision figures of issue 16 on a few clips: kinematic vs alm without and with the
constraint d_ij >= d_min (plan check at 1 kHz, MuJoCo replay), fidelity and solve time.

    MIMICBENCH_CLIPS=../shared/clips python benchmarks/selfcollision_table.py \
        --clips cmu_02_05,cmu_02_10 --robots talos,g1 [--no-replay] [--seconds 6] \
        [--variants alm,alm+sc] [--replay-variants alm+sc]

One row per clip x robot x variant: status, plan min_self_distance_m (pair), self_collision_fraction,
joint RMSE (time-normalised, the plan check's fidelity), solve time (CPU s), the plan check's
own time (CPU ms per motion-second), and with the replay its robot-robot contact steps over 1 mm and deepest
penetration, fell; for alm with the constraint also the joint RMSE against q_c of the separated
reference it tracks (ref_sep_rmse) and of q_c separated to d_min alone (floor_rmse: near the
least a plan that keeps d_min can deviate). Ratios alm+constraint / alm (and floor_rmse / alm's
RMSE) are printed under the table. `--seconds N` keeps
the first N s of each clip (a cheap subset). Times are CPU time (the machine may be shared).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.clips import find_clips, load_clip  # noqa: E402
from bench.plancheck import check_plan, fidelity  # noqa: E402
from bench.reference import build_problem  # noqa: E402
from bench.robots import load_robot  # noqa: E402
from bench.selfseparate import separate_smoothly  # noqa: E402
from methods import get, make_config  # noqa: E402

VARIANTS = (
    ("kinematic", "kinematic", []),
    ("alm", "alm", ["self_collision=false"]),
    ("alm+sc", "alm", ["self_collision=true"]),
)


def run_one(problem, robot, method: str, overrides: list[str], replay: bool) -> dict:
    m = get(method)
    t0 = time.process_time()  # CPU time: the machine is shared, wall time is not this run's
    res = m.retarget(problem, make_config(m, overrides))
    solve = time.process_time() - t0
    if res.motion is None:
        return {"status": res.status, "error": res.message[:60], "solve_s": solve}
    t1 = time.process_time()
    plan = check_plan(problem.model, problem.limits, res.motion, collision=problem.collision)
    check_ms = (time.process_time() - t1) * 1000 / res.motion.duration_s
    row = {
        "status": res.status,
        "min_d_mm": plan.min_self_distance_m * 1000,
        "pair": plan.min_self_distance_pair,
        "frac": plan.self_collision_fraction,
        "rmse": fidelity(problem, res.motion).joint_rmse_rad,
        "solve_s": solve,
        "check_ms_per_s": check_ms,
    }
    if "self_collision=true" in overrides and problem.collision is not None:
        row.update(_floor(problem, make_config(m, overrides)))
    if replay:
        from bench.replay import replay as run_replay

        out = run_replay(robot, res.motion)
        sim, series = out.metrics, out.series
        row["contact_steps_gt1mm"] = sim.get("self_contact_steps_over_1mm")
        # a robot that falls hits itself on the way down: the steps before the fall apart
        fall = sim.get("fall_time_s")
        pen = series.self_penetration_m
        if pen is not None:
            end = series.settle_s + fall if sim.get("fell") and fall is not None else np.inf
            row["before_fall_gt1mm"] = int(np.count_nonzero((pen > 1e-3) & (series.times < end)))
        row["pen_max_mm"] = 1000 * sim.get("self_penetration_max_m", float("nan"))
        row["fell"] = sim.get("fell")
    return row


def _floor(problem, cfg) -> dict:
    """How much of the fidelity the separation costs: the joint RMSE against q_c of the
    separated q_c that alm tracks (clearance d_min + separate_margin_m) and of q_c separated to
    d_min alone (the least per-frame change in the RMSE's own metric that keeps d_min, smoothed
    like alm's: near the floor of what a plan keeping d_min can reach where q_c goes through the
    body)."""
    col, lim = problem.collision, problem.limits
    rmse = {}
    for key, margin in (("ref_sep_rmse", cfg.separate_margin_m), ("floor_rmse", 0.0)):
        target = np.minimum(col.clearance(cfg.d_min_m) + margin, 0.75 * np.maximum(col.rest_distance, 0.0))
        unit = np.ones(problem.n_joints)
        sep = separate_smoothly(col, problem.q_ref, problem.fps, target, lim.q_min, lim.q_max, unit)
        rmse[key] = float(np.sqrt(np.mean((sep.q - problem.q_ref) ** 2)))
    return rmse


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", default="cmu_02_05,cmu_02_10,cmu_09_12")
    ap.add_argument("--robots", default="talos,g1")
    ap.add_argument("--variants", default=",".join(v[0] for v in VARIANTS))
    ap.add_argument("--no-replay", action="store_true")
    ap.add_argument("--replay-variants", default="", help="replay only these variants (default: all)")
    ap.add_argument("--seconds", type=float, default=0.0, help="keep the first N s of each clip (0: all)")
    args = ap.parse_args()
    dirs = [d for d in os.environ.get("MIMICBENCH_CLIPS", "").split(os.pathsep) if d]
    clips = [c for c in find_clips(dirs) if any(c.name.startswith(p) for p in args.clips.split(","))]
    variants = [v for v in VARIANTS if v[0] in args.variants.split(",")]
    rows = []
    for clip in clips:
        human = load_clip(clip)
        if args.seconds > 0 and human.duration_s > args.seconds:
            human = human.window(0.0, args.seconds)
        for rname in args.robots.split(","):
            robot = load_robot(rname)
            problem = build_problem(human, robot)
            for label, method, overrides in variants:
                row = {"clip": human.name[:28], "robot": rname, "variant": label}
                replay = not args.no_replay and (not args.replay_variants or label in args.replay_variants.split(","))
                row.update(run_one(problem, robot, method, overrides, replay))
                rows.append(row)
                print(" | ".join(_fmt(v) for v in row.values()), flush=True)
    _ratios(rows)


def _fmt(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _ratios(rows: list[dict]) -> None:
    base = {(r["clip"], r["robot"]): r for r in rows if r["variant"] == "alm"}
    for r in rows:
        b = base.get((r["clip"], r["robot"]))
        if r["variant"] == "alm+sc" and b is not None and "rmse" in r and "rmse" in b:
            rmse, solve = r["rmse"] / b["rmse"], r["solve_s"] / b["solve_s"]
            floor = f", floor x{r['floor_rmse'] / b['rmse']:.3f}" if "floor_rmse" in r else ""
            print(f"{r['clip']} {r['robot']}: rmse x{rmse:.3f}, solve time x{solve:.2f}{floor}")


if __name__ == "__main__":
    main()
