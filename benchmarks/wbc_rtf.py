"""Real-time factor of the `wbc` replay (closed loop, MuJoCo at 1 kHz, the QP at the controller's
rate), beside `held` (open loop, mujoco.rollout), both robots, one core.

    python benchmarks/wbc_rtf.py [--seconds 10] [--repeats 2] [--rates 250,500,1000]

The motion: benchmarks/replay_rtf.py's arm swing (0.3 rad, 0.5 Hz) for `--seconds`, after the 1 s
settling and before the 1 s hold. Reported per robot and control rate: the whole
`bench.replay.replay` call as simulated seconds per wall-clock second and per CPU second (this
process; steadier on a loaded machine), the QP's own solve time (DAQP, median and 95th percentile
per control step) and the whole control step (state conversion, pinocchio terms, QP build and
solve: the policy's time per call that solves). BLAS is held to one thread. The best of
`--repeats` runs is kept.

Why 250 Hz is the default control rate: the fastest loops the QP closes are the feet's (kp 400
s^-2, 3.2 Hz) and the pelvis's (kp 200 s^-2, 2.3 Hz), the centre of mass's is 1.2 Hz (kp 60 s^-2);
250 Hz is 80x the fastest. The upper body's joint PD runs in MuJoCo's actuators at 1 kHz, and
between solves the legs' velocity actuators hold each joint to the QP's acceleration at 1 kHz.
1 kHz control gave the same fall on a Talos walk clip as 250 Hz (a fault fixed since by gains,
not by rate).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

from bench.replay import replay
from bench.replay.controllers import wbc as wbc_module
from bench.replay.controllers.wbc import Wbc, WbcConfig
from bench.robots import load_robot, robot_names


def swing(robot, seconds: float):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from replay_rtf import swing_motion

    return swing_motion(robot, seconds)


def timed(robot, motion, controller) -> tuple[dict, float, float, list[float]]:
    """(metrics, wall s, cpu s, per-call times of the solving policy calls in s)."""
    calls: list[float] = []
    solve = wbc_module.WbcPolicy._solve

    def timed_solve(self, k, qpos, qvel):
        t0 = time.perf_counter()
        solve(self, k, qpos, qvel)
        calls.append(time.perf_counter() - t0)

    wbc_module.WbcPolicy._solve = timed_solve
    try:
        c0, w0 = time.process_time(), time.perf_counter()
        m = replay(robot, motion, controller=controller).metrics
        return m, time.perf_counter() - w0, time.process_time() - c0, calls
    finally:
        wbc_module.WbcPolicy._solve = solve


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--rates", default="250,500,1000")
    ap.add_argument("--robots", default=",".join(robot_names()))
    a = ap.parse_args()
    print("| robot | controller | control Hz | fell | RTF wall | RTF cpu | QP solve us (med / p95) | step us (med) |")
    print("|---|---|---:|---|---:|---:|---:|---:|")
    with threadpool_limits(1):
        for name in a.robots.split(","):
            robot = load_robot(name)
            motion = swing(robot, a.seconds)
            replay(robot, motion)  # warm-up: models and caches
            cases = [("held", "held", None)]
            cases += [("wbc", Wbc(WbcConfig(control_hz=float(r))), float(r)) for r in a.rates.split(",")]
            for label, ctl, rate in cases:
                best = None
                for _ in range(a.repeats):
                    run = timed(robot, motion, ctl)
                    if best is None or run[1] < best[1]:
                        best = run
                m, wall, cpu, calls = best
                sim = m["sim_time_s"]
                qp = ""
                step = ""
                if label == "wbc":
                    qp = f"{m['wbc_qp_solve_us_median']:.0f} / {m['wbc_qp_solve_us_p95']:.0f}"
                    step = f"{np.median(calls) * 1e6:.0f}"
                hz = f"{rate:g}" if rate else "-"
                print(f"| {name} | {label} | {hz} | {m['fell']} | {sim / wall:.2f} | {sim / cpu:.2f} | {qp} | {step} |")


if __name__ == "__main__":
    main()
