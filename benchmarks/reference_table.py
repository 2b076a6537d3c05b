"""How demanding the reference q_c is: per clip x robot, what the kinematic plan (which follows q_c)
asks of the velocity limits, how well it keeps the hands and head, and how often q_c jumps branch.

    python benchmarks/reference_table.py [--clips DIR] [--robots talos,g1] [--only SUBSTR]
                                         [--methods alm] [--save rows.json] [--before rows.json]

Columns: branch switches of q_c (bench.reference.joints), its out-of-limit RMS (rad), the
kinematic plan's max velocity ratio (1 kHz plan check), its hand and head keypoint RMSE against
P_c (m), and with `--methods alm` alm's time stretch. Then per robot the median / worst over the
clips. `--save` writes the rows as JSON; `--before FILE` prints the saved rows next to the new ones (before -> after).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

import methods
from bench.clips import load_clip
from bench.ik import Keypoints
from bench.paths import REPO_ROOT
from bench.plancheck import check_plan
from bench.problem import KEYPOINTS
from bench.reference import build_problem
from bench.robots import load_robot

COLUMNS = ("switches", "ref_out_rms_rad", "kin_vel_ratio", "hand_rmse_m", "head_rmse_m")


def keypoint_rmse(problem, motion) -> tuple[float, float]:
    """(hands, head) RMSE of the motion's keypoints at the frame times against P_c."""
    q = motion.sample(np.asarray(motion.frame_times, float)).q
    P = Keypoints(problem.model, problem.keypoint_frames).trajectory(q)
    err = np.linalg.norm(P - problem.keypoints_ref, axis=-1)  # [T, K]
    head = KEYPOINTS.index("head")
    hands = [k for k in range(len(KEYPOINTS)) if k != head]
    return float(np.sqrt(np.mean(err[:, hands] ** 2))), float(np.sqrt(np.mean(err[:, head] ** 2)))


def measure(path: Path, robot_name: str, with_alm: bool) -> dict:
    human = load_clip(path)
    robot = load_robot(robot_name)
    t0 = time.perf_counter()
    problem = build_problem(human, robot)
    ref_s = time.perf_counter() - t0
    lim = problem.limits
    out_rms = float(np.sqrt(np.mean(np.maximum(problem.q_ref - lim.q_max, lim.q_min - problem.q_ref).clip(0) ** 2)))
    kin = methods.get("kinematic")
    res = kin.retarget(problem, methods.make_config(kin, []))
    plan = check_plan(problem.model, lim, res.motion)
    hand, head = keypoint_rmse(problem, res.motion)
    row = {
        "clip": human.name,
        "robot": robot_name,
        "frames": human.frames,
        "switches": int(problem.branch_switches),
        "ref_out_rms_rad": out_rms,
        "kin_vel_ratio": float(plan.max_velocity_ratio),
        "hand_rmse_m": hand,
        "head_rmse_m": head,
        "ref_s": ref_s,
    }
    if with_alm:
        alm = methods.get("alm")
        r = alm.retarget(problem, methods.make_config(alm, []))
        row["alm_status"] = r.status
        row["alm_stretch"] = float(r.motion.duration_s / problem.duration_s) if r.motion is not None else float("nan")
    return row


def fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def main() -> None:
    ap = argparse.ArgumentParser()
    default = os.environ.get("MIMICBENCH_CLIPS", str(REPO_ROOT.parent / "shared" / "clips"))
    ap.add_argument("--clips", type=Path, default=Path(default))
    ap.add_argument("--robots", default="talos,g1")
    ap.add_argument("--only", default="", help="only clips whose name contains this")
    ap.add_argument("--methods", default="", help="'alm' adds alm's time stretch")
    ap.add_argument("--save", type=Path)
    ap.add_argument("--before", type=Path)
    args = ap.parse_args()
    with_alm = "alm" in args.methods.split(",")
    before = {(r["clip"], r["robot"]): r for r in json.loads(args.before.read_text())} if args.before else {}
    cols = list(COLUMNS) + (["alm_stretch"] if with_alm else [])
    print("| clip | robot | frames | " + " | ".join(cols) + " | ref s |")
    print("|" + "---|" * (len(cols) + 4))
    rows = []
    for path in sorted(args.clips.glob("*.bvh")):
        if args.only not in path.stem:
            continue
        for robot in args.robots.split(","):
            row = measure(path, robot, with_alm)
            rows.append(row)
            old = before.get((row["clip"], robot), {})
            cells = [(fmt(old[c]) + " -> " if c in old else "") + fmt(row[c]) for c in cols]
            print(f"| {row['clip']} | {robot} | {row['frames']} | " + " | ".join(cells) + f" | {row['ref_s']:.1f} |")
    print()
    for robot in args.robots.split(","):
        mine = [r for r in rows if r["robot"] == robot]
        if not mine:
            continue
        cells = []
        for c in cols:
            v = np.array([r[c] for r in mine], float)
            cells.append(f"{c} {np.nanmedian(v):.3g} / {np.nanmax(v):.3g}")
        print(f"{robot} (median / worst over {len(mine)} clips): " + ", ".join(cells))
    if args.save:
        args.save.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
