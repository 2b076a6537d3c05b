"""`mimicbench run` and `mimicbench compare`."""

from __future__ import annotations

import contextlib
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from bench.errors import BadInput
from bench.lock import lock_report


def run(
    suite: str = "default",
    clips: list[Path] | None = None,
    robots: str | None = None,
    methods: str | None = None,
    out: Path = Path("runs/latest"),
    workers: int | None = None,
    backend: str = "local",
    ray_address: str | None = None,
    resume: bool = True,
    execute=None,
    quiet: bool = False,
) -> int:
    """Run the suite into `out`, then print the comparison table (by method) on stdout."""
    from bench import results, runjob, runner
    from bench.jobs import code_version, expand_jobs
    from bench.paths import clip_search_path
    from bench.suite import load_suite, resolve_clips, with_overrides

    if workers is not None and workers < 1:
        raise BadInput(f"--workers must be at least 1, got {workers}")
    spec = with_overrides(load_suite(suite), clips=list(clips or []), robots=robots, methods=methods)
    clip_paths = resolve_clips(spec, clip_search_path(list(clips or [])))
    if not clip_paths:
        raise BadInput("the suite covers no clips (check --clips and the suite's clips list)")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BadInput("--out exists and is not a directory", out)
    for sub in ("rows", "motions", "rrd", "plots"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    results.clean_partials(out)
    version = code_version()
    jobs, notes = expand_jobs(spec, clip_paths, out, version)
    done = results.done_keys(out) if resume else set()
    todo = [j for j in jobs if j.run_key not in done]
    n_workers = workers or runner.default_workers()
    meta = _meta(spec, clip_paths, version, backend, n_workers, ray_address)
    meta["runs"] = len(jobs)
    meta["already_done"] = len(jobs) - len(todo)
    results.write_json(out / "meta.json", meta)
    log = sys.stderr
    if meta["lock"]["differences"]:
        log.write(
            "mimicbench: note: versions differ from the tested lock (constraints.txt): "
            + ", ".join(meta["lock"]["differences"])
            + "\n"
        )
    for note in notes:
        log.write(f"mimicbench: note: {note}\n")
    log.write(
        f"mimicbench: suite {spec.name}: {len(clip_paths)} clips x {len(spec.robots)} robots, "
        f"{len(jobs)} runs ({len(jobs) - len(todo)} already done in {out}), "
        f"backend {backend}, {min(n_workers, max(1, len(todo)))} workers\n"
    )
    log.flush()
    progress = runner.Progress(len(todo), stream=log)
    counts: dict[str, int] = {}

    def on_row(job, row: dict[str, Any]) -> None:
        results.write_row(out, row)
        counts[row["status"]] = counts.get(row["status"], 0) + 1
        progress.update(row)

    start = time.monotonic()
    try:
        execute = execute or runjob.execute
        runner.run_jobs(todo, on_row, execute=execute, backend=backend, workers=n_workers, ray_address=ray_address)
    finally:
        progress.close()
        table = results.write_tables(out, [j.run_key for j in jobs])
    meta["finished_at"] = _now()
    meta["elapsed_s"] = round(time.monotonic() - start, 3)
    meta["status_counts_this_run"] = counts
    results.write_json(out / "meta.json", meta)
    try:
        from bench.report import write_report

        write_report(out, table, meta)
    except Exception as exc:  # noqa: BLE001 - a report problem must not lose the results
        log.write(f"mimicbench: warning: report not written: {type(exc).__name__}: {exc}\n")
    log.write(f"mimicbench: {len(todo)} runs in {meta['elapsed_s']:.1f} s; results in {out}\n")
    current = table[table["run_key"].isin({j.run_key for j in jobs})]
    if not quiet:
        from bench.compare import compare_table, format_table

        sys.stdout.write(format_table(compare_table(current, "method"), "method", "md") + "\n")
    return _exit_status(current, log)


def _exit_status(current, log) -> int:
    """0 when every run of the suite ended ok, not_converged or infeasible (results); 1 when any
    `failed`, with the count and the first error on stderr."""
    if current.empty:
        return 0
    bad = current[current["status"].astype(str) == "failed"]
    if bad.empty:
        return 0
    first = bad.iloc[0]
    stage = first.get("failed_stage") if "failed_stage" in bad.columns else None
    where = f" in stage {stage}" if isinstance(stage, str) and stage else ""
    log.write(
        f"mimicbench: error: {len(bad)} of {len(current)} runs failed; first: {first['clip']} / {first['robot']} / "
        f"{first['method']}{where}: {first.get('error', '')}\n"
    )
    return 1


def compare(dir: Path, by: str = "method", format: str = "md") -> int:
    from bench.compare import compare_table, format_table
    from bench.results import read_table

    table = read_table(Path(dir))
    if table.empty:
        raise BadInput("the run directory holds no runs", dir)
    text = format_table(compare_table(table, by), by, format)
    sys.stdout.write(text.rstrip("\n") + "\n")
    return 0


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _meta(spec, clip_paths, version: str, backend: str, workers: int, ray_address: str | None) -> dict[str, Any]:
    return {
        "started_at": _now(),
        "command": ["mimicbench", *sys.argv[1:]] if Path(sys.argv[0]).name == "mimicbench" else None,
        "code_version": version,
        "git": git_info(),
        "machine": machine_info(),
        "versions": package_versions(),
        "lock": lock_report(),
        "backend": backend,
        "workers": workers,
        "ray_address": ray_address,
        "suite": spec.describe(),
        "clips": [str(p) for p in clip_paths],
    }


def git_info() -> dict[str, Any]:
    from bench.paths import REPO_ROOT

    def git(*args: str) -> str | None:
        try:
            res = subprocess.run(["git", "-C", str(REPO_ROOT), *args], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return res.stdout.strip() if res.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"commit": commit, "dirty": bool(status) if status is not None else None}


def machine_info() -> dict[str, Any]:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gb = None
    with contextlib.suppress(ValueError, OSError, AttributeError):
        mem_gb = round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count()
    return {
        "hostname": platform.node(),
        "system": f"{platform.system()} {platform.release()}",
        "machine": platform.machine(),
        "cpu": cpu,
        "cores": cores,
        "memory_gb": mem_gb,
        "python": platform.python_version(),
    }


def package_versions() -> dict[str, str | None]:
    from importlib.metadata import PackageNotFoundError, version

    names = [
        "mimicbench",
        "numpy",
        "scipy",
        "pandas",
        "pyarrow",
        "mujoco",
        "dm-control",
        "pin",
        "coal",
        "clarabel",
        "example-robot-data",
        "rerun-sdk",
        "matplotlib",
        "ray",
    ]
    found = {}
    for name in names:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = None
    return found
