"""Real-time factor of the `wbc` replay (closed loop, MuJoCo at 1 kHz, the QP at the controller's
rate), beside `held` (open loop, mujoco.rollout), both robots, one core.

    python benchmarks/wbc_rtf.py [--seconds 10] [--repeats 2] [--rates 250,500,1000]

The motion: benchmarks/replay_rtf.py's arm swing (0.3 rad, 0.5 Hz) for `--seconds`, after the 1 s
settling and before the 1 s hold. Reported per robot and control rate: the whole
`bench.replay.replay` call as simulated seconds per wall-clock second and per CPU second (this
process; steadier on a loaded machine), the QP's own solve time (DAQP, median and 95th percentile
per control step) and the whole control step (state conversion, pinocchio terms, QP build and
solve: the policy's time per call that solves). BLAS is held to one thread. The best of
`--repeats` runs (least CPU time) is kept. `--breakdown` adds the CPU time per simulated millisecond split into
the QP solve (DAQP), the rest of the control step (pinocchio, task assembly), the policy's
per-step actuator update, MuJoCo's own step (a bare `mj_step` of the same model) and the rest
(the Python stepping loop, recording, scoring, the replay's set-up).

Why 250 Hz is the default control rate: the fastest loops the QP closes are the feet's (kp 400
s^-2, 3.2 Hz) and the pelvis's (kp 200 s^-2, 2.3 Hz), the centre of mass's is 1.2 Hz (kp 60 s^-2);
250 Hz is 80x the fastest. The upper body's joint PD runs in MuJoCo's actuators at 1 kHz, and
between solves the legs' velocity actuators hold each joint to the QP's acceleration at 1 kHz.
1 kHz control gave the same fall on a Talos walk clip as 250 Hz (a fault fixed since by gains,
not by rate). 125 Hz (39x the feet's loop) gave the same falls and the same punch tracking on the
24 alm plans of the default suite (benchmarks/results/wbc_alm_plans.md) at about 1.4x the speed of
250 Hz; it is not the default because the other methods' plans were not replayed at it.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from replay_rtf import bare_step_us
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


def timed(robot, motion, controller) -> tuple[dict, float, float, list[float], float]:
    """(metrics, wall s, cpu s, per-call CPU times of the solving policy calls in s, CPU s of
    every policy call together)."""
    calls: list[float] = []
    total = [0.0]
    solve, call = wbc_module.WbcPolicy._solve, wbc_module.WbcPolicy.__call__

    def timed_solve(self, k, qpos, qvel):
        t0 = time.process_time()
        solve(self, k, qpos, qvel)
        calls.append(time.process_time() - t0)

    def timed_call(self, k, qpos, qvel):
        t0 = time.process_time()
        out = call(self, k, qpos, qvel)
        total[0] += time.process_time() - t0
        return out

    wbc_module.WbcPolicy._solve, wbc_module.WbcPolicy.__call__ = timed_solve, timed_call
    try:
        c0, w0 = time.process_time(), time.perf_counter()
        m = replay(robot, motion, controller=controller).metrics
        return m, time.perf_counter() - w0, time.process_time() - c0, calls, total[0]
    finally:
        wbc_module.WbcPolicy._solve, wbc_module.WbcPolicy.__call__ = solve, call


def bare_step_cpu_us(robot, steps: int = 2000) -> float:
    """CPU us of one mj_step of the replay model, standing (the physics alone)."""
    from bench.replay import replay_model

    return bare_step_us(robot, steps, model=replay_model(robot).model, clock=time.process_time)


def breakdown(m: dict, cpu: float, calls: list[float], policy_s: float, step_us: float) -> str:
    """CPU us per simulated millisecond (one 1 kHz step): QP, rest of the control step,
    per-step actuator update, MuJoCo, rest."""
    n = m["sim_time_s"] * 1e3
    qp = m["wbc_qp_solve_us_median"] * m["wbc_qp_solves"] / n  # median x count: DAQP
    control = sum(calls) * 1e6 / n - qp
    update = (policy_s - sum(calls)) * 1e6 / n
    rest = cpu * 1e6 / n - qp - control - update - step_us
    parts = f"QP {qp:.0f} + control {control:.0f} + update {update:.0f} + MuJoCo {step_us:.0f} + rest {rest:.0f}"
    return f"{cpu * 1e6 / n:.0f} = {parts}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--rates", default="250,500,1000")
    ap.add_argument("--robots", default=",".join(robot_names()))
    ap.add_argument("--breakdown", action="store_true")
    a = ap.parse_args()
    head = "| robot | controller | control Hz | fell | RTF wall | RTF cpu | QP solve us (med / p95) |"
    head += " control step us (med) |"
    print(head + (" CPU us per 1 kHz step |" if a.breakdown else ""))
    print("|---|---|---:|---|---:|---:|---:|---:|" + ("---|" if a.breakdown else ""))
    with threadpool_limits(1):
        for name in a.robots.split(","):
            robot = load_robot(name)
            motion = swing(robot, a.seconds)
            replay(robot, motion)  # warm-up: models and caches
            step_us = bare_step_cpu_us(robot) if a.breakdown else 0.0
            cases = [("held", "held", None)]
            cases += [("wbc", Wbc(WbcConfig(control_hz=float(r))), float(r)) for r in a.rates.split(",")]
            for label, ctl, rate in cases:
                best = None
                for _ in range(a.repeats):
                    run = timed(robot, motion, ctl)
                    if best is None or run[2] < best[2]:  # the least CPU time
                        best = run
                m, wall, cpu, calls, policy_s = best
                sim = m["sim_time_s"]
                qp = step = split = ""
                if label == "wbc":
                    qp = f"{m['wbc_qp_solve_us_median']:.0f} / {m['wbc_qp_solve_us_p95']:.0f}"
                    step = f"{np.median(calls) * 1e6:.0f}"
                    split = breakdown(m, cpu, calls, policy_s, step_us)
                hz = f"{rate:g}" if rate else "-"
                row = f"| {name} | {label} | {hz} | {m['fell']} | {sim / wall:.2f} | {sim / cpu:.2f} | {qp} | {step} |"
                print(row + (f" {split} |" if a.breakdown else ""))


if __name__ == "__main__":
    main()
