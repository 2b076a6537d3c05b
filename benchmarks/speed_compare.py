"""Before/after check of a speed-only change to the reference or to alm: CPU time and the results.

    python benchmarks/speed_compare.py --stage reference --clips cmu_05_04,cmu_02_05 --robots talos,g1 \\
        --out /tmp/after [--against /tmp/before] [--repeat 3]

Each clip x robot: `--stage reference` times bench.reference.build_problem and saves q_ref, the
keypoint targets and the start / end postures; `--stage alm` builds the problem (not timed),
times alm's solve (least CPU time of `--repeat`) and saves the plan sampled at 1 kHz (q, qd and
the RNEA torque) with its status, iterations and objective. Run it on the old code with `--out`,
then on the new one with `--against` the old folder: it prints each case's CPU time both ways
and the largest difference of every saved array (same machine state for both, please: CPU time
still moves with the load). Clips are matched by name under $MIMICBENCH_CLIPS (or --clips-dir).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.clips import find_clips, load_clip  # noqa: E402
from bench.reference import build_problem  # noqa: E402
from bench.robots import load_robot  # noqa: E402


def least_cpu(repeat: int, fn, *args):
    best, out = np.inf, None
    for _ in range(max(1, repeat)):
        t = time.process_time()
        out = fn(*args)
        best = min(best, time.process_time() - t)
    return out, best


def reference_case(human, robot, repeat: int) -> tuple[dict, dict]:
    p, cpu = least_cpu(repeat, build_problem, human, robot)
    arrays = {"q_ref": p.q_ref, "keypoints_ref": p.keypoints_ref, "q_start": p.q_start, "q_end": p.q_end}
    return arrays, {"cpu_s": cpu, "branch_switches": p.branch_switches}


def alm_case(human, robot, repeat: int) -> tuple[dict, dict]:
    from bench.rnea import torques
    from methods import alm

    p = build_problem(human, robot)
    r, cpu = least_cpu(repeat, alm.retarget, p, alm.Config())
    info = {"cpu_s": cpu, "status": r.status, "iterations": r.iterations, "objective": r.log.get("objective")}
    if r.motion is None:
        return {}, info
    t = np.arange(r.motion.t_start, r.motion.t_end, 1e-3)
    s = r.motion.sample(t)
    return {"q": s.q, "qd": s.qd, "tau": torques(p.model, s.q, s.qd, s.qdd)}, info


def compare(out: Path, against: Path, name: str, arrays: dict, info: dict) -> str:
    old = json.loads((against / f"{name}.json").read_text())
    line = f"{name}: CPU {old['cpu_s']:.3f} -> {info['cpu_s']:.3f} s (x{old['cpu_s'] / max(info['cpu_s'], 1e-9):.2f})"
    extra = [f"{k} {old[k]} -> {info[k]}" for k in info if k != "cpu_s" and old.get(k) != info[k]]
    saved = np.load(against / f"{name}.npz")
    for key, value in arrays.items():
        if saved[key].shape != value.shape:
            line += f"; {key}: shape {saved[key].shape} -> {value.shape}"
        else:
            line += f"; max |d {key}| {np.abs(saved[key] - value).max():.2e}"
    return line + ("; " + ", ".join(extra) if extra else "; the rest equal")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", choices=("reference", "alm"), required=True)
    ap.add_argument("--clips", required=True, help="comma-separated clip names (a part of the file name)")
    ap.add_argument("--robots", default="talos,g1")
    ap.add_argument("--clips-dir", type=Path, default=Path(os.environ.get("MIMICBENCH_CLIPS", "../shared/clips")))
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--against", type=Path)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    paths = find_clips([args.clips_dir])
    case = reference_case if args.stage == "reference" else alm_case
    for robot_name in args.robots.split(","):
        robot = load_robot(robot_name)
        build_problem(load_clip(paths[0]).window(0.0, 0.5), robot)  # warm-up: imports, model caches
        for clip in args.clips.split(","):
            match = [p for p in paths if clip in p.name]
            if not match:
                raise SystemExit(f"no clip matching {clip!r} under {args.clips_dir}")
            arrays, info = case(load_clip(match[0]), robot, args.repeat)
            name = f"{clip}_{robot_name}"
            np.savez(args.out / f"{name}.npz", **arrays)
            (args.out / f"{name}.json").write_text(json.dumps(info))
            if args.against:
                print(compare(args.out, args.against, name, arrays, info), flush=True)
            else:
                print(json.dumps({"case": name, **info}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
