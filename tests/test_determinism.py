"""alm and sequential are deterministic across processes: the same job run twice on a two-worker
pool and once in this process gives bit-identical motions (q, qd, qdd at the frame times)."""

from __future__ import annotations

import os

from test_runner_fakes import retarget_window

from bench import runner
from bench.jobs import expand_jobs
from bench.suite import load_suite

CLIP = "bandai2_wave_right_hand_normal_001.bvh"


def test_alm_and_sequential_twice_on_two_workers(clips_dir, tmp_path):
    (tmp_path / "s.toml").write_text(
        'robots = ["g1"]\n[methods.alm]\n[methods.alm_again]\nmethod = "alm"\n'
        '[methods.sequential]\n[methods.sequential_again]\nmethod = "sequential"\n'
    )
    jobs, _ = expand_jobs(load_suite(tmp_path / "s.toml"), [clips_dir / CLIP], tmp_path / "out", version="t")
    rows = {}
    runner.run_jobs(jobs, lambda job, row: rows.setdefault(job.label, row), execute=retarget_window, workers=2)
    assert len({rows[j.label]["worker"] for j in jobs}) == 2  # both workers ran jobs
    assert all(r["worker"] != f"{os.uname().nodename}:{os.getpid()}" for r in rows.values())
    for method in ("alm", "sequential"):
        here = retarget_window(next(j for j in jobs if j.label == method))
        assert here["status"] in ("ok", "not_converged", "infeasible")
        for label in (method, f"{method}_again"):
            row = rows[label]
            assert row["status"] == here["status"], row["error"]
            assert row["q_sha256"] == here["q_sha256"], label
            assert row["plan_max_torque_ratio"] == here["plan_max_torque_ratio"]
