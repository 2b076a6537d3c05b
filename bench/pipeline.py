"""One clip on one robot with one method: read, build the reference, retarget, check.

`retarget_clip` is what the `retarget` command and the runner call. Bad input (an unreadable
clip, an unknown robot, method or setting) raises BadInput; a method that raises, or returns a
motion that does not fit the problem, becomes a `failed` run with a one-line error.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

import methods
from bench import progress
from bench.clips import load_clip
from bench.clips.human import HumanMotion
from bench.errors import BadInput
from bench.motion import save_motion
from bench.plancheck import Fidelity, PlanCheck, check_plan, fidelity, torques
from bench.problem import Problem
from bench.reference import DEFAULT_SIGMA, build_problem
from bench.robots import load_robot
from bench.wholebodycheck import plan_check as whole_body_plan_check
from methods import MethodResult

PLAN_KEYS = ("max_torque_ratio", "max_velocity_ratio", "max_position_violation_rad")
FIDELITY_KEYS = ("joint_rmse_rad", "keypoint_rmse_m")


class Retargeted(NamedTuple):
    human: HumanMotion
    robot: Any  # bench.robots.Robot
    problem: Problem
    result: MethodResult
    plan: PlanCheck | None  # None when the run failed
    fidelity: Fidelity | None
    record: dict[str, Any]  # the CONTRACT `retarget --json` object


def retarget_clip(
    clip_path: str | Path,
    robot_name: str,
    method_name: str,
    overrides: tuple[str, ...] | list[str] | dict[str, Any] = (),
    asf: str | Path | None = None,
    sigma: float = DEFAULT_SIGMA,
) -> Retargeted:
    progress.stage("clip")
    human = load_clip(Path(clip_path), asf=None if asf is None else Path(asf))
    return retarget_human(human, robot_name, method_name, overrides, sigma)


def retarget_human(
    human: HumanMotion,
    robot_name: str,
    method_name: str,
    overrides: tuple[str, ...] | list[str] | dict[str, Any] = (),
    sigma: float = DEFAULT_SIGMA,
) -> Retargeted:
    """`retarget_clip` for a clip already read (e.g. a `HumanMotion.window` of one)."""
    method = methods.get(method_name)
    config = methods.make_config(method, overrides if isinstance(overrides, dict) else list(overrides))
    robot = load_robot(robot_name)
    progress.stage("reference")
    problem = build_problem(human, robot, sigma=sigma)
    progress.stage("solve")
    t0 = time.perf_counter()
    try:
        result = method.retarget(problem, config)
        _validate(problem, result)
    except Exception as exc:  # noqa: BLE001 - a failing method is a result, not a crash
        result = MethodResult("failed", None, 0, time.perf_counter() - t0, _one_line(exc), {})
    plan = fid = None
    if result.motion is not None and result.status != "failed":
        progress.stage("plan_check")
        # a whole-body plan (pelvis and legs too, methods/alm_zmp.py) is checked as one
        plan = whole_body_plan_check(robot, result.motion) or check_plan(problem.model, problem.limits, result.motion)
        progress.stage("fidelity")
        fid = fidelity(problem, result.motion)
    record = _record(human, robot_name, method.name, result, plan, fid)
    return Retargeted(human, robot, problem, result, plan, fid, record)


def write_motion(path: str | Path, run: Retargeted) -> Path:
    """The motion .npz (CONTRACT): samples at the frame times, tau by RNEA, reference_q = q_c."""
    motion = run.result.motion
    if motion is None:
        raise BadInput(f"the run failed ({run.result.message}): no motion to write", path)
    s = motion.sample(np.asarray(motion.frame_times, float))
    tau = torques(run.problem.model, s.q, s.qd, s.qdd)
    meta = dict(motion.meta)
    meta.update(
        status=run.result.status,
        iterations=run.result.iterations,
        solve_time_s=run.result.solve_time_s,
        solver_log=run.result.log,
        sigma=run.problem.sigma,
        plan=dict(run.record["plan"]),
        fidelity=dict(run.record["fidelity"]),
        versions=_versions(),
    )
    return save_motion(path, dataclasses.replace(motion, meta=meta), tau, reference_q=run.problem.q_ref)


def _validate(problem: Problem, result: MethodResult) -> None:
    if result.status not in methods.STATUSES:
        raise ValueError(f"method returned unknown status {result.status!r}")
    m = result.motion
    if m is None:
        if result.status != "failed":
            raise ValueError(f"method returned status {result.status!r} without a motion")
        return
    if tuple(m.joint_names) != tuple(problem.joint_names):
        raise ValueError("method's motion joints differ from the problem's")
    if len(m.frame_times) != problem.n_frames:
        raise ValueError(f"motion has {len(m.frame_times)} frame times for {problem.n_frames} frames")


def _record(human, robot: str, method: str, result: MethodResult, plan, fid) -> dict[str, Any]:
    nan = float("nan")
    motion = result.motion if result.status != "failed" else None
    duration = motion.duration_s if motion is not None else nan
    return {
        "clip": human.name,
        "robot": robot,
        "method": method,
        "status": result.status,
        "error": result.message if result.status != "ok" else "",
        "solve_time_s": float(result.solve_time_s),
        "iterations": int(result.iterations),
        "clip_duration_s": float(human.duration_s),
        "motion_duration_s": float(duration),
        "time_stretch": float(duration / human.duration_s) if human.duration_s > 0 else nan,
        "plan": {k: (float(getattr(plan, k)) if plan is not None else nan) for k in PLAN_KEYS},
        "fidelity": {k: (float(getattr(fid, k)) if fid is not None else nan) for k in FIDELITY_KEYS},
    }


def _one_line(exc: BaseException) -> str:
    text = str(exc) if isinstance(exc, BadInput) else f"{type(exc).__name__}: {exc}"
    return " ".join(text.split())[:400] or type(exc).__name__


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for dist in ("mimicbench", "pin", "clarabel", "numpy", "scipy"):
        with contextlib.suppress(PackageNotFoundError):
            out[dist] = version(dist)
    return out
