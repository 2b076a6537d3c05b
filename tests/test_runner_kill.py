"""SIGKILL a suite midway, run it again: it finishes with exactly one row per run (stand-in job)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd

SCRIPT = textwrap.dedent(
    """
    import sys
    sys.path.insert(0, {tests!r})
    from test_runner_fakes import fake_execute, register_fake_method

    if __name__ == "__main__":  # the spawned workers import this file too
        register_fake_method()
        from bench.cli import main
        import bench.commands.run as cmd
        real = cmd.run
        cmd.run = lambda **kw: real(**kw, execute=fake_execute)
        sys.exit(main(["run", "--suite", {suite!r}, "--out", {out!r}, "--workers", "2", *sys.argv[1:]]))
    """
)


def test_sigkill_midway_then_rerun_gives_exactly_the_expected_rows(tmp_path):
    clips = tmp_path / "clips"
    clips.mkdir()
    names = [f"ok_{i}" for i in range(8)]
    for n in names:
        (clips / f"{n}.bvh").write_text(f"HIERARCHY {n}\n")
    suite = tmp_path / "suite.toml"
    suite.write_text(
        'clips = ["clips"]\nrobots = ["g1", "talos"]\n[methods.fake]\n[methods.fake2]\nmethod = "fake"\ngain = 3.0\n'
    )
    out = tmp_path / "out"
    log = tmp_path / "executions.log"
    script = tmp_path / "run.py"
    script.write_text(SCRIPT.format(tests=str(Path(__file__).parent), suite=str(suite), out=str(out)))
    env = {**os.environ, "FAKE_SLEEP_S": "0.25", "FAKE_LOG": str(log), "MIMICBENCH_CODE_VERSION": "kill-test"}
    expected = len(names) * 2 * 2

    proc = subprocess.Popen([sys.executable, str(script)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    rows_dir = out / "rows"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if rows_dir.is_dir() and len(list(rows_dir.glob("*.json"))) >= 3:
            break
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    done_before = len(list(rows_dir.glob("*.json")))
    assert 3 <= done_before < expected
    time.sleep(0.5)  # the workers die with the parent (PR_SET_PDEATHSIG)
    executed_before = len(log.read_text().splitlines())

    res = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert f"{expected} runs ({done_before} already done" in res.stderr
    df = pd.read_parquet(out / "runs.parquet")
    assert len(df) == expected
    assert df["run_key"].is_unique
    assert not df.duplicated(["clip", "robot", "method"]).any()
    assert set(df["method"]) == {"fake", "fake2"} and set(df["robot"]) == {"g1", "talos"}
    assert len(list(rows_dir.glob("*.json"))) == expected
    assert pd.read_csv(out / "runs.csv")["run_key"].tolist() == df["run_key"].tolist()
    # nothing half-written anywhere, and finished runs were not redone
    assert not [p for p in out.rglob("*") if ".tmp" in p.name or "partial" in p.name]
    executed = log.read_text().splitlines()
    assert len(executed) - executed_before == expected - done_before
    assert "| fake2 |" in res.stdout  # the comparison table

    # a third run has nothing to do; --no-resume redoes everything into the same rows
    res = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and f"({expected} already done" in res.stderr
    assert len(log.read_text().splitlines()) == len(executed)
    res = subprocess.run(
        [sys.executable, str(script), "--no-resume"], env=env, capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0 and f"{expected} runs (0 already done" in res.stderr
    assert len(log.read_text().splitlines()) == len(executed) + expected
    assert len(list(rows_dir.glob("*.json"))) == expected
    assert len(pd.read_parquet(out / "runs.parquet")) == expected
