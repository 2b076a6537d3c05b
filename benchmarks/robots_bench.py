"""Timings of the robot library: load (Pinocchio), MuJoCo build, check, simulation speed.

    python benchmarks/robots_bench.py [NAME ...]

Each robot is built in a fresh process state (the per-process cache is cleared first).
"""

from __future__ import annotations

import sys
import time

import mujoco

from bench.robots import load_robot, robot_names
from bench.robots.agreement import body_agreement, inverse_dynamics_diff
from bench.robots.robot import _load
from bench.robots.standing import stand


def bench(name: str) -> dict[str, float]:
    _load.cache_clear()
    t = time.perf_counter()
    robot = load_robot(name)
    t_load = time.perf_counter() - t
    t = time.perf_counter()
    load_robot(name)
    t_again = time.perf_counter() - t
    t = time.perf_counter()
    model = robot.mj_model()
    t_mj = time.perf_counter() - t
    t = time.perf_counter()
    robot.mj_model()
    t_copy = time.perf_counter() - t
    t = time.perf_counter()
    body_agreement(robot, model)
    inverse_dynamics_diff(robot, model)
    t_agree = time.perf_counter() - t
    t = time.perf_counter()
    stand(robot, duration_s=10.0)
    t_stand = time.perf_counter() - t
    data = mujoco.MjData(model)
    data.qpos[:] = robot.mj.standing_qpos
    data.ctrl[:] = robot.mj.standing_ctrl
    t = time.perf_counter()
    for _ in range(5000):
        mujoco.mj_step(model, data)
    rtf = 5000 * model.opt.timestep / (time.perf_counter() - t)
    return {
        "load_s": t_load,
        "load_again_s": t_again,
        "mj_build_s": t_mj,
        "mj_model_copy_s": t_copy,
        "agreement_s": t_agree,
        "stand_10s_s": t_stand,
        "realtime_factor": rtf,
    }


def main(names: list[str]) -> None:
    for name in names or robot_names():
        row = bench(name)
        print(name, " ".join(f"{k}={v:.4g}" for k, v in row.items()))


if __name__ == "__main__":
    main(sys.argv[1:])
