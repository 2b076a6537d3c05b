"""Replay saved plans two ways and compare every replay figure: the check behind a replay change.

    python benchmarks/replay_plans.py MOTIONS_DIR [--method alm] [--robots g1,talos]
        [--controllers held] [--clips a,b] [--against full|MODEL_VARIANT] [--rows runs.parquet]

Each plan file (`motions/<clip>__<robot>__<method>__<key>.npz` of a run folder, one per controller
row: the plans of one clip x robot x method are the same plan) is replayed as the suite replays it
(`bench.replay.replay`, no log) twice:

- `--against full` (the default): with the early stop after a fall (the default) and simulated
  to the end (`stop_after_fall_s=None`);
- `--against NAME`: the model as built and the model with `replay_rtf.py`'s variant NAME (both
  with the early stop), e.g. `--against "convex hulls of <= 64 vertices"`.

It prints one line per plan (fell / fall time / reason both ways, the CPU seconds of each) and
every metric that differs (timings aside: bench.results.is_timing), and at the end the fields that
differed anywhere. With `--rows` (the run folder's runs.parquet) it also says whether the fall
outcome agrees with the row's.
`--clips` keeps the plans of clips whose names start with one of these.
"""

from __future__ import annotations

import argparse
import collections
import math
import sys
import time
from pathlib import Path

import numpy as np

from bench.motion import load_motion
from bench.replay import replay, replay_model
from bench.results import is_timing
from bench.robots import load_robot


def same(a, b) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
    return a == b


def variant_model(robot, name: str):
    sys.path.insert(0, str(Path(__file__).parent))
    import replay_rtf

    from bench.replay.model import ReplayModel, robot_layout

    change = dict(replay_rtf.VARIANTS)[name]
    spec = robot.mj_spec()
    change(spec)
    return ReplayModel(spec, robot_layout(robot))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("motions", type=Path)
    ap.add_argument("--method", default="alm")
    ap.add_argument("--robots", default="g1,talos")
    ap.add_argument("--controllers", default="held")
    ap.add_argument("--clips", default="")
    ap.add_argument("--against", default="full")
    ap.add_argument("--rows", type=Path, default=None)
    args = ap.parse_args()
    rows = None
    if args.rows is not None:
        import pandas as pd

        rows = pd.read_parquet(args.rows)
    robots = {name: load_robot(name) for name in args.robots.split(",")}
    for robot in robots.values():
        replay_model(robot)  # compiled once, not timed
    controllers = args.controllers.split(",")
    files = sorted(args.motions.glob(f"*__*__{args.method}__*.npz"))
    seen, differs = set(), collections.Counter()
    cpu = collections.Counter()
    n = 0
    for path in files:
        clip, robot_name, method, _ = path.stem.split("__")
        keep = not args.clips or clip.startswith(tuple(args.clips.split(",")))
        if robot_name not in robots or (clip, robot_name) in seen or not keep:
            continue
        seen.add((clip, robot_name))
        robot = robots[robot_name]
        motion, _ = load_motion(path)
        if args.against == "full":
            ways = ({}, {"stop_after_fall_s": None})
        else:
            ways = ({}, {"model": variant_model(robot, args.against)})
        for controller in controllers:
            out = []
            for i, kw in enumerate(ways):
                t = time.process_time()
                m = replay(robot, motion, controller=controller, **kw).metrics
                cpu[i] += time.process_time() - t
                out.append((m, time.process_time() - t))
            (a, ca), (b, cb) = out
            n += 1
            diff = [k for k in sorted(set(a) | set(b)) if not is_timing(k) and not same(a.get(k), b.get(k))]
            differs.update(diff)
            row = ""
            if rows is not None:
                key = (rows["clip"] == clip) & (rows["robot"] == robot_name) & (rows["method"] == method)
                r = rows[key & (rows["controller"] == controller)]
                if len(r):
                    fell = bool(r["sim_fell"].iloc[0])
                    row = f" | row fell {fell} ({'agrees' if fell == a['fell'] else 'DIFFERS'})"
            print(
                f"{clip} {robot_name} {controller}: fell {a['fell']}/{b['fell']} at {a['fall_time_s']}/"
                f"{b['fall_time_s']} ({a['fall_reason']}/{b['fall_reason']}), sim {a['sim_time_s']:.2f}/"
                f"{b['sim_time_s']:.2f} s, CPU {ca:.2f}/{cb:.2f} s{row}"
            )
            for k in diff:
                print(f"    {k}: {a.get(k)!r} / {b.get(k)!r}")
            sys.stdout.flush()
    print(f"\n{n} replays; CPU {cpu[0]:.1f} s / {cpu[1]:.1f} s ({args.against})")
    print("fields that differ: " + (", ".join(f"{k} ({c})" for k, c in differs.most_common()) or "none"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
