"""Run many jobs (clip x robot x method), each isolated, with timeouts, resume and progress.

A `Job` is everything one run needs, picklable. `expand_jobs` turns a suite into jobs with their
`run_key`; `run_jobs` executes the ones not done yet on a backend and hands every finished row to
`on_row` as it comes:

- `local`: a pool of worker processes (spawn context) that live across runs, so imports, robot
  models and caches load once per worker. Each run has a deadline; a worker past it is killed
  (SIGKILL) and replaced, and the run becomes a `failed` row. A worker that dies (segfault,
  os._exit, out of memory) costs its run only. Workers die with the parent (PR_SET_PDEATHSIG).
- `ray`: the same runs as Ray tasks (one CPU each) on `ray_address` (e.g. `auto`, or
  `ray://head:10001`), on the Ray this process already started, or on a local Ray started for the
  run with `workers` CPUs. Hung tasks are cancelled with force. On a multi-node cluster every node
  needs mimicbench installed and must see the clip files and the run directory at the same paths
  (a shared file system): tasks read the clips and write motions/, rrd/ and series/ themselves;
  the rows come back to this process, which writes them.

The job function (`execute`, default `bench.runjob.execute`) returns a flat dict of metrics with
`status`; any exception it raises becomes a `failed` row with a one-line `error`.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import signal
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.errors import BadInput

Execute = Callable[["Job"], dict]
KEY_LENGTH = 20  # hex digits of the sha256 kept in run_key


@dataclass(frozen=True)
class Job:
    clip: str  # clip id (file stem)
    clip_path: str
    robot: str
    label: str  # the `method` column: a method entry's label or an external entry's label
    method: str  # the method run ("" for external motions)
    overrides: tuple[tuple[str, Any], ...]
    config: dict[str, Any]  # the method's full config after overrides (or the import settings)
    run_key: str
    out_dir: str
    timeout_s: float
    replay: dict[str, Any] = field(default_factory=dict)
    source: str = "method"  # "method" | "external"
    motion_file: str = ""  # external: the motion file
    motion_format: str = "auto"
    fps: float | None = None
    asf: str | None = None
    code_version: str = ""

    @property
    def stem(self) -> str:
        """File-name stem of this run's outputs (motion, rrd, time series)."""
        return f"{self.clip}__{self.robot}__{self.label}__{self.run_key[:12]}"

    @property
    def name(self) -> str:
        return f"{self.clip} {self.robot} {self.label}"


# ----------------------------------------------------------------------------- run keys


_hash_cache: dict[tuple[str, int, int], str] = {}


def file_sha256(path: str | Path) -> str:
    path = Path(path)
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _hash_cache:
        digest = hashlib.sha256()
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                digest.update(chunk)
        _hash_cache[key] = digest.hexdigest()
    return _hash_cache[key]


# sources that shape tables and reports but not a run's numbers or files: editing them keeps results
_NOT_RESULTS = (
    "bench/suites/",
    "bench/commands/",
    "bench/cli.py",
    "bench/compare.py",
    "bench/report.py",
    "bench/snapshots.py",
)


def code_version() -> str:
    """Package version + a hash of the source that decides results (bench/ and methods/ code and
    data files, less the presentation modules in _NOT_RESULTS), so an edit that can change a run
    gives new run keys; the git commit goes into meta.json.
    `$MIMICBENCH_CODE_VERSION` replaces it (to keep results across edits known not to matter)."""
    pinned = os.environ.get("MIMICBENCH_CODE_VERSION")
    if pinned:
        return pinned
    from importlib.metadata import PackageNotFoundError, version

    from bench.paths import REPO_ROOT

    try:
        pkg = version("mimicbench")
    except PackageNotFoundError:
        pkg = "0"
    digest = hashlib.sha256()
    files: list[Path] = []
    for top in ("bench", "methods"):
        root = REPO_ROOT / top
        files += [p for p in root.rglob("*") if p.suffix in (".py", ".toml", ".json") and p.is_file()]
    for p in sorted(files):
        rel = p.relative_to(REPO_ROOT).as_posix()
        if rel.startswith(_NOT_RESULTS) or "__pycache__" in rel:
            continue
        digest.update(rel.encode() + b"\0" + p.read_bytes() + b"\0")
    return f"{pkg}+{digest.hexdigest()[:12]}"


def robot_fingerprint(name: str) -> str:
    """sha256 of the robot's TOML and the URDF (and SRDF) it names."""
    from bench.paths import robots_dir
    from bench.robots.spec import load_spec

    toml = robots_dir() / f"{name}.toml"
    if not toml.is_file():
        known = sorted(p.stem for p in robots_dir().glob("*.toml"))
        raise BadInput(f"unknown robot {name!r} (known: {', '.join(known)})")
    digest = hashlib.sha256(toml.read_bytes())
    spec = load_spec(toml)
    for path in (spec.model.urdf, spec.model.srdf):
        if path is not None:
            digest.update(file_sha256(path).encode())
    return digest.hexdigest()


def make_run_key(parts: dict[str, Any]) -> str:
    text = json.dumps(parts, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:KEY_LENGTH]


# ----------------------------------------------------------------------------- jobs


def expand_jobs(
    suite: Any, clip_paths: list[Path], out_dir: Path, version: str | None = None
) -> tuple[list[Job], list[str]]:
    """Every clip x robot x (method entry | external entry) of the suite, with its run key.

    Returns the jobs and notes on what was left out (an external folder without a file for a clip).
    """
    import methods as method_registry
    from bench.clips import asf_for
    from bench.suite import clip_id

    version = version or code_version()
    notes: list[str] = []
    robots = {r: robot_fingerprint(r) for r in suite.robots}
    for e in suite.external:
        for r in e.robots or ():
            robots.setdefault(r, robot_fingerprint(r))
    configs = {}
    for m in suite.methods:
        method = method_registry.get(m.method)
        cfg = method_registry.make_config(method, dict(m.overrides))
        configs[m.label] = _plain(method_registry.config_dict(cfg))
    replays = _replay_tables(suite.replay, suite.source)
    jobs: list[Job] = []
    for clip_path in clip_paths:
        clip_path = Path(clip_path)
        cid = clip_id(clip_path)
        asf = asf_for(clip_path) if clip_path.suffix.lower() == ".amc" else None
        clip_hash = file_sha256(clip_path) + (file_sha256(asf) if asf else "")
        common = dict(clip=cid, clip_path=str(clip_path), out_dir=str(out_dir), timeout_s=suite.timeout_s)
        for robot in suite.robots:
            for m, replay in ((m, r) for m in suite.methods for r in replays):  # one run per controller
                key = make_run_key(
                    {
                        "clip": clip_hash,
                        "clip_id": cid,
                        "robot": robots[robot],
                        "label": m.label,
                        "method": m.method,
                        "config": configs[m.label],
                        "replay": replay,
                        "code": version,
                    }
                )
                jobs.append(
                    Job(
                        robot=robot,
                        label=m.label,
                        method=m.method,
                        overrides=m.overrides,
                        config=configs[m.label],
                        run_key=key,
                        replay=replay,
                        asf=str(asf) if asf else None,
                        code_version=version,
                        **common,
                    )
                )
        for e in suite.external:
            for robot in e.robots or suite.robots:
                found = _match_external(e.folder, cid, robot)
                if found is None:
                    notes.append(f"{e.label}: no motion file for {cid} on {robot} in {e.folder}")
                    continue
                if e.robots is None and found.parent.resolve() == Path(e.folder).resolve():
                    made_for = _robot_of(found, e.format, e.fps)
                    if made_for is not None and made_for != robot:
                        continue  # another robot's file: not a run of this one
                config = {"format": e.format, "fps": e.fps, "file": Path(found).name}
                for replay in replays:
                    args = (clip_hash, cid, robots, version, asf, common)
                    jobs.append(_external_job(e, robot, found, config, replay, *args))
    return jobs, notes


def _external_job(e, robot, found, config, replay, clip_hash, cid, robots, version, asf, common) -> Job:
    """The Job of one external motion file replayed under one controller's settings."""
    key = make_run_key(
        {
            "clip": clip_hash,
            "clip_id": cid,
            "robot": robots[robot],
            "label": e.label,
            "external": file_sha256(found),
            "config": config,
            "replay": replay,
            "code": version,
        }
    )
    return Job(
        robot=robot,
        label=e.label,
        method="",
        overrides=(),
        config=config,
        run_key=key,
        replay=replay,
        source="external",
        motion_file=str(found),
        motion_format=e.format,
        fps=e.fps,
        asf=str(asf) if asf else None,
        code_version=version,
        **common,
    )


@functools.cache
def _robot_of(path: Path, fmt: str, fps: float | None) -> str | None:
    """The robot a motion file is for, as the importer reads it (None when it cannot tell)."""
    try:
        from bench.importers import load_motion_file

        return str(load_motion_file(path, fmt, None, fps).robot)
    except Exception:  # noqa: BLE001 - undecided: the run itself will report the problem
        return None


def _replay_tables(settings: dict[str, Any], source: Any) -> list[dict[str, Any]]:
    """The [replay] table (bench.replay.settings) as one plain table per controller: each a
    run's `replay` settings and part of its run key."""
    from bench.replay.settings import parse_replay, settings_table

    def bad(message: str, _key: str | None = None) -> BadInput:
        return BadInput(message, source)

    s = parse_replay(settings, bad)
    return [settings_table(s, c) for c in s.controllers]


def _match_external(folder: Path, cid: str, robot: str) -> Path | None:
    if not Path(folder).is_dir():
        raise BadInput("external folder does not exist", folder)
    from bench.importers import match_external

    found = match_external(Path(folder), cid, robot=robot)
    return Path(found) if found else None


def _plain(obj: Any) -> Any:
    """JSON-plain copy (tuples to lists) so keys and rows compare equal after a round trip."""
    return json.loads(json.dumps(obj, default=str))


# ----------------------------------------------------------------------------- rows


def one_line(exc: BaseException) -> str:
    text = str(exc) if isinstance(exc, BadInput) else f"{type(exc).__name__}: {exc}"
    text = " ".join(text.split())
    return text[:400] if text else type(exc).__name__


def safe_execute(execute: Execute, job: Job) -> dict:
    """Run one job; a Python exception becomes a failed row (never propagates)."""
    start = time.perf_counter()
    try:
        row = dict(execute(job))
    except Exception as exc:  # noqa: BLE001 - one failing run must not stop the suite
        row = {"status": "failed", "error": one_line(exc)}
    row.setdefault("status", "ok")
    row.setdefault("error", "")
    row["wall_time_s"] = time.perf_counter() - start
    row["worker"] = f"{os.uname().nodename}:{os.getpid()}"
    return row


def finish_row(job: Job, row: dict) -> dict:
    """The row as stored: identity columns first, then what the job returned."""
    head = {
        "clip": job.clip,
        "robot": job.robot,
        "method": job.label,
        "status": row.get("status", "failed"),
        "error": row.get("error", "") or "",
        "run_key": job.run_key,
    }
    tail = {k: v for k, v in row.items() if k not in head}
    tail.setdefault("source", job.source)
    tail.setdefault("clip_path", job.clip_path)
    tail.setdefault("config", json.dumps(job.config, sort_keys=True))
    tail.setdefault("code_version", job.code_version)
    tail["finished_at"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    return {**head, **tail}


def failed(job: Job, error: str) -> dict:
    return finish_row(job, {"status": "failed", "error": error, "wall_time_s": float("nan")})


# ----------------------------------------------------------------------------- backends


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def run_jobs(
    jobs: list[Job],
    on_row: Callable[[Job, dict], None],
    *,
    execute: Execute | None = None,
    backend: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
) -> None:
    """Execute `jobs`, calling `on_row(job, row)` in this process as each one finishes."""
    if execute is None:
        from bench.runjob import execute
    workers = max(1, workers or default_workers())
    if not jobs:
        return
    if backend == "local":
        _run_local(jobs, on_row, execute, workers)
    elif backend == "ray":
        _run_ray(jobs, on_row, execute, workers, ray_address)
    else:
        raise BadInput(f"unknown backend {backend!r} (local, ray)")


def schedule(jobs: Iterable[Job]) -> list[Job]:
    """Longest first (clip file size as the proxy), so the last runs are short ones."""
    order = list(jobs)
    size = {}
    for j in order:
        try:
            size[j.clip_path] = os.path.getsize(j.clip_path)
        except OSError:
            size[j.clip_path] = 0
    return sorted(order, key=lambda j: -size[j.clip_path])


def pick_next(pending: list[Job], last: tuple[str, str] | None, taken: set) -> int:
    """Index of the job an idle worker runs next: one of the clip x robot it ran last (its clip
    and problem are cached), else the first of a clip x robot no busy worker is on, else the first."""
    for i, j in enumerate(pending):
        if (j.clip_path, j.robot) == last:
            return i
    for i, j in enumerate(pending):
        if (j.clip_path, j.robot) not in taken:
            return i
    return 0


def _worker_main(conn, execute: Execute) -> None:
    """A local worker: run jobs from `conn` until told to stop or the parent goes away."""
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and kills us
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        row = safe_execute(execute, job)
        try:
            conn.send(row)
        except (BrokenPipeError, OSError):
            return


def _die_with_parent() -> None:
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except OSError:
            pass


class _Worker:
    def __init__(self, ctx, execute: Execute):
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_worker_main, args=(child, execute), daemon=True)
        self.process.start()
        child.close()
        self.job: Job | None = None
        self.started = 0.0
        self.last_clip: tuple[str, str] | None = None

    def give(self, job: Job) -> None:
        self.job = job
        self.started = time.monotonic()
        self.last_clip = (job.clip_path, job.robot)
        self.conn.send(job)

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()
        self.process.join(5)
        self.conn.close()


def _death_reason(process) -> str:
    code = process.exitcode
    if code is None:
        return "worker process vanished"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"worker process killed by {name}"
    return f"worker process exited with code {code}"


def _run_local(jobs: list[Job], on_row, execute: Execute, n_workers: int) -> None:
    import multiprocessing as mp
    from multiprocessing.connection import wait

    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")  # one core per worker
    ctx = mp.get_context("spawn")
    pending = schedule(jobs)
    pool: list[_Worker] = []
    try:
        while pending or any(w.job for w in pool):
            # hand out work: a worker keeps its clip x robot when it can (warm caches)
            while pending:
                idle = next((w for w in pool if w.job is None), None)
                if idle is None:
                    if len(pool) >= n_workers:
                        break
                    idle = _Worker(ctx, execute)
                    pool.append(idle)
                taken = {w.last_clip for w in pool if w is not idle and w.job is not None}
                i = pick_next(pending, idle.last_clip, taken)
                try:
                    idle.give(pending[i])
                except OSError:  # it died while idle: replace it, the job stays pending
                    idle.kill()
                    pool.remove(idle)
                    continue
                pending.pop(i)
            busy = [w for w in pool if w.job is not None]
            now = time.monotonic()
            wait_s = min([w.started + w.job.timeout_s - now for w in busy] + [1.0])
            ready = wait([w.conn for w in busy] + [w.process.sentinel for w in busy], timeout=max(0.0, wait_s))
            now = time.monotonic()
            for w in busy:
                job = w.job
                row = None
                if w.conn in ready or w.process.sentinel in ready:
                    try:
                        if w.conn.poll():
                            row = w.conn.recv()
                    except (EOFError, OSError):
                        row = None
                    if row is None:
                        w.process.join(1)
                        on_row(job, failed(job, _death_reason(w.process)))
                        w.kill()
                        pool.remove(w)
                        continue
                    w.job = None
                    on_row(job, finish_row(job, row))
                elif now - w.started > job.timeout_s:
                    w.kill()
                    pool.remove(w)
                    on_row(job, failed(job, f"timed out after {job.timeout_s:g} s (worker killed)"))
    finally:
        for w in pool:
            if w.job is None and w.process.is_alive():
                with contextlib.suppress(OSError):
                    w.conn.send(None)
        deadline = time.monotonic() + 5
        for w in pool:
            if w.job is None:
                w.process.join(max(0.0, deadline - time.monotonic()))
            w.kill()


def _ray_task(execute: Execute, job: Job) -> dict:
    return safe_execute(execute, job)


def _run_ray(jobs: list[Job], on_row, execute: Execute, n_workers: int, address: str | None) -> None:
    try:
        import ray
    except ImportError:
        raise BadInput('the ray backend needs Ray: pip install "mimicbench[ray]"') from None
    started_here = not ray.is_initialized()
    if started_here:
        threads = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        if address:
            ray.init(address=address, runtime_env={"env_vars": threads}, log_to_driver=False)
        else:  # a local Ray for this run: its workers inherit our environment
            for var, value in threads.items():
                os.environ.setdefault(var, value)
            ray.init(num_cpus=n_workers, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
        slots = max(1, int(ray.cluster_resources().get("CPU", n_workers)))
        pending = schedule(jobs)
        flying: dict[Any, tuple[Job, float]] = {}
        execute_ref = ray.put(execute)
        while pending or flying:
            while pending and len(flying) < slots:
                job = pending.pop(0)
                flying[task.remote(execute_ref, job)] = (job, time.monotonic())
            now = time.monotonic()
            wait_s = min([t0 + j.timeout_s - now for j, t0 in flying.values()] + [1.0])
            done, _ = ray.wait(list(flying), num_returns=1, timeout=max(0.0, wait_s))
            for ref in done:
                job, _ = flying.pop(ref)
                try:
                    row = ray.get(ref)
                    on_row(job, finish_row(job, row))
                except Exception as exc:  # noqa: BLE001 - a crashed task is one failed row
                    on_row(job, failed(job, "ray task failed: " + one_line(exc)))
            now = time.monotonic()
            for ref, (job, t0) in list(flying.items()):
                if now - t0 > job.timeout_s:
                    ray.cancel(ref, force=True)
                    flying.pop(ref)
                    on_row(job, failed(job, f"timed out after {job.timeout_s:g} s (task cancelled)"))
    finally:
        if started_here:
            ray.shutdown()


# ----------------------------------------------------------------------------- progress


class Progress:
    """A bar with ETA on stderr (tqdm when it is installed and stderr is a terminal) and one log
    line per finished run."""

    def __init__(self, total: int, skipped: int = 0, stream=None):
        self.total = total
        self.done = 0
        self.skipped = skipped
        self.stream = stream or sys.stderr
        self.start = time.monotonic()
        self.bar = None
        if self.stream.isatty() and total:
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, file=self.stream, unit="run", dynamic_ncols=True, leave=False)
            except ImportError:
                self.bar = None

    def eta_s(self) -> float | None:
        if not self.done:
            return None
        elapsed = time.monotonic() - self.start
        return elapsed / self.done * (self.total - self.done)

    def update(self, row: dict) -> None:
        self.done += 1
        eta = self.eta_s()
        eta_text = "" if eta is None or self.done == self.total else f", eta {_hms(eta)}"
        line = f"[{self.done}/{self.total}{eta_text}] {row['clip']} {row['robot']} {row['method']}: {_result(row)}"
        if self.bar is not None:
            self.bar.write(line, file=self.stream)
            self.bar.update(1)
        else:
            self.stream.write(line + "\n")
            self.stream.flush()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _result(row: dict) -> str:
    wall = row.get("wall_time_s")
    took = f" in {wall:.1f} s" if isinstance(wall, (int, float)) and wall == wall else ""
    if row["status"] == "failed":
        return f"failed{took}: {row.get('error', '')}"
    bits = []
    for key, label in (("plan_max_torque_ratio", "torque"), ("sim_min_zmp_margin_m", "zmp"), ("sim_fell", "fell")):
        value = row.get(key)
        if isinstance(value, bool):
            bits.append(f"{label} {'yes' if value else 'no'}")
        elif isinstance(value, (int, float)) and value == value:
            bits.append(f"{label} {value:.3g}")
    return f"{row['status']}{took}" + (f" ({', '.join(bits)})" if bits else "")


def _hms(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}h{m:02d}m" if h else (f"{m}m{s:02d}s" if m else f"{s}s")
