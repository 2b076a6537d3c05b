"""Replay saved motions under each controller and print one JSON line per motion x controller.

    python benchmarks/replay_controllers.py MOTIONS_DIR_OR_FILES... [--controllers held,wbc] [--out FILE.jsonl]
        [--wbc KEY=VALUE]...   # a WbcConfig field for `wbc` (--wbc governor=false, --wbc gains.w_upper=100)

Used for issue 14's figures: every alm plan of the public clips (`mimicbench run --methods alm
--out DIR`, then DIR/motions) replayed under `held` and `wbc`; `--summary FILE.jsonl` prints the
fall rates per controller and the runs that stand under held and fall under wbc.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

KEYS = (
    "fell",
    "fall_time_s",
    "min_zmp_margin_m",
    "median_zmp_margin_m",
    "joint_rmse_rad",
    "hand_error_m",
    "max_torque_demand_ratio",
    "plan_zmp_min_margin_m",
    "sim_time_s",
    "wall_time_s",
    "real_time_factor",
)


def motions(paths: list[str]) -> list[Path]:
    out: list[Path] = []
    for p in map(Path, paths):
        out += sorted(p.glob("*.npz")) if p.is_dir() else [p]
    return out


def upper_rmse_until(series, t_end: float | None) -> float:
    """Upper-body joint RMSE over the motion, up to t_end (s from the start of the motion, as a
    row's fall_time_s; the series' times count from the start of the replay)."""
    t = series.times
    keep = (t >= series.settle_s) & (t <= series.settle_s + series.motion_s)
    if t_end is not None:
        keep &= t <= series.settle_s + t_end
    return float(np.sqrt(np.mean((series.q[keep] - series.q_ref[keep]) ** 2))) if keep.any() else float("nan")


def wbc_config(settings: list[str]):
    """The `wbc` controller with WbcConfig fields set from KEY=VALUE (JSON values: true, 0.05, null)."""
    from bench.replay.controllers.wbc import Wbc, WbcConfig
    from bench.replay.controllers.wbc_qp import Gains

    values, gains = {}, {}
    for item in settings:
        key, _, value = item.partition("=")
        if key.startswith("gains."):  # a Gains field: gains.w_upper=100
            gains[key.removeprefix("gains.")] = json.loads(value)
        else:
            values[key] = json.loads(value)
    return Wbc(WbcConfig(**values, gains=Gains(**gains)))


def run(paths: list[str], controllers: list[str], out, wbc_settings: list[str] = ()) -> None:
    from bench.motion import load_motion
    from bench.replay import replay
    from bench.robots import load_robot

    wbc = wbc_config(list(wbc_settings)) if wbc_settings else "wbc"

    for path in motions(paths):
        motion = load_motion(path)[0]
        robot = load_robot(motion.robot)
        held_fall = None
        for ctl in controllers:
            t0, c0 = time.perf_counter(), time.process_time()
            res = replay(robot, motion, controller=wbc if ctl == "wbc" else ctl)
            m = res.metrics
            row = {"motion": path.name, "clip": motion.clip, "robot": robot.name, "method": motion.method}
            row["controller"] = ctl
            row.update({k: m.get(k) for k in KEYS})
            row.update({k: v for k, v in m.items() if k.startswith("wbc_")})
            if ctl == controllers[0]:
                held_fall = m["fall_time_s"] if m["fell"] else None
            # tracking over the time the first controller stayed up (issue 14's comparison window)
            row["joint_rmse_while_first_up_rad"] = upper_rmse_until(res.series, held_fall)
            row["wall_s"], row["cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
            print(json.dumps(row), file=out, flush=True)


def summary(path: str) -> None:
    rows = [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]
    by: dict[str, list[dict]] = {}
    for r in rows:
        by.setdefault(r["controller"], []).append(r)
    for ctl, rs in by.items():
        falls = sum(bool(r["fell"]) for r in rs)
        print(f"{ctl}: {falls}/{len(rs)} fell ({100 * falls / max(1, len(rs)):.0f} %)")
    if "held" in by and "wbc" in by:
        held = {r["motion"]: r for r in by["held"]}
        worse = [r["motion"] for r in by["wbc"] if r["fell"] and r["motion"] in held and not held[r["motion"]]["fell"]]
        print("stand under held, fall under wbc:", worse or "none")
        better = [r["motion"] for r in by["wbc"] if not r["fell"] and r["motion"] in held and held[r["motion"]]["fell"]]
        print("fall under held, stand under wbc:", better or "none")
        # tracking over the time held stayed up (the row's joint_rmse_while_first_up_rad)
        pairs = [(held[r["motion"]], r) for r in by["wbc"] if r["motion"] in held]
        ratio = [
            w["joint_rmse_while_first_up_rad"] / h["joint_rmse_while_first_up_rad"]
            for h, w in pairs
            if h["joint_rmse_while_first_up_rad"]
            and w["joint_rmse_while_first_up_rad"] == w["joint_rmse_while_first_up_rad"]
        ]
        if ratio:
            print(f"upper-body RMSE wbc / held while held stands: median {np.median(ratio):.2f}, max {max(ratio):.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="*")
    ap.add_argument("--controllers", default="held,wbc")
    ap.add_argument("--out", default=None)
    ap.add_argument("--summary", default=None)
    ap.add_argument("--wbc", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args()
    if a.summary:
        summary(a.summary)
        return
    if a.out is None:
        run(a.paths, a.controllers.split(","), sys.stdout, a.wbc)
        return
    with open(a.out, "a") as out:
        run(a.paths, a.controllers.split(","), out, a.wbc)


if __name__ == "__main__":
    main()
