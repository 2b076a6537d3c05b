"""One benchmark run, as executed inside a worker: retarget -> plan check -> replay -> rerun log.

`execute(job) -> dict` returns the row's fields (flattened `retarget --json` record as plan_*,
fidelity_*, the replay metrics as sim_*, the output paths relative to the run directory). It
writes, under the run directory, `motions/<stem>.npz` (the motion, CONTRACT format),
`rrd/<stem>.rrd` (the rerun log) and `series/<stem>.npz` (a few replay time series at 100 Hz for
the report's plots). Every file is written under a temporary name and renamed when complete.

Robots load once per worker (bench.robots caches them) and the clip's HumanMotion is cached per
worker, so the three methods of one clip x robot read the clip once when they land on one worker.
"""

from __future__ import annotations

import functools
import json
import math
import os
import resource
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench import progress
from bench.errors import one_line
from bench.jobs import Job
from bench.jsonable import to_jsonable

SERIES_HZ = 100.0
SNAPSHOTS = 6
_RUNNER_REPLAY_KEYS = ("rrd", "timeseries")


def execute(job: Job) -> dict[str, Any]:
    """The job's row. A stage that raises ends the run `failed`, naming the stage in
    `failed_stage`, with every figure computed before it kept (plan check, fidelity)."""
    row: dict[str, Any] = {}
    tracker = _Stage()
    with progress.listening(tracker):
        try:
            (_external if job.source == "external" else _method)(job, row)
        except Exception as exc:  # noqa: BLE001 - one failing stage is a failed row, not a lost one
            row.update(status="failed", error=one_line(exc), failed_stage=tracker.name)
    if row.get("status") == "failed":
        row.setdefault("failed_stage", tracker.name)
    row.update(tracker.costs())
    return row


class _Stage:
    """Remembers the stage the job is in, and the CPU time each stage took (this process's user +
    system time: what a stage costs, whatever else shares the machine). A stage served from the
    worker's cache (the reference or plan of a clip x robot already computed) costs what the cache
    lookup costs."""

    def __init__(self):
        self.name = "start"
        self.since = time.process_time()
        self.cpu: dict[str, float] = {}

    def __call__(self, name: str, info: dict[str, Any]) -> None:
        self._close()
        self.name = name

    def _close(self) -> None:
        now = time.process_time()
        self.cpu[self.name] = self.cpu.get(self.name, 0.0) + now - self.since
        self.since = now

    def costs(self) -> dict[str, float]:
        """`cpu_<stage>_s` for every stage (clip ... replay, `start` = the job's setup) and the
        worker's peak resident memory so far, `worker_max_rss_mb`."""
        self._close()
        row = {f"cpu_{stage}_s": s for stage, s in self.cpu.items()}
        row["worker_max_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
        return row


class WorkerCache:
    """A worker's clip and reference caches, passed to bench.pipeline as its `Sources`.

    Clips: the last four read. References and plans: the clip x robot this worker last ran (the reference
    costs seconds on a long clip; the methods of a clip x robot share it, and the scheduler keeps
    them on one worker). A cached reference is shared by several runs, so its arrays are made
    read-only: no method may edit it."""

    def __init__(self) -> None:
        self.human = functools.lru_cache(maxsize=4)(self._read)
        self._problems: dict[tuple, Any] = {}
        self._plans: dict[tuple, Any] = {}

    def retargeted(self, job: Job) -> Any:
        """The job's plan (bench.pipeline.retarget_clip), computed once per clip x robot x method
        x settings on this worker: the runs of one plan under several controllers share it (the
        methods are deterministic, so a second solve would give the same plan at the same cost)."""
        from bench import pipeline

        key = (job.clip_path, job.asf, job.robot, job.method, job.overrides)
        if key not in self._plans:
            if {k[:3] for k in self._plans} != {key[:3]}:
                self._plans.clear()  # one clip x robot at a time, as the references
            self._plans[key] = pipeline.retarget_clip(
                Path(job.clip_path), job.robot, job.method, dict(job.overrides), asf=job.asf, sources=self.sources()
            )
        return self._plans[key]

    @staticmethod
    def _read(clip_path: str, asf: str | None):
        from bench.clips import load_clip

        return load_clip(Path(clip_path), asf=asf)

    def load_clip(self, path, asf=None):
        return self.human(str(path), None if asf is None else str(asf))

    def build_problem(self, human, robot, sigma=None, **kwargs):
        from bench.reference import build_problem

        key = (id(human), robot.name, sigma, tuple(sorted(kwargs.items())))
        if key not in self._problems:
            self._problems.clear()  # one clip x robot at a time
            args = {} if sigma is None else {"sigma": sigma}
            problem = build_problem(human, robot, **args, **kwargs)
            for value in vars(problem).values():
                if isinstance(value, np.ndarray):
                    value.flags.writeable = False
            self._problems[key] = (human, problem)  # keeps `human` alive, so id(human) stays its own
        return self._problems[key][1]

    def sources(self):
        from bench.pipeline import Sources

        return Sources(load_clip=self.load_clip, build_problem=self.build_problem)


_cache = WorkerCache()  # one per worker process (the jobs of a worker run one after another)


def _method(job: Job, row: dict[str, Any]) -> None:
    from bench import pipeline

    rt = _cache.retargeted(job)
    row.update(flatten_record(rt.record))
    motion = rt.result.motion
    if motion is None and row["status"] == "infeasible":
        return  # infeasible may come without a motion: nothing to replay
    if motion is None or row["status"] == "failed":
        row["status"] = "failed"
        row["error"] = row.get("error") or "the method returned no motion"
        row["failed_stage"] = "solve"
        return
    progress.stage("write", **row)
    out = Path(job.out_dir)
    rel = Path("motions") / f"{job.stem}.npz"
    pipeline.write_motion(out / rel, rt)
    row["motion_path"] = rel.as_posix()
    progress.stage("replay", **row)
    row.update(_replay(job, rt.robot, motion, rt.human))


def _external(job: Job, row: dict[str, Any]) -> None:
    """A motion file from another tool: plan check, fidelity against the clip, replay."""
    import time

    from bench.importers import load_motion_file
    from bench.plancheck import check_plan, fidelity
    from bench.reference import build_problem
    from bench.robots import load_robot

    t0 = time.perf_counter()
    progress.stage("clip")
    imported = load_motion_file(Path(job.motion_file), job.motion_format, job.robot, job.fps)
    robot = load_robot(job.robot)
    motion = imported.motion
    human = _cache.load_clip(job.clip_path, job.asf)
    progress.stage("reference")
    problem = build_problem(human, robot)
    progress.stage("plan_check")
    plan = check_plan(robot.upper_model, robot.limits, motion, collision=problem.collision)
    clip_s = problem.duration_s
    row.update(
        {
            "status": "ok",
            "error": "",
            "solve_time_s": math.nan,
            "iterations": math.nan,
            "clip_duration_s": clip_s,
            "motion_duration_s": motion.duration_s,
            "time_stretch": motion.duration_s / clip_s if clip_s > 0 else math.nan,
        }
    )
    row.update(_prefixed("plan", plan))
    from bench.verdict import within_limits

    row["plan_within_limits"] = within_limits(plan)
    # Fidelity needs q(t_n) for the clip's frames: only when the file keeps the clip's timing
    # (duration within 5%), comparing at the clip's frame times from the file's start.
    if clip_s > 0 and abs(motion.duration_s - clip_s) <= 0.05 * clip_s:
        from dataclasses import replace

        aligned = replace(motion, frame_times=motion.t_start + np.asarray(problem.times) * motion.duration_s / clip_s)
        row.update(_prefixed("fidelity", fidelity(problem, aligned)))
        from bench.imitation import plan_imitation

        row.update(_prefixed("fidelity", plan_imitation(problem, aligned)))
    else:
        row.update({"fidelity_joint_rmse_rad": math.nan, "fidelity_keypoint_rmse_m": math.nan})
    row["import_format"] = imported.format
    row["import_interpolation"] = imported.interpolation
    row["import_ignored_joints"] = ",".join(imported.ignored_joints)
    row["import_held_joints"] = ",".join(getattr(imported, "held_joints", ()))
    row["import_wall_time_s"] = time.perf_counter() - t0
    progress.stage("write", **row)
    out = Path(job.out_dir)
    row["motion_path"] = _save_motion(out, job, motion, robot.upper_model, None)
    progress.stage("replay", **row)
    row.update(_replay(job, robot, motion, human))


def flatten_record(record: dict[str, Any]) -> dict[str, Any]:
    """The `retarget --json` dict as row fields: nested blocks become `<block>_<field>`."""
    row: dict[str, Any] = {}
    for key, value in record.items():
        if key in ("clip", "robot", "method"):
            continue
        if isinstance(value, dict):
            for sub, v in value.items():
                row[f"{key}_{sub}"] = _cell(v)
        else:
            row[key] = _cell(value)
    row["error"] = row.get("error") or ""
    return row


def _prefixed(prefix: str, value: Any) -> dict[str, Any]:
    items = value._asdict() if hasattr(value, "_asdict") else dict(value)
    return {f"{prefix}_{k}": _cell(v) for k, v in items.items()}


def _cell(value: Any) -> Any:
    """A parquet-friendly scalar: numbers, bools and strings stay, arrays/lists become JSON text."""
    if value is None:
        return None
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, (bool, int, float, str)):
        return value
    if hasattr(value, "__fspath__"):
        return str(value)
    return json.dumps(to_jsonable(value))


def _save_motion(out: Path, job: Job, motion, model, reference_q) -> str:
    from bench.motion import save_motion
    from bench.rnea import torques

    s = motion.sample(np.asarray(motion.frame_times, dtype=float))
    tau = torques(model, s.q, s.qd, s.qdd)
    ref = None
    if reference_q is not None and np.shape(reference_q) == s.q.shape:
        ref = np.asarray(reference_q, dtype=float)
    rel = Path("motions") / f"{job.stem}.npz"
    save_motion(out / rel, motion, tau, ref)
    return rel.as_posix()


def _replay(job: Job, robot, motion, human) -> dict[str, Any]:
    from bench.replay import replay

    settings = dict(job.replay)
    want_rrd = bool(settings.pop("rrd", True))
    want_series = bool(settings.pop("timeseries", True))
    out = Path(job.out_dir)
    row: dict[str, Any] = {"rrd_path": None}
    rrd_rel = Path("rrd") / f"{job.stem}.rrd"
    tmp = out / "rrd" / f".{job.stem}.partial.rrd"
    if want_rrd:
        tmp.parent.mkdir(parents=True, exist_ok=True)
    result = replay(robot, motion, human=human, rrd_path=tmp if want_rrd else None, **settings)
    row["controller"] = result.metrics.get("controller", settings.get("controller", "held"))
    for key, value in dict(result.metrics).items():
        if (isinstance(value, str) and key != "fall_reason") or key == "robot":  # descriptions, not metrics
            continue
        row[f"sim_{key}"] = _cell(value)
    written = Path(result.rrd_path) if getattr(result, "rrd_path", None) else tmp
    if want_rrd and written.exists():
        os.replace(written, out / rrd_rel)
        row["rrd_path"] = rrd_rel.as_posix()
    progress.stage("log")  # the rerun recording is written during the replay; here the series file
    series = _series(result)
    if want_series and series is not None:
        row["series_path"] = _save_series(out, job, series)
    return row


def _series(result) -> Any:
    """The ReplayResult's time series (the field holding `times` and `zmp_margin_m`)."""
    if hasattr(result, "times") and hasattr(result, "zmp_margin_m"):
        return result
    fields = result._asdict().values() if hasattr(result, "_asdict") else ()
    for value in fields:
        if hasattr(value, "times") and hasattr(value, "zmp_margin_m"):
            return value
    return None


def _save_series(out: Path, job: Job, series) -> str:
    """ZMP margin and the worst torque-demand ratio over time, at 100 Hz (small, for plots)."""
    times = np.asarray(series.times, dtype=float)
    if len(times) < 2:
        return ""
    step = max(1, int(round(1.0 / (SERIES_HZ * float(np.median(np.diff(times)))))))
    arrays = {"times": times[::step], "zmp_margin_m": np.asarray(series.zmp_margin_m, dtype=float)[::step]}
    demand = getattr(series, "tau_demand", None)
    limit = getattr(series, "tau_limit", None)
    if demand is not None and limit is not None:
        ratio = np.abs(np.asarray(demand, dtype=float)) / np.maximum(np.asarray(limit, dtype=float), 1e-9)
        arrays["torque_demand_ratio"] = ratio.max(axis=1)[::step]
    for name in ("settle_s", "motion_s"):
        if hasattr(series, name):
            arrays[name] = np.float64(getattr(series, name))
    qpos = getattr(series, "qpos", None)
    if qpos is not None and hasattr(series, "settle_s") and hasattr(series, "motion_s"):
        # six whole-robot states over the motion, for the report's snapshots (seed Fig. 3)
        snap_t = float(series.settle_s) + np.linspace(0.0, float(series.motion_s), SNAPSHOTS)
        rows = np.clip(np.searchsorted(times, snap_t), 0, len(times) - 1)
        arrays["snap_times"] = times[rows]
        arrays["snap_qpos"] = np.asarray(qpos, dtype=float)[rows]
    rel = Path("series") / f"{job.stem}.npz"
    path = out / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.partial.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)
    return rel.as_posix()
