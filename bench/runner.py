"""Run many jobs (clip x robot x method), each isolated, with timeouts, resume and progress.

A `Job` (bench.jobs) is everything one run needs, picklable, with its `run_key`; this module is the
backends: `run_jobs` executes the jobs on one and hands every finished row to `on_row` as it comes:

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

The job function (`execute`: bench.runjob.execute, or a stand-in in tests) returns a flat dict of metrics with
`status`; any exception it raises becomes a `failed` row with a one-line `error`.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from bench import progress
from bench.errors import BadInput, one_line
from bench.jobs import Job, code_version, expand_jobs  # noqa: F401 - the jobs' names, kept for callers

Execute = Callable[[Job], dict]


# ----------------------------------------------------------------------------- rows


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
        "controller": job.replay.get("controller", "held"),  # the replay's controller (bench.replay.settings)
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


def failed(job: Job, error: str, stage: str | None = None, partial: dict | None = None) -> dict:
    """A run that ended outside its worker's control (killed at its deadline, worker died): the
    figures it had reported (`partial`) are kept, `failed_stage` names where it was."""
    row = dict(partial or {})
    row.update(status="failed", error=error, wall_time_s=float("nan"), failed_stage=stage or "unknown")
    return finish_row(job, row)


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
    execute: Execute,
    backend: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
) -> None:
    """Execute `jobs` with `execute` (e.g. bench.runjob.execute), calling `on_row(job, row)` in this
    process as each one finishes."""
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

        def tell(name: str, info: dict, conn=conn) -> None:  # the parent keeps the last one
            with contextlib.suppress(BrokenPipeError, OSError):
                conn.send(("stage", name, dict(info)))

        with progress.listening(tell):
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


_STILL_RUNNING = object()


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
        self.stage, self.partial = "start", {}
        self.started = time.monotonic()
        self.last_clip = (job.clip_path, job.robot)
        self.conn.send(job)

    def receive(self):
        """Reads what the worker sent: its row when it finished, `_STILL_RUNNING` when it only
        said which stage it began, None when it died. Stage messages are kept on the worker."""
        try:
            while self.conn.poll():
                msg = self.conn.recv()
                if not (isinstance(msg, tuple) and msg and msg[0] == "stage"):
                    return msg
                _, self.stage, info = msg
                if info:
                    self.partial = info
        except (EOFError, OSError):
            return None
        return _STILL_RUNNING if self.process.is_alive() else None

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
                    row = w.receive()
                    if row is _STILL_RUNNING:
                        pass
                    elif row is None:
                        w.process.join(1)
                        on_row(job, failed(job, _death_reason(w.process), w.stage, w.partial))
                        w.kill()
                        pool.remove(w)
                        continue
                    else:
                        w.job = None
                        on_row(job, finish_row(job, row))
                        continue
                if now - w.started > job.timeout_s:
                    w.receive()  # the stage it reached, if it said
                    w.kill()
                    pool.remove(w)
                    error = f"timed out after {job.timeout_s:g} s in stage {w.stage} (worker killed)"
                    on_row(job, failed(job, error, w.stage, w.partial))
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


def _ray_task(execute: Execute, job: Job, inputs: dict) -> tuple[dict, dict[str, bytes]]:
    import ray.util

    from bench.rayship import run_shipped

    row, outputs = run_shipped(safe_execute, execute, job, inputs)
    # the node's address, not its host name: the nodes of one machine share a host name
    row["worker"] = f"ray:{ray.util.get_node_ip_address()}:{os.getpid()}"
    return row, outputs


def _ray_env() -> dict[str, str]:
    """The environment a cluster's workers get: one thread each, and our MIMICBENCH_* settings."""
    env = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    env.update({k: v for k, v in os.environ.items() if k.startswith("MIMICBENCH_")})
    return env


def _loopback_node(address: str) -> dict[str, str]:
    """A cluster on this machine's loopback (`ray start --node-ip-address 127.0.0.2`, the README's
    recipe): the driver joins it as that node. Ray maps 127.0.0.1 itself to the machine's network
    address, so the recipe uses other loopback addresses."""
    import ipaddress

    host = address.rsplit(":", 1)[0].removeprefix("ray://")
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        return {}
    return {"_node_ip_address": host} if loopback and host != "127.0.0.1" else {}


class _Inputs(dict):
    """{path: object ref}; resolved on the worker (Ray resolves only top-level argument refs)."""

    def resolve(self, ray) -> dict[str, tuple[str, bytes]]:
        return {p: ray.get(ref) for p, ref in self.items()}


def _run_ray(jobs: list[Job], on_row, execute: Execute, n_workers: int, address: str | None) -> None:
    try:
        import ray
    except ImportError:
        raise BadInput('the ray backend needs Ray: pip install "mimicbench[ray]"') from None
    from bench.rayship import check_nodes, input_files, sha256_bytes, write_outputs

    started_here = not ray.is_initialized()
    if started_here:
        threads = _ray_env()
        if address:
            ray.init(address=address, runtime_env={"env_vars": threads}, log_to_driver=False, **_loopback_node(address))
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
        check_nodes(ray, sorted({j.robot for j in jobs}))
        shipped: dict[str, Any] = {}  # driver path -> object ref of (sha256, bytes), put once

        def inputs_of(job: Job) -> dict[str, Any]:
            for path in input_files(job):
                if path not in shipped:
                    data = Path(path).read_bytes()
                    shipped[path] = ray.put((sha256_bytes(data), data))
            return {p: shipped[p] for p in input_files(job)}

        while pending or flying:
            while pending and len(flying) < slots:
                job = pending.pop(0)
                refs = inputs_of(job)
                flying[task.remote(execute_ref, job, _Inputs(refs))] = (job, time.monotonic())
            now = time.monotonic()
            wait_s = min([t0 + j.timeout_s - now for j, t0 in flying.values()] + [1.0])
            done, _ = ray.wait(list(flying), num_returns=1, timeout=max(0.0, wait_s))
            for ref in done:
                job, _ = flying.pop(ref)
                try:
                    row, outputs = ray.get(ref)
                    write_outputs(job.out_dir, outputs)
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
