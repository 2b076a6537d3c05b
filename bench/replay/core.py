"""The replay protocol on a Robot: timeline, controller, simulation, scoring, rerun log."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from bench import imitation
from bench import replayscore as rs
from bench.replay import controllers
from bench.replay.model import ReplayModel, replay_model
from bench.replay.scoring import ReplaySeries, score
from bench.replay.simulate import run_controls, run_policy
from bench.replay.timeline import timeline
from bench.rnea import torques
from bench.wholebody import timeline_legs

STOP_AFTER_FALL_S = 0.5  # simulated after a fall (the rerun log shows the fall; nothing is scored there)

if TYPE_CHECKING:
    from bench.motion import Motion


class ReplayResult(NamedTuple):
    metrics: dict[str, Any]  # the CONTRACT `replay --json` fields, plus extras
    series: ReplaySeries
    robot: str
    rrd_path: str | None


def _hands(model: Any, frames: list[int], q: np.ndarray) -> np.ndarray:
    """Positions [T, H, 3] of frames in the fixed-base (pelvis) model at each row of q."""
    import pinocchio as pin

    data = model.createData()
    out = np.empty((len(q), len(frames), 3))
    for t, qt in enumerate(q):
        pin.forwardKinematics(model, data, qt)
        for h, f in enumerate(frames):
            out[t, h] = pin.updateFramePlacement(model, data, f).translation
    return out


def resolve_controller(
    controller: str | controllers.Controller | None, balance: str | None, leg_feedforward: bool
) -> controllers.Controller:
    """The controller a replay runs: by name or object; `balance="cart-table"` is the old
    spelling of controller="cart-table"; `leg_feedforward=False` drops the open-loop legs'
    feed-forward."""
    if balance not in (None, "none"):
        if balance != "cart-table":
            from bench.errors import BadInput

            raise BadInput(f"unknown balance {balance!r} (known: none, cart-table)")
        if controller not in (None, "cart-table"):
            from bench.errors import BadInput

            raise BadInput(f"balance = {balance!r} contradicts controller = {controller!r}")
        controller = "cart-table"
    if controller is None:
        controller = "held"
    if not isinstance(controller, str):
        return controller
    if not leg_feedforward and controller in ("held", "cart-table"):
        from bench.replay.controllers.carttable import CartTable
        from bench.replay.controllers.held import Held

        return Held(False) if controller == "held" else CartTable(False)
    return controllers.get(controller)


def replay(
    robot: Any,
    motion: Motion,
    *,
    human: Any = None,
    rrd_path: str | None = None,
    settle_s: float = 1.0,
    hold_s: float = 1.0,
    hand_rate_hz: float = 100.0,
    blend_s: float = 0.6,
    blend_speed: float = 0.5,
    stop_s: float = 0.3,
    qvel0: np.ndarray | None = None,
    model: ReplayModel | None = None,
    leg_feedforward: bool = True,
    balance: str | None = None,
    controller: str | controllers.Controller | None = None,
    stop_after_fall_s: float | None = STOP_AFTER_FALL_S,
) -> ReplayResult:
    """Replay `motion` (joints: the robot's upper body, any order) on `robot` and score it.

    The robot starts standing in its rest posture (`robot.standing_q`: a posture its model is
    known to stand in, free of self-contacts), moves to the motion's start posture during the
    first `blend_s` of the settling (quintic, rest to rest: starting inside a self-colliding start
    posture would kick the robot; longer, and the settling with it, where a joint would pass
    `blend_speed` of its velocity limit), holds it for the rest of `settle_s`, then plays the motion and
    holds its end posture `hold_s`. `human` (a HumanMotion) is drawn beside the robot in the rerun log at `rrd_path`.
    Hand error is sampled at `hand_rate_hz` (pinocchio FK of the upper-body model, pelvis frame).
    `controller` (bench.replay.controllers: `held`, the default, `cart-table`, `wbc`, or a
    Controller) commands the actuators; `balance="cart-table"` is the same as
    controller="cart-table".
    `qvel0` [nv] starts the robot moving (a push); `model` replaces the robot's replay model
    (e.g. one with other limits, built with `ReplayModel(robot.mj_spec(), robot_layout(robot))`).
    The simulation stops `stop_after_fall_s` after a fall (bench.replay.simulate; None: it runs
    to the end): every figure is scored up to the fall, and the robot on the floor costs CPU.
    """
    ctl = resolve_controller(controller, balance, leg_feedforward)
    t_build = time.perf_counter()
    rm = model if model is not None else replay_model(robot)  # compiled once per process: not timed
    wall0 = time.perf_counter()
    build_s = wall0 - t_build
    names = rm.layout.tracked_joints
    missing = [j for j in names if j not in motion.joint_names]
    if missing:
        from bench.errors import BadInput

        raise BadInput(f"the motion lacks upper-body joints of {robot.name}: {', '.join(missing)}")
    dt = rm.dt
    tl = timeline(robot, names, motion, dt, settle_s, hold_s, blend_s, blend_speed, stop_s)
    T, n_settle, n_motion = tl.steps, tl.n_settle, tl.n_motion
    upper = robot.upper_model
    # the fixed-base upper model orders joints as upper_joint_names (== names)
    tau_ff = torques(upper, tl.q, tl.qd, tl.qdd)
    every = max(1, int(round(0.01 / dt)))  # the plan's ZMP and the balance: every 10 ms
    coarse = np.unique(np.r_[np.arange(0, T, every), T - 1])
    legs = timeline_legs(robot, motion, tl)  # a whole-body plan's pelvis and legs, else None
    cmd = ctl.prepare(controllers.ControlSetup(robot, rm, tl, tau_ff, coarse, legs))
    qpos0 = np.asarray(robot.mj.standing_qpos, dtype=float).copy()
    qpos0[rm.tracked_qadr] = tl.q[0]
    s0 = rm.initial_state(qpos0, qvel0)
    tr = _simulate(rm, s0, cmd, tl.q, stop_after_fall_s)

    step = max(1, int(round(1.0 / (hand_rate_hz * dt))))
    rows = np.arange(n_settle, min(n_settle + n_motion + 1, len(tr.times)), step)  # simulated rows only
    frames = [upper.getFrameId(robot.keypoint_frames[h]) for h in ("right_hand", "left_hand")]
    hands_sim = _hands(upper, frames, tr.qpos[rows][:, rm.tracked_qadr])
    hands_plan = _hands(upper, frames, tl.q[rows])
    scored, series = score(rm, tr, n_settle, n_motion, hands_sim, hands_plan, hand_rows=rows, planned_steps=T)
    metrics: dict[str, Any] = {"controller": ctl.name, **scored}  # CONTRACT order: the controller first
    metrics["hand_error_is"] = (
        f"RMS over the motion (up to a fall) sampled at {1.0 / (step * dt):g} Hz and both hands of "
        "|p_sim - p_plan|, pelvis frame (fixed-base upper-body kinematics)"
    )
    # the field's imitation metrics and success, up to the fall (bench.imitation)
    metrics = rs.contract_first(metrics | imitation.replay_imitation(robot, rm, tr.qpos, tl.q, rows, metrics))
    metrics["robot"] = robot.name
    metrics["controller_is"] = ctl.description
    metrics.update(cmd.metrics)
    if cmd.policy is not None:
        metrics.update(cmd.policy.figures())
    pz = cmd.plan_zmp
    series = series._replace(plan_zmp_times=pz.times, plan_zmp_xy=pz.zmp_xy, plan_zmp_margin_m=pz.margin_m)
    metrics.update(_plan_zmp_figures(pz, every * dt))
    metrics["blend_s"] = tl.n_blend * dt
    metrics["end_speed_rad_s"] = float(tl.end_speed.max()) if len(tl.end_speed) else 0.0
    metrics["stop_s"] = tl.n_stop * dt
    metrics["rollout_wall_time_s"] = tr.wall_time_s
    metrics["model_build_s"] = build_s
    written = None
    if rrd_path is not None:
        from bench import rrlog

        t_log = time.perf_counter()
        written = str(rrlog.write_replay(rrd_path, robot, rm, series, human=human, motion=motion))
        metrics["log_wall_time_s"] = time.perf_counter() - t_log
    metrics["wall_time_s"] = time.perf_counter() - wall0  # control, simulation, metrics, log
    metrics["real_time_factor"] = metrics["sim_time_s"] / metrics["wall_time_s"]
    return ReplayResult(metrics, series, robot.name, written)


def _simulate(rm: ReplayModel, s0: np.ndarray, cmd: Any, q_ref: np.ndarray, stop_after_fall_s: float | None) -> Any:
    """The Trace of the controller's command: open loop (its controls) or closed loop (its policy)."""
    if cmd.policy is None:
        return run_controls(rm, s0, cmd.ctrl, q_ref, stop_after_fall_s)
    return run_policy(rm, s0, cmd.policy, q_ref, stop_after_fall_s)


def _plan_zmp_figures(pz: Any, every_s: float) -> dict[str, Any]:
    """The plan's own rigid-body ZMP figures (as the controller commands it)."""
    return {
        "plan_zmp_min_margin_m": pz.min_margin_m,
        "plan_zmp_outside_fraction": float(np.mean(pz.margin_m < 0.0)),
        "plan_zmp_is": (
            "rigid-body ZMP of the commanded motion (the upper body's, with the pelvis and legs at "
            "standing, moved by the balance, or the whole-body plan's own) "
            f"(pinocchio RNEA, every {every_s * 1e3:g} ms of the scored window): < 0, the command itself "
            "asks the floor for a moment outside the soles"
        ),
    }
