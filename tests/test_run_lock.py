"""Two `run`s on one folder: the second refuses while the first runs (stand-in jobs that write a
recording the way bench.runjob does: a partial file, renamed when complete). No run lost, no
recording lost (the second run's start-up cleanup never touches the first one's partial files),
no duplicate rows; a later run finds everything done."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd

SCRIPT = textwrap.dedent(
    """
    import os, sys, time
    from pathlib import Path
    sys.path.insert(0, {tests!r})
    from test_runner_fakes import fake_execute, register_fake_method

    def execute(job):  # a stand-in run that records like bench.runjob: partial file, then rename
        row = fake_execute(job)
        rrd = Path(job.out_dir) / "rrd"
        partial = rrd / f".{{job.stem}}.partial.rrd"
        partial.write_bytes(b"recording " + job.run_key.encode())
        time.sleep(0.3)
        os.replace(partial, rrd / f"{{job.stem}}.rrd")
        row["rrd_path"] = f"rrd/{{job.stem}}.rrd"
        return row

    if __name__ == "__main__":  # the spawned workers import this file too
        register_fake_method()
        from bench.cli import main
        import bench.commands.run as cmd
        real = cmd.run
        cmd.run = lambda **kw: real(**kw, execute=execute)
        sys.exit(main(["run", "--suite", {suite!r}, "--out", {out!r}, "--workers", "2"]))
    """
)


def test_a_second_run_on_a_busy_folder_refuses_and_nothing_is_lost(tmp_path: Path) -> None:
    clips = tmp_path / "clips"
    clips.mkdir()
    for i in range(4):
        (clips / f"ok_{i}.bvh").write_text(f"HIERARCHY ok_{i}\n")
    suite = tmp_path / "suite.toml"
    suite.write_text('clips = ["clips"]\nrobots = ["g1"]\n[methods.fake]\n[methods.fake2]\nmethod = "fake"\n')
    out = tmp_path / "out"
    script = tmp_path / "run.py"
    script.write_text(SCRIPT.format(tests=str(Path(__file__).parent), suite=str(suite), out=str(out)))
    log = tmp_path / "executions.log"
    env = {**os.environ, "FAKE_LOG": str(log), "MIMICBENCH_CODE_VERSION": "lock-test"}
    expected = 4 * 2

    first = subprocess.Popen([sys.executable, str(script)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while not (log.exists() and log.read_text()):  # the first run is executing jobs
        assert time.monotonic() < deadline and first.poll() is None, first.communicate()
        time.sleep(0.05)
    second = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=60)
    out1, err1 = first.communicate(timeout=120)
    assert first.returncode == 0, err1
    assert second.returncode == 2 and second.stdout == ""
    assert second.stderr.startswith("mimicbench: error: ") and second.stderr.count("\n") == 1
    assert "another mimicbench run (pid" in second.stderr and "give another --out" in second.stderr

    df = pd.read_parquet(out / "runs.parquet")
    assert len(df) == expected and df["run_key"].is_unique
    assert len(log.read_text().splitlines()) == expected  # every run done once
    for rel in df["rrd_path"]:  # every recording there, whole
        assert (out / rel).read_bytes().startswith(b"recording ")
    assert not [p for p in out.rglob("*") if "partial" in p.name]

    third = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=120)
    assert third.returncode == 0 and f"({expected} already done" in third.stderr, third.stderr
    assert len(log.read_text().splitlines()) == expected
    assert len(list((out / "rows").glob("*.json"))) == expected
