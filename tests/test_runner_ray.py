"""The Ray backend (a local Ray with 2 CPUs) gives the same rows as the local backend."""

from __future__ import annotations

import pytest

ray = pytest.importorskip("ray")

import test_runner_fakes  # noqa: E402
from test_runner_fakes import fake_execute, register_fake_method  # noqa: E402

from bench import runner  # noqa: E402
from bench.results import TIMING_COLUMNS  # noqa: E402
from bench.suite import load_suite, resolve_clips  # noqa: E402


def _strip(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in TIMING_COLUMNS}


def test_ray_rows_equal_local_rows(tmp_path):
    register_fake_method()
    clips = tmp_path / "clips"
    clips.mkdir()
    for name in ("ok_a", "ok_b", "raise_c", "hang_d"):
        (clips / f"{name}.bvh").write_text(f"HIERARCHY {name}\n")
    (tmp_path / "s.toml").write_text('clips = ["clips"]\nrobots = ["g1", "talos"]\ntimeout_s = 6\nmethods = ["fake"]\n')
    suite = load_suite(tmp_path / "s.toml")
    jobs, _ = runner.expand_jobs(suite, resolve_clips(suite, []), tmp_path / "out", version="t")
    local, remote = {}, {}
    runner.run_jobs(jobs, lambda j, r: local.setdefault(j.run_key, r), execute=fake_execute, workers=2)
    ray.cloudpickle.register_pickle_by_value(test_runner_fakes)  # Ray workers cannot import tests/
    try:
        runner.run_jobs(
            jobs, lambda j, r: remote.setdefault(j.run_key, r), execute=fake_execute, workers=2, backend="ray"
        )
    finally:
        ray.cloudpickle.unregister_pickle_by_value(test_runner_fakes)
    assert not ray.is_initialized()  # the Ray it started is shut down
    assert set(local) == set(remote) == {j.run_key for j in jobs}
    for key in local:
        lo, re = _strip(local[key]), _strip(remote[key])
        if lo["clip"].startswith("hang"):  # both time out, with their backend's words
            assert lo["status"] == re["status"] == "failed" and "timed out after 6 s" in re["error"]
            continue
        assert lo == re
    assert sum(r["status"] == "failed" for r in remote.values()) == 4
