"""The kinematic baseline (eq. 1) on every clip x robot at the clips' full frame rate.

    python benchmarks/kinematic_baseline.py [--clips DIR] [--robots talos,g1]

Prints a markdown table: plan max torque / velocity ratio (1 kHz RNEA check), fidelity keypoint
RMSE, and the time per frame of the reference (q_c, P_c) and of the kinematic solve.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from bench.clips import load_clip
from bench.paths import REPO_ROOT
from bench.pipeline import retarget_clip
from bench.robots import load_robot


def clips(folder: Path) -> list[tuple[Path, Path | None]]:
    out = [(p, None) for p in sorted(folder.glob("*.bvh"))]
    for amc in sorted((folder / "asfamc").glob("*.amc")):
        out.append((amc, amc.with_name(amc.stem.split("_")[0] + ".asf")))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    default = os.environ.get("MIMICBENCH_CLIPS", str(REPO_ROOT.parent / "shared" / "clips"))
    ap.add_argument("--clips", type=Path, default=Path(default))
    ap.add_argument("--robots", default="talos,g1")
    args = ap.parse_args()
    cols = ["clip", "robot", "frames", "status", "max_torque_ratio", "max_velocity_ratio", "pos. viol. rad",
            "keypoint_rmse_m", "joint_rmse_rad", "ref ms/frame", "kin ms/frame"]  # fmt: skip
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for path, asf in clips(args.clips):
        frames = load_clip(path, asf=asf).frames
        for robot in args.robots.split(","):
            load_robot(robot)
            t0 = time.perf_counter()
            run = retarget_clip(path, robot, "kinematic", asf=asf)
            total = time.perf_counter() - t0
            r = run.record
            kin = run.result.solve_time_s
            ref = total - kin
            name = path.stem if asf is None else f"asfamc/{path.stem}"
            print(
                f"| {name} | {robot} | {frames} | {r['status']} | {r['plan']['max_torque_ratio']:.2f} | "
                f"{r['plan']['max_velocity_ratio']:.2f} | {r['plan']['max_position_violation_rad']:.1e} | "
                f"{r['fidelity']['keypoint_rmse_m']:.3f} | {r['fidelity']['joint_rmse_rad']:.3f} | "
                f"{1e3 * ref / frames:.2f} | {1e3 * kin / frames:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
