"""One clip on one robot with one method: read, build the reference, retarget, check.

`retarget_clip` is what the `retarget` command and the runner call. Bad input (an unreadable
clip, an unknown robot, method or setting) raises BadInput; a method that raises, or returns a
motion that does not fit the problem, becomes a `failed` run with a one-line error.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

import methods
from bench import progress
from bench.clips import load_clip
from bench.clips.human import HumanMotion
from bench.errors import BadInput, one_line
from bench.imitation import plan_imitation
from bench.motion import save_motion
from bench.plancheck import Fidelity, PlanCheck, check_plan, fidelity
from bench.problem import Problem
from bench.reference import DEFAULT_SIGMA, build_problem
from bench.rnea import torques
from bench.robots import load_robot
from bench.verdict import POSITION_TOL_RAD, RATIO_TOL, within_limits  # the tolerances an `ok` may show
from bench.wholebodycheck import plan_check as whole_body_plan_check
from methods import MethodResult

PLAN_KEYS = (
    "max_torque_ratio",
    "max_velocity_ratio",
    "max_position_violation_rad",
    "min_self_distance_m",
    "self_collision_fraction",
    "min_self_distance_time_s",
)
PLAN_TEXT_KEYS = ("min_self_distance_pair",)
FIDELITY_KEYS = ("joint_rmse_rad", "keypoint_rmse_m")


class Sources(NamedTuple):
    """Where a run reads its clip and builds its reference: the plain functions by default; the
    runner's workers pass their caches (bench.runjob.WorkerCache) so that the methods of one
    clip x robot share them."""

    load_clip: Callable[..., HumanMotion] = load_clip
    build_problem: Callable[..., Problem] = build_problem


PLAIN = Sources()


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
    sources: Sources = PLAIN,
) -> Retargeted:
    progress.stage("clip")
    human = sources.load_clip(Path(clip_path), asf=None if asf is None else Path(asf))
    return retarget_human(human, robot_name, method_name, overrides, sigma, sources)


def retarget_human(
    human: HumanMotion,
    robot_name: str,
    method_name: str,
    overrides: tuple[str, ...] | list[str] | dict[str, Any] = (),
    sigma: float = DEFAULT_SIGMA,
    sources: Sources = PLAIN,
) -> Retargeted:
    """`retarget_clip` for a clip already read (e.g. a `HumanMotion.window` of one)."""
    method = methods.get(method_name)
    config = methods.make_config(method, overrides if isinstance(overrides, dict) else list(overrides))
    robot = load_robot(robot_name)
    progress.stage("reference")
    problem = sources.build_problem(human, robot, sigma=sigma)
    progress.stage("solve")
    t0 = time.perf_counter()
    try:
        result = method.retarget(problem, config)
        _validate(problem, result)
    except BadInput:
        raise  # a setting or an input the method refuses: the user's to fix (exit 2), not a result
    except Exception as exc:  # noqa: BLE001 - a failing method is a result, not a crash
        result = MethodResult("failed", None, 0, time.perf_counter() - t0, one_line(exc), {})
    plan = fid = None
    if result.motion is not None and result.status != "failed":
        progress.stage("plan_check")
        # a whole-body plan (pelvis and legs too, methods/alm_zmp.py) is checked as one
        plan = whole_body_plan_check(robot, result.motion) or check_plan(
            problem.model, problem.limits, result.motion, collision=problem.collision
        )
        progress.stage("fidelity")
        fid = fidelity(problem, result.motion)
        result = overruled(result, plan, methods.enforced_limits(method))
    record = _record(human, robot_name, method.name, result, plan, fid)
    record["plan"]["within_limits"] = within_limits(plan)  # bench.verdict: the tolerance stated there
    if fid is not None:  # the field's metrics beside ours (bench.imitation)
        record["fidelity"].update(plan_imitation(problem, result.motion))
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
        clip_path=str(Path(run.human.path).resolve()),  # lets a standalone `replay` draw the human
        reference={"branch_switches": int(run.problem.branch_switches)},
        plan=dict(run.record["plan"]),
        fidelity=dict(run.record["fidelity"]),
        versions=_versions(),
    )
    return save_motion(path, dataclasses.replace(motion, meta=meta), tau, reference_q=run.problem.q_ref)


def overruled(result: MethodResult, plan: PlanCheck, enforced: tuple[str, ...]) -> MethodResult:
    """`result`, its `ok` turned `not_converged` where the independent 1 kHz check sees a limit the
    method claims (`enforced`) broken beyond the check's tolerance (ratios +0.5 %, 1e-6 rad)."""
    if result.status != "ok":
        return result
    broken = []
    if "position" in enforced and plan.max_position_violation_rad > POSITION_TOL_RAD:
        broken.append(f"position of {plan.worst_position_joint} {plan.max_position_violation_rad:.2g} rad out")
    if "velocity" in enforced and plan.max_velocity_ratio > RATIO_TOL:
        broken.append(f"velocity of {plan.worst_velocity_joint} x{plan.max_velocity_ratio:.3f}")
    if "torque" in enforced and plan.max_torque_ratio > RATIO_TOL:
        broken.append(f"torque of {plan.worst_torque_joint} x{plan.max_torque_ratio:.3f}")
    if not broken:
        return result
    message = f"the 1 kHz plan check contradicts the method's ok: {', '.join(broken)}"
    return result._replace(status="not_converged", message=message)


def _validate(problem: Problem, result: MethodResult) -> None:
    if result.status not in methods.STATUSES:
        raise ValueError(f"method returned unknown status {result.status!r}")
    if result.status == "infeasible" and not result.message:
        raise ValueError("method returned infeasible without saying which joint and why")
    m = result.motion
    if m is None:
        if result.status not in ("failed", "infeasible"):
            raise ValueError(f"method returned status {result.status!r} without a motion")
        return
    if tuple(m.joint_names) != tuple(problem.joint_names):
        raise ValueError("method's motion joints differ from the problem's")
    if len(m.frame_times) != problem.n_frames:
        raise ValueError(f"motion has {len(m.frame_times)} frame times for {problem.n_frames} frames")


def _record(human, robot: str, method: str, result: MethodResult, plan, fid) -> dict[str, Any]:
    nan = float("nan")
    motion = result.motion if plan is not None else None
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
        "plan": {
            **{k: (float(getattr(plan, k)) if plan is not None else nan) for k in PLAN_KEYS},
            **{k: (str(getattr(plan, k)) if plan is not None else "") for k in PLAN_TEXT_KEYS},
        },
        "fidelity": {k: (float(getattr(fid, k)) if fid is not None else nan) for k in FIDELITY_KEYS},
    }


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for dist in ("mimicbench", "pin", "clarabel", "numpy", "scipy"):
        with contextlib.suppress(PackageNotFoundError):
            out[dist] = version(dist)
    return out
