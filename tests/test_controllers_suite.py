"""A suite with several controllers: one run (row, run key) per controller, the plan computed once."""

from __future__ import annotations

from pathlib import Path

from bench import runjob
from bench.clips.demo import demo_clips_dir
from bench.jobs import expand_jobs
from bench.suite import load_suite, resolve_clips


def test_each_controller_is_a_run_and_they_share_one_plan(tmp_path: Path):
    suite_file = tmp_path / "s.toml"
    suite_file.write_text('robots = ["g1"]\n[methods.kinematic]\n[replay]\ncontrollers = ["held", "wbc"]\n')
    suite = load_suite(suite_file)
    clip = [p for p in resolve_clips(suite, [demo_clips_dir()]) if "wave" in p.name]
    jobs, _ = expand_jobs(suite, clip, tmp_path / "out", version="test")
    assert sorted(j.replay.get("controller", "held") for j in jobs) == ["held", "wbc"]
    assert len({j.run_key for j in jobs}) == 2 and len({j.stem for j in jobs}) == 2
    cache = runjob.WorkerCache()
    first, second = (cache.retargeted(j) for j in jobs)
    assert first is second  # solved once: the second controller's run replays the same plan
