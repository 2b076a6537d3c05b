"""Real-time factor of the replay (simulated seconds per wall-clock second), both robots, 1 kHz.

    python benchmarks/replay_rtf.py [--seconds 10] [--repeats 3] [--rrd] [--stages] [--variants] [--profile]
                                    [--lengths 4,8,16,32] [--robots g1,talos]

The motion: the robot's rest posture with every arm joint swinging (0.3 rad, 0.5 Hz) for
`--seconds`, after the default 1 s settling and before the 1 s hold. Reported per robot: the
bare `mj_step` time of the robot's own model (a Python loop), the replay's rollout alone (C,
with the replay's sensors), and the whole `bench.replay.replay` call (controls, RNEA
feed-forward, rollout, metrics; with `--rrd` also the rerun log). One core: MuJoCo's rollout runs
in this thread. The best of `--repeats` runs is reported (the least disturbed by other load),
as wall time and as this process's CPU time (steadier on a loaded machine).

`--stages` adds, per robot, the CPU time of each part of the replay call per simulated step (timers
wrapped around its stages: the rollout, scoring, the self-contact pairs, the ZMP margins, the
controller's preparation, the RNEA feed-forward, the rerun log, ...).

`--variants` adds, per robot, the rollout's CPU time per step under other MuJoCo settings of the
same model, and how far each moves the physics from the model as built (max |qpos - qpos_built|
over the replay, rad or m; the steps with a robot-robot and with a non-foot floor contact): the
evidence for keeping the model's settings (see the issue 18 note).

`--profile` adds, per robot, MuJoCo's own timers (`data.timer[mjTIMER_*]`, microseconds per step,
averaged over a rollout of the swing motion stepped in Python with a timer callback: each
phase's figure carries a little of the callback's overhead) and the contacts: robot-floor and
robot-robot contacts per step, and the geom pairs whose bounding boxes overlap (those reach
MuJoCo's narrow phase; mesh-mesh pairs cost GJK/EPA) per step, the most frequent named.

`--lengths` adds, per robot, the replay's CPU time (no log) against the motion's length on a
periodic motion (the same arm swing at full amplitude every second, 1 s ramps at both ends), so
that every motion second costs what every other does: a linear fit cost = a + b T, the log-log
slope of cost - a, and cost(T_max) / (2 cost(T_max / 2)) (below 1 for a linear stage with a fixed
cost). It separates the length from the content, which prefix windows of one clip mix
(benchmarks/scaling.py).
"""

from __future__ import annotations

import argparse
import collections
import itertools
import os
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


def bare_step_us(robot, steps: int = 2000, model=None, clock=time.perf_counter) -> float:
    """us of one mj_step of `model` (default: the robot's MuJoCo model) standing, by `clock`."""
    m = robot.mj_model() if model is None else model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.mj.standing_qpos
    d.ctrl[:] = robot.mj.standing_ctrl
    for _ in range(200):
        mujoco.mj_step(m, d)
    t = clock()
    for _ in range(steps):
        mujoco.mj_step(m, d)
    return (clock() - t) / steps * 1e6


PHASES = (
    "STEP", "FORWARD", "POSITION", "POS_KINEMATICS", "POS_INERTIA", "POS_COLLISION", "COL_BROAD", "COL_NARROW",
    "POS_MAKE", "POS_PROJECT", "VELOCITY", "ACTUATION", "CONSTRAINT", "ADVANCE",
)  # fmt: skip


def _overlapping_pairs(m: mujoco.MjModel, d: mujoco.MjData, pairs: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Geom pairs whose bounding spheres and oriented bounding boxes (geom_aabb) overlap."""
    out = []
    for g1, g2 in pairs:
        if np.linalg.norm(d.geom_xpos[g1] - d.geom_xpos[g2]) > m.geom_rbound[g1] + m.geom_rbound[g2]:
            continue
        boxes = []
        for g in (g1, g2):
            R = d.geom_xmat[g].reshape(3, 3)
            boxes.append((d.geom_xpos[g] + R @ m.geom_aabb[g, :3], R, m.geom_aabb[g, 3:]))
        (c1, R1, h1), (c2, R2, h2) = boxes
        axes = [*R1.T, *R2.T] + [np.cross(a, b) for a in R1.T for b in R2.T]
        separated = False
        for ax in axes:
            n = np.linalg.norm(ax)
            if n < 1e-9:
                continue
            ax = ax / n
            if abs((c2 - c1) @ ax) > h1 @ np.abs(R1.T @ ax) + h2 @ np.abs(R2.T @ ax):
                separated = True
                break
        if not separated:
            out.append((g1, g2))
    return out


def _candidate_pairs(m: mujoco.MjModel, floor: int) -> list[tuple[int, int]]:
    """Robot-robot geom pairs MuJoCo's filters let through (contype/conaffinity, excludes, parent)."""
    excluded = set()
    for k in range(m.nexclude):
        sig = int(m.exclude_signature[k])
        excluded.add((min(sig >> 16, sig & 0xFFFF), max(sig >> 16, sig & 0xFFFF)))
    out = []
    for g1, g2 in itertools.combinations(range(m.ngeom), 2):
        if floor in (g1, g2) or not (
            m.geom_contype[g1] & m.geom_conaffinity[g2] or m.geom_contype[g2] & m.geom_conaffinity[g1]
        ):
            continue
        w1, w2 = int(m.body_weldid[m.geom_bodyid[g1]]), int(m.body_weldid[m.geom_bodyid[g2]])
        if w1 == w2 or (min(w1, w2), max(w1, w2)) in excluded:
            continue
        p1, p2 = int(m.body_weldid[m.body_parentid[w1]]), int(m.body_weldid[m.body_parentid[w2]])
        if p1 == w2 or p2 == w1:  # MuJoCo's parent filter
            continue
        out.append((g1, g2))
    return out


def profile(robot, motion: Motion, every: int = 20) -> None:
    """MuJoCo's per-phase timers and the contact pairs over the swing (see the module docstring)."""
    rm = replay_model(robot)
    m = rm.model
    d = mujoco.MjData(m)
    times = np.arange(0.0, motion.t_end, m.opt.timestep)
    q = motion.sample(times).q
    d.qpos[:] = robot.mj.standing_qpos
    mujoco.mj_forward(m, d)
    ctrl = np.tile(robot.mj.standing_ctrl, (len(times), 1))
    for k, j in enumerate(robot.upper_joint_names):
        ctrl[:, robot.mj.act_pos[j]] = q[:, k]
    floor = robot.mj.floor_geom_id
    candidates = _candidate_pairs(m, floor)
    counts: collections.Counter = collections.Counter()
    n_floor = n_self = n_sampled = 0
    mujoco.set_mjcb_time(lambda: time.perf_counter() * 1e6)
    try:
        for i in range(len(times)):
            d.ctrl[:] = ctrl[i]
            mujoco.mj_step(m, d)
            for c in d.contact[: d.ncon]:
                if floor in (c.geom1, c.geom2):
                    n_floor += 1
                else:
                    n_self += 1
            if i % every == 0:
                n_sampled += 1
                for g1, g2 in _overlapping_pairs(m, d, candidates):
                    counts[tuple(sorted((m.body(m.geom_bodyid[g1]).name, m.body(m.geom_bodyid[g2]).name)))] += 1
    finally:
        mujoco.set_mjcb_time(None)
    n = len(times)
    cells = [f"{p.lower()} {d.timer[getattr(mujoco.mjtTimer, f'mjTIMER_{p}')].duration / n:.1f}" for p in PHASES]
    print(f"  {robot.name} us/step (timers): " + ", ".join(cells))
    print(
        f"  {robot.name} contacts/step: floor {n_floor / n:.1f}, robot-robot {n_self / n:.2f}; "
        f"robot-robot geom pairs in the narrow phase/step {sum(counts.values()) / n_sampled:.2f} "
        f"(of {len(candidates)} the filters pass)"
    )
    top = ", ".join(f"{a}-{b} {c / n_sampled:.2f}" for (a, b), c in counts.most_common(6))
    print(f"  {robot.name} most frequent: {top}")


def stages(robot, motion, repeats: int) -> None:
    """CPU us per simulated step of each stage of `replay` (timers wrapped around them)."""
    from bench import imitation, rrlog
    from bench.replay import core, scoring
    from bench.replay.controllers.held import Held

    targets = (
        (core, "run_controls", "rollout + trace"),
        (scoring, "_self_contact", "self-contact pairs"),
        (scoring.mt, "zmp_margins", "ZMP margins"),
        (scoring.rs, "score_up_to_fall", "scoring up to the fall"),
        (core, "score", "scoring (all, the three above included)"),
        (Held, "prepare", "controller prepare"),
        (core, "torques", "RNEA feed-forward"),
        (imitation, "replay_imitation", "imitation metrics"),
        (core, "_hands", "hand FK"),
        (core, "timeline", "timeline"),
        (rrlog, "write_replay", "rerun log"),
    )
    acc: collections.Counter = collections.Counter()
    undo = []
    for owner, name, label in targets:
        fn = getattr(owner, name)

        def timed(*a, _fn=fn, _label=label, **k):
            t = time.process_time()
            try:
                return _fn(*a, **k)
            finally:
                acc[_label] += time.process_time() - t

        setattr(owner, name, timed)
        undo.append((owner, name, fn))
    try:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.process_time()
            for i in range(repeats):
                m = replay(robot, motion, rrd_path=str(Path(tmp) / f"{i}.rrd")).metrics
            total = time.process_time() - t0
    finally:
        for owner, name, fn in undo:
            setattr(owner, name, fn)
    steps = m["sim_time_s"] * m["rate_hz"] * repeats
    print(f"\n{robot.name}: CPU us per simulated step, mean of {repeats} replays with the log\n")
    print("| stage | CPU us/step |\n|---|---:|")
    print(f"| whole replay call | {total / steps * 1e6:.1f} |")
    for _, _, label in targets:
        print(f"| {label} | {acc[label] / steps * 1e6:.1f} |")


def _floor_soles_only(spec: mujoco.MjSpec) -> None:
    for g in spec.geoms:
        if g.name != "floor" and not g.name.endswith("_sole"):
            g.contype, g.conaffinity = g.contype & ~1, g.conaffinity & ~1


def _no_robot_robot(spec: mujoco.MjSpec) -> None:
    for g in spec.geoms:
        if g.name != "floor" and g.contype & 1:
            g.contype, g.conaffinity = 1, 0  # still meets the floor (its conaffinity 1), never the robot


def _options(**kw):
    def apply(spec: mujoco.MjSpec) -> None:
        for k, v in kw.items():
            setattr(spec.option, k, v)

    return apply


def _disable(bit):
    def apply(spec: mujoco.MjSpec) -> None:
        spec.option.disableflags |= int(bit)

    return apply


def _hulls(n: int):
    def apply(spec: mujoco.MjSpec) -> None:
        for mesh in spec.meshes:
            mesh.maxhullvert = n

    return apply


VARIANTS = (
    ("as built", lambda spec: None),
    ("replay sensors off", _disable(mujoco.mjtDisableBit.mjDSBL_SENSOR)),
    ("every contact off (a bound)", _disable(mujoco.mjtDisableBit.mjDSBL_CONTACT)),
    ("no robot-robot contact", _no_robot_robot),
    ("floor meets the soles only", _floor_soles_only),
    ("iterations 20, ls 10, tolerance 1e-6", _options(iterations=20, ls_iterations=10, tolerance=1e-6)),
    ("tolerance 1e-6", _options(tolerance=1e-6)),
    ("CG solver", _options(solver=mujoco.mjtSolver.mjSOL_CG)),
    ("jacobian dense", _options(jacobian=mujoco.mjtJacobian.mjJAC_DENSE)),
    ("jacobian sparse", _options(jacobian=mujoco.mjtJacobian.mjJAC_SPARSE)),
    ("multi-point convex contacts off", _disable(mujoco.mjtDisableBit.mjDSBL_MULTICCD)),
    ("libccd instead of native CCD", _disable(mujoco.mjtDisableBit.mjDSBL_NATIVECCD)),
    ("convex hulls of <= 64 vertices", _hulls(64)),
    ("Euler integrator", _options(integrator=mujoco.mjtIntegrator.mjINT_EULER)),
)


def variants(robot, motion, repeats: int) -> None:
    """The replay's own controls rolled out under other MuJoCo settings (see the module docstring)."""
    from mujoco import rollout

    from bench.replay import core
    from bench.replay.model import ReplayModel, robot_layout

    grabbed = {}
    orig = core.run_controls

    def grab(rm, s0, ctrl, q_ref, *args):
        grabbed.update(s0=s0, ctrl=ctrl)
        return orig(rm, s0, ctrl, q_ref, *args)

    core.run_controls = grab
    try:
        replay(robot, motion)
    finally:
        core.run_controls = orig
    s0, ctrl = grabbed["s0"][None], grabbed["ctrl"][None]
    print(f"\n{robot.name}: the rollout under other MuJoCo settings (CPU, least of {repeats})\n")
    print("| setting | CPU us/step | max abs dqpos | robot-robot contact steps | non-foot floor contact steps |")
    print("|---|---:|---:|---:|---:|")
    base = None
    for label, change in VARIANTS:
        spec = robot.mj_spec()
        change(spec)
        rm = ReplayModel(spec, robot_layout(robot))
        best = np.inf
        for _ in range(repeats):
            t = time.process_time()
            state, sd = rollout.rollout(rm.model, rm.data, s0, ctrl)
            best = min(best, time.process_time() - t)
        qpos, sd = state[0][:, rm.qpos_in_state], sd[0]
        base = qpos if base is None else base
        sens = rm.sensors
        self_steps = int(np.count_nonzero(sd[:, sens.self_contact.start]))
        non_foot = sd[:, sens.floor_wrench.start] - sd[:, sens.foot_found].sum(axis=1)
        print(
            f"| {label} | {best / len(ctrl[0]) * 1e6:.1f} | {np.abs(qpos - base).max():.3g} | {self_steps} "
            f"| {int(np.count_nonzero(non_foot))} |"
        )


def periodic_motion(robot, seconds: float) -> Motion:
    """The swing at full amplitude (1 s ramps in and out): every second like every other."""
    times = np.linspace(0.0, seconds, int(seconds * 20) + 1)
    arms = arm_joints(robot)
    phase = np.linspace(0.0, np.pi, len(arms))
    ramp = np.clip(times, 0.0, 1.0) * np.clip(seconds - times, 0.0, 1.0)
    q = np.tile(robot.upper_rest_q, (len(times), 1))
    q[:, arms] += 0.3 * np.sin(2 * np.pi * 0.5 * times[:, None] + phase) * ramp[:, None]
    q = np.clip(q, robot.limits.q_min, robot.limits.q_max)
    return Motion.from_samples(times, q, robot.upper_joint_names, robot=robot.name)


def lengths(robot, seconds: list[float], repeats: int) -> None:
    """The replay's CPU time against the motion's length (see the module docstring)."""
    print(f"\n{robot.name}: replay CPU (no log) against the length of a periodic motion, least of {repeats}\n")
    print("| motion s | replay s simulated | CPU s | CPU us/step | fell |\n|---:|---:|---:|---:|---|")
    rows = []
    for sec in seconds:
        motion = periodic_motion(robot, sec)
        best = np.inf
        for _ in range(repeats):
            t = time.process_time()
            m = replay(robot, motion).metrics
            best = min(best, time.process_time() - t)
        rows.append((sec, best))
        print(f"| {sec:g} | {m['sim_time_s']:.2f} | {best:.3f} | {best / m['sim_time_s'] * 1e3:.1f} | {m['fell']} |")
    T, cost = np.array(rows).T
    b, a = np.polyfit(T, cost, 1)
    slope = np.polyfit(np.log(T), np.log(cost - a), 1)[0] if np.all(cost > a) else float("nan")
    halves = np.flatnonzero(np.isclose(T, T[-1] / 2))
    half = cost[-1] / (2 * cost[halves[0]]) if len(halves) else float("nan")
    print(f"\nfit: a = {a:.3f} s, b = {b:.4f} CPU-s per motion-s; log-log slope of cost - a: {slope:.3f}; ", end="")
    print(f"cost({T[-1]:g} s) / (2 cost({T[-1] / 2:g} s)) = {half:.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rrd", action="store_true", help="also write the rerun log (timed)")
    ap.add_argument("--profile", action="store_true", help="MuJoCo's per-phase timers and contact pairs")
    ap.add_argument("--stages", action="store_true", help="CPU per step of each stage of the replay call")
    ap.add_argument("--variants", action="store_true", help="the rollout under other MuJoCo settings")
    ap.add_argument("--lengths", default="", help="motion lengths (s) for the cost-against-length table")
    ap.add_argument("--robots", default=",".join(robot_names()))
    args = ap.parse_args()
    load = os.getloadavg()[0]
    print(f"load average {load:.2f} on {os.cpu_count()} cores; {args.seconds:g} s swing, best of {args.repeats}\n")
    print(
        "| robot | mj_step us | rollout us/step | replay RTF (wall) | CPU RTF | CPU us/step | log s (wall) | fell |\n"
        "|---|---:|---:|---:|---:|---:|---:|---|"
    )
    extra = []
    for name in args.robots.split(","):
        robot = load_robot(name)
        replay_model(robot)  # compile once, not timed
        motion = swing_motion(robot, args.seconds)
        bare = bare_step_us(robot)
        best, cpu = None, np.inf
        with tempfile.TemporaryDirectory() as tmp:
            for i in range(args.repeats):
                rrd = str(Path(tmp) / f"{name}{i}.rrd") if args.rrd else None
                t0 = time.process_time()
                m = replay(robot, motion, rrd_path=rrd).metrics
                cpu = min(cpu, time.process_time() - t0)
                if best is None or m["wall_time_s"] < best["wall_time_s"]:
                    best = m
        steps = best["sim_time_s"] * best["rate_hz"]
        log = best.get("log_wall_time_s")
        print(
            f"| {name} | {bare:.1f} | {best['rollout_wall_time_s'] / steps * 1e6:.1f} | "
            f"{best['real_time_factor']:.1f} | {best['sim_time_s'] / cpu:.1f} | {cpu / steps * 1e6:.1f} | "
            f"{'-' if log is None else f'{log:.3f}'} | {best['fell']} |"
        )
        if args.stages:
            extra.append(lambda robot=robot, motion=motion: stages(robot, motion, args.repeats))
        if args.variants:
            extra.append(lambda robot=robot, motion=motion: variants(robot, motion, args.repeats))
        if args.profile:
            extra.append(lambda robot=robot, motion=motion: profile(robot, motion))
        if args.lengths:
            extra.append(lambda robot=robot: lengths(robot, [float(x) for x in args.lengths.split(",")], args.repeats))
    for fn in extra:
        fn()


if __name__ == "__main__":
    main()
