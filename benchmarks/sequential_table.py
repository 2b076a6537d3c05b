"""Per-stage limit ratios of the sequential method on every clip x robot, from one run.

    python benchmarks/sequential_table.py [--clips DIR] [--robots talos,g1] [--set KEY=VALUE]... [--json OUT]

For each clip and robot: the velocity and torque ratios (max |value| / limit) after each stage
(kinematic, then the configured order), the final 1 kHz plan check (bench.plancheck, independent
of the solver), status, time (the whole run: reference, stages, plan check; and the torque stage's
own), and which earlier limit a later stage broke again. Prints one
markdown table and the list of re-violations.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from bench.clips import find_clips
from bench.pipeline import retarget_clip


def clip_dirs(given: list[str]) -> list[Path]:
    if given:
        return [Path(d) for d in given]
    env = os.environ.get("MIMICBENCH_CLIPS")
    if env:
        return [Path(p) for p in env.split(os.pathsep) if p]
    shared = Path(__file__).resolve().parents[2] / "shared" / "clips"
    return [shared] if shared.is_dir() else []


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", action="append", default=[])
    ap.add_argument("--robots", default="talos,g1")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--only", default="", help="comma-separated substrings of clip names to keep")
    ap.add_argument("--json", type=Path, help="also write the rows here")
    ap.add_argument("--from-json", type=Path, help="print the table of rows written by --json, run nothing")
    args = ap.parse_args(argv)
    if args.from_json:
        print(table(json.loads(args.from_json.read_text())))
        return 0
    clips = [c for c in find_clips(clip_dirs(args.clips)) if c.suffix == ".bvh"]
    if args.only:
        keep = args.only.split(",")
        clips = [c for c in clips if any(k in c.name for k in keep)]
    rows = []
    for robot in args.robots.split(","):
        for clip in clips:
            t0 = time.perf_counter()
            run = retarget_clip(clip, robot, "sequential", args.overrides)
            res = run.result
            row = {
                "clip": clip.stem,
                "robot": robot,
                "status": res.status,
                "message": res.message,
                "time_s": time.perf_counter() - t0,
                "stages": res.log.get("stages", []),
                "re_violated": res.log.get("re_violated", []),
                "plan": run.plan.limits_dict() if run.plan is not None else None,
                "fidelity": run.fidelity._asdict() if run.fidelity is not None else None,
            }
            rows.append(row)
            print(f"# {robot} {clip.stem}: {res.status} in {row['time_s']:.0f} s {res.message}", file=sys.stderr)
    print(table(rows))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=float))
    return 0


def table(rows: list[dict]) -> str:
    order = []
    for row in rows:
        for st in row["stages"]:
            if st["stage"] not in order:
                order.append(st["stage"])
    head = ["robot", "clip", "status"]
    for name in order:
        head += [f"{name[:4]} vel", f"{name[:4]} tau"]
    head += ["plan vel", "plan tau", "plan pos rad", "joint rmse", "s", "torque s", "re-violated"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        stages = {st["stage"]: st for st in row["stages"]}
        cells = [row["robot"], row["clip"].removeprefix("cmu_")[:28], row["status"]]
        for name in order:
            st = stages.get(name)
            cells += [f"{st['max_velocity_ratio']:.2f}", f"{st['max_torque_ratio']:.2f}"] if st else ["-", "-"]
        plan, fid = row["plan"], row["fidelity"]
        if plan:
            cells += [f"{plan['max_velocity_ratio']:.2f}", f"{plan['max_torque_ratio']:.2f}"]
            cells.append(f"{plan['max_position_violation_rad']:.3f}")
        else:
            cells += ["-"] * 3
        cells += [f"{fid['joint_rmse_rad']:.3f}" if fid else "-", f"{row['time_s']:.0f}"]
        cells.append(f"{stages['torque']['time_s']:.1f}" if "torque" in stages else "-")
        cells.append("; ".join(row["re_violated"]) or "none")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
