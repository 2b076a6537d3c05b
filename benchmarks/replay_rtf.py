"""Real-time factor of the replay (simulated seconds per wall-clock second), both robots, 1 kHz.

    python benchmarks/replay_rtf.py [--seconds 10] [--repeats 3] [--rrd]

The motion: the robot's rest posture with every arm joint swinging (0.3 rad, 0.5 Hz) for
`--seconds`, after the default 1 s settling and before the 1 s hold. Reported per robot: the
bare `mj_step` time of the robot's own model (a Python loop), the replay's rollout alone (C,
with the replay's sensors), and the whole `bench.replay.replay` call (controls, RNEA
feed-forward, rollout, metrics; with `--rrd` also the rerun log). One core: MuJoCo's rollout runs
in this thread. The best of `--repeats` runs is reported (the least disturbed by other load).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from bench.motion import Motion
from bench.replay import replay, replay_model
from bench.robots import load_robot, robot_names


def arm_joints(robot) -> list[int]:
    """Indices of the joints on the hands' chains that the two hands do not share (the arms)."""
    model = robot.upper_model
    chains = []
    for hand in ("left_hand", "right_hand"):
        f = model.getFrameId(robot.keypoint_frames[hand])
        chains.append({model.names[j] for j in model.supports[model.frames[f].parentJoint] if j > 0})
    arms = chains[0] ^ chains[1]
    return [i for i, j in enumerate(robot.upper_joint_names) if j in arms]


def swing_motion(robot, seconds: float) -> Motion:
    times = np.linspace(0.0, seconds, int(seconds * 20) + 1)
    arms = arm_joints(robot)
    phase = np.linspace(0.0, np.pi, len(arms))
    q = np.tile(robot.upper_rest_q, (len(times), 1))
    q[:, arms] += 0.3 * np.sin(2 * np.pi * 0.5 * times[:, None] + phase) * np.sin(np.pi * times[:, None] / seconds)
    q = np.clip(q, robot.limits.q_min, robot.limits.q_max)
    return Motion.from_samples(times, q, robot.upper_joint_names, robot=robot.name)


def bare_step_us(robot, steps: int = 2000) -> float:
    m = robot.mj_model()
    d = mujoco.MjData(m)
    d.qpos[:] = robot.mj.standing_qpos
    d.ctrl[:] = robot.mj.standing_ctrl
    for _ in range(200):
        mujoco.mj_step(m, d)
    t = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d)
    return (time.perf_counter() - t) / steps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rrd", action="store_true", help="also write the rerun log (timed)")
    args = ap.parse_args()
    print(f"{'robot':8} {'mj_step us':>10} {'rollout us/step':>15} {'replay RTF':>10} {'log s':>7}  fell")
    import os

    print(f"# load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    for name in robot_names():
        robot = load_robot(name)
        replay_model(robot)  # compile once, not timed
        motion = swing_motion(robot, args.seconds)
        bare = bare_step_us(robot)
        best = None
        with tempfile.TemporaryDirectory() as tmp:
            for i in range(args.repeats):
                rrd = str(Path(tmp) / f"{name}{i}.rrd") if args.rrd else None
                m = replay(robot, motion, rrd_path=rrd).metrics
                if best is None or m["wall_time_s"] < best["wall_time_s"]:
                    best = m
        steps = best["sim_time_s"] * best["rate_hz"]
        log = best.get("log_wall_time_s")
        print(
            f"{name:8} {bare:10.1f} {best['rollout_wall_time_s'] / steps * 1e6:15.1f} "
            f"{best['real_time_factor']:10.1f} {'-' if log is None else f'{log:7.3f}':>7}  {best['fell']}"
        )


if __name__ == "__main__":
    main()
