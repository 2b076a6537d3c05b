"""Time stretch, fidelity and solve time of `toppra` vs `alm`, per clip x robot.

    python benchmarks/toppra_vs_alm.py [--clips NAME,NAME] [--robots talos,g1] [--dir DIR]...
                                       [--json OUT] [--md OUT] [--from-json IN]

One Problem per clip x robot (bench.reference, as `mimicbench retarget` builds it), both methods
on it with their default settings, each motion through the independent 1 kHz plan check and the
time-normalised fidelity (bench.plancheck). Columns: status, time stretch (motion / clip
duration; alm's also without its lead-in and lead-out), alm's parts of it (Algorithm 1's
velocity stretch, the largest torque stretch of an interval, the lead-in + lead-out from and to
the rest postures, s), fidelity (joint RMSE rad, keypoint RMSE m; toppra's equals the kinematic
plan's: same path), toppra's smallest margin, the plan check's worst velocity and torque
ratios, and solve time (toppra's includes the kinematic path it re-times, in brackets; the
rows also keep each method's CPU time, `cpu_s`, fairer than wall time on a shared machine).
`--clips` keeps the clips whose names contain one of the given strings (default: every .bvh clip
on the search path: --dir, else $MIMICBENCH_CLIPS, else ../shared/clips).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import methods
from bench.clips import find_clips, load_clip
from bench.plancheck import check_plan, fidelity
from bench.reference import build_problem
from bench.robots import load_robot

METHODS = ("toppra", "alm")


def clip_dirs(given: list[str]) -> list[Path]:
    if given:
        return [Path(d) for d in given]
    env = os.environ.get("MIMICBENCH_CLIPS")
    if env:
        return [Path(p) for p in env.split(os.pathsep) if p]
    shared = Path(__file__).resolve().parents[2] / "shared" / "clips"
    return [shared] if shared.is_dir() else []


def run_one(problem, name: str) -> dict:
    method = methods.get(name)
    t0, c0 = time.perf_counter(), time.process_time()
    res = method.retarget(problem, methods.make_config(method))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0  # CPU time: fair on a shared machine
    row = {"status": res.status, "message": res.message, "solve_time_s": res.solve_time_s, "wall_s": wall, "cpu_s": cpu}
    if res.motion is None:
        return row
    chk = check_plan(problem.model, problem.limits, res.motion)
    fid = fidelity(problem, res.motion)
    row |= {
        "time_stretch": res.motion.duration_s / problem.duration_s,
        "torque_ratio": chk.max_torque_ratio,
        "velocity_ratio": chk.max_velocity_ratio,
        "position_violation_rad": chk.max_position_violation_rad,
        "joint_rmse_rad": fid.joint_rmse_rad,
        "keypoint_rmse_m": fid.keypoint_rmse_m,
    }
    log = res.log
    if name == "alm":
        row |= {
            "algorithm1_stretch": log.get("algorithm1_stretch"),
            "torque_stretch_max": log.get("torque_stretch_max"),
            "lead_s": (log.get("lead_in_s") or 0.0) + (log.get("lead_out_s") or 0.0),
            "slowdown_tries": len(log.get("slowdown_tries", [])),
        }
    else:
        tries = log.get("tries", [])
        row |= {
            "tries": len(tries),
            "min_margin": tries[-1]["min_margin"] if tries else float("nan"),
            "path_solve_s": log.get("timings_s", {}).get("path"),
        }
    return row


def no_lead(row: dict) -> float | None:
    """alm's stretch without its lead-in and lead-out (from and to the rest postures)."""
    a, clip_s = row["alm"], row.get("clip_duration_s")
    if clip_s is None or a.get("time_stretch") is None or a.get("lead_s") is None:
        return None
    return a["time_stretch"] - a["lead_s"] / clip_s


def table(rows: list[dict]) -> str:
    def f(v, fmt):
        return "" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, fmt)

    head = (
        "| clip | robot | status toppra / alm | stretch toppra | stretch alm (without lead) "
        "| alm: Alg. 1 / torque / lead s "
        "| joint RMSE rad toppra / alm | keypoint RMSE m toppra / alm | toppra min margin "
        "| vel. ratio toppra / alm | torque ratio toppra / alm | solve s toppra (path) / alm |"
    )
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        t, a = r["toppra"], r["alm"]
        lines.append(
            f"| {r['clip']} | {r['robot']} | {t['status']} / {a['status']} "
            f"| {f(t.get('time_stretch'), '.3f')} | {f(a.get('time_stretch'), '.3f')} ({f(no_lead(r), '.3f')}) "
            f"| {f(a.get('algorithm1_stretch'), '.2f')} / {f(a.get('torque_stretch_max'), '.2f')} / "
            f"{f(a.get('lead_s'), '.2f')} "
            f"| {f(t.get('joint_rmse_rad'), '.4f')} / {f(a.get('joint_rmse_rad'), '.4f')} "
            f"| {f(t.get('keypoint_rmse_m'), '.4f')} / {f(a.get('keypoint_rmse_m'), '.4f')} "
            f"| {f(t.get('min_margin'), '.3f')} "
            f"| {f(t.get('velocity_ratio'), '.3f')} / {f(a.get('velocity_ratio'), '.3f')} "
            f"| {f(t.get('torque_ratio'), '.3f')} / {f(a.get('torque_ratio'), '.3f')} "
            f"| {f(t.get('solve_time_s'), '.1f')} ({f(t.get('path_solve_s'), '.1f')}) "
            f"/ {f(a.get('solve_time_s'), '.1f')} |"
        )
    notes = [f"- {r['clip']} x {r['robot']}, {m}: {r[m]['message']}" for r in rows for m in METHODS if r[m]["message"]]
    return "\n".join(lines + [""] + summary(rows) + ([""] + notes if notes else []))


def summary(rows: list[dict]) -> list[str]:
    """Per robot: median (worst) time stretch of each method, and how often each is the slower."""
    out = []
    for robot in dict.fromkeys(r["robot"] for r in rows):
        mine = [r for r in rows if r["robot"] == robot]
        t = np.array([r["toppra"].get("time_stretch", np.nan) for r in mine], float)
        a = np.array([r["alm"].get("time_stretch", np.nan) for r in mine], float)
        b = np.array([np.nan if no_lead(r) is None else no_lead(r) for r in mine], float)
        ok = [sum(r[m]["status"] == "ok" for r in mine) for m in METHODS]
        out.append(
            f"- {robot}: time stretch median (worst) toppra {np.nanmedian(t):.3f} ({np.nanmax(t):.3f}), "
            f"alm {np.nanmedian(a):.3f} ({np.nanmax(a):.3f}), alm without lead "
            f"{np.nanmedian(b) if np.isfinite(b).any() else np.nan:.3f}; alm slower on {int(np.sum(a > t))} "
            f"of {len(mine)}; ok: toppra {ok[0]}, alm {ok[1]}"
        )
    return out


def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "?"


def header(commit: str) -> str:
    return (
        f"- date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, git {commit}, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}\n"
        "- command: python benchmarks/toppra_vs_alm.py " + " ".join(sys.argv[1:]) + "\n"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", action="append", default=[], help="a clip folder (repeatable)")
    ap.add_argument("--clips", default="", help="comma-separated substrings of clip names to keep")
    ap.add_argument("--robots", default="talos,g1")
    ap.add_argument("--json", type=Path, help="also write the rows here (rewritten after every clip x robot)")
    ap.add_argument("--md", type=Path, help="also write the table here")
    ap.add_argument("--from-json", type=Path, help="print the table of rows written by --json, run nothing")
    args = ap.parse_args(argv)
    if args.from_json:
        print(table(json.loads(args.from_json.read_text())))
        return 0
    commit = git_commit()  # the code that runs (taken before, not after, a long run)
    clips = [c for c in find_clips(clip_dirs(args.dir)) if c.suffix == ".bvh"]
    if args.clips:
        keep = args.clips.split(",")
        clips = [c for c in clips if any(k in c.stem for k in keep)]
    rows = []
    for clip in clips:
        human = load_clip(clip)
        for robot in args.robots.split(","):
            t0 = time.perf_counter()
            problem = build_problem(human, load_robot(robot))
            row = {"clip": clip.stem, "robot": robot, "clip_duration_s": problem.duration_s}
            row["problem_s"] = time.perf_counter() - t0
            for name in METHODS:
                row[name] = run_one(problem, name)
            rows.append(row)
            print(table([row]).splitlines()[2], file=sys.stderr, flush=True)
            if args.json:
                args.json.write_text(json.dumps(rows, indent=1))
    text = table(rows)
    print(text)
    if args.md:
        args.md.write_text("# toppra vs alm\n\n" + header(commit) + "\n" + text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
