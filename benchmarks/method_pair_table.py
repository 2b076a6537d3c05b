"""Two methods side by side, clip by clip, from a finished run directory (its plans: time stretch,
fidelity, solve time, status, within limits), e.g. toppra against alm:

    python benchmarks/method_pair_table.py RUN_DIR --methods toppra,alm [--out results/toppra_vs_alm.md]

One row per clip x robot (the plan is the same under every controller: the first row is taken).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

COLUMNS = (
    ("status", "status", "{}"),
    ("time_stretch", "stretch", "{:.3f}"),
    ("fidelity_joint_rmse_rad", "joint RMSE rad", "{:.4f}"),
    ("fidelity_keypoint_rmse_m", "keypoint RMSE m", "{:.4f}"),
    ("solve_time_s", "solve s", "{:.1f}"),
    ("plan_within_limits", "within limits", "{}"),
)


def cell(value, fmt: str) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    return fmt.format(value)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--methods", default="toppra,alm")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    from bench.results import read_table

    a, b = args.methods.split(",")
    table = read_table(args.run_dir)
    plans = table.drop_duplicates(["clip", "robot", "method"])
    head = ["clip", "robot"] + [f"{name} {m}" for _, name, _ in COLUMNS for m in (a, b)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    medians = {}
    for (clip, robot), part in plans.groupby(["clip", "robot"], sort=True):
        rows = {m: part[part["method"] == m] for m in (a, b)}
        if any(r.empty for r in rows.values()):
            continue
        cells = [str(clip), str(robot)]
        for key, _, fmt in COLUMNS:
            cells += [cell(rows[m].iloc[0].get(key), fmt) for m in (a, b)]
        lines.append("| " + " | ".join(cells) + " |")
    for robot, part in plans.groupby("robot"):
        for m in (a, b):
            s = part[part["method"] == m]["time_stretch"].astype(float)
            medians[(robot, m)] = (float(s.median()), float(s.max()))
    lines += ["", "| robot | " + " | ".join(f"{m} stretch, median (worst)" for m in (a, b)) + " |", "|---|---|---|"]
    for robot in sorted({r for r, _ in medians}):
        lines.append(
            f"| {robot} | " + " | ".join("{:.3f} ({:.3f})".format(*medians[(robot, m)]) for m in (a, b)) + " |"
        )
    text = "\n".join(lines) + "\n"
    if args.out:
        args.out.write_text(text)
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
