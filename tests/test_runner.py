"""Runner machinery with a stand-in job function: isolation, timeouts, run keys, progress."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from conftest import gmr_dir
from test_runner_fakes import fake_execute, register_fake_method

from bench import runner
from bench.suite import load_suite, resolve_clips


def _suite(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "suite.toml"
    path.write_text(body)
    return path


def _clips(folder: Path, names: list[str]) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for n in names:
        p = folder / f"{n}.bvh"
        p.write_text(f"HIERARCHY fake {n}\n")
        paths.append(p)
    return paths


@pytest.fixture
def fake_method():
    register_fake_method()


def _jobs(tmp_path: Path, names: list[str], timeout: float = 60, methods: str = "[methods.fake]"):
    folder = "clips/" + "-".join(names)
    clips = _clips(tmp_path / folder, names)
    suite = load_suite(_suite(tmp_path, f'clips = ["{folder}"]\nrobots = ["g1"]\ntimeout_s = {timeout}\n{methods}\n'))
    assert resolve_clips(suite, []) == [c.resolve() for c in sorted(clips)]
    jobs, notes = runner.expand_jobs(suite, resolve_clips(suite, []), tmp_path / "out", version="test")
    assert notes == []
    return jobs


def test_each_failure_is_one_failed_row_and_the_rest_goes_on(tmp_path, fake_method):
    jobs = _jobs(tmp_path, ["ok_a", "crash", "hang", "raise", "exit", "bad", "ok_b"], timeout=4)
    rows = {}
    runner.run_jobs(jobs, lambda job, row: rows.setdefault(job.clip, row), execute=fake_execute, workers=2)
    assert sorted(rows) == sorted(j.clip for j in jobs)
    for name in ("ok_a", "ok_b"):
        assert rows[name]["status"] in ("ok", "infeasible") and rows[name]["error"] == ""
        assert rows[name]["plan_max_torque_ratio"] > 0
    assert rows["crash"]["status"] == "failed" and "SIGSEGV" in rows["crash"]["error"]
    assert rows["exit"]["status"] == "failed" and "exited with code 3" in rows["exit"]["error"]
    assert rows["hang"]["status"] == "failed" and "timed out after 4 s" in rows["hang"]["error"]
    assert rows["raise"] == {
        **rows["raise"],
        "status": "failed",
        "error": "RuntimeError: solver exploded at iteration 7",
    }
    assert rows["bad"]["error"].endswith(":40: frame 12 has 3 values, expected 96")
    for row in rows.values():
        assert "\n" not in row["error"]
        assert set(row) >= {"clip", "robot", "method", "status", "error", "run_key"}


def test_run_key_follows_clip_bytes_robot_config_and_code(tmp_path, fake_method):
    base = {j.clip: j.run_key for j in _jobs(tmp_path, ["c1", "c2"])}
    assert len(set(base.values())) == 2
    again = {j.clip: j.run_key for j in _jobs(tmp_path, ["c1", "c2"])}
    assert again == base  # same inputs, same keys
    (tmp_path / "clips" / "c1-c2" / "c1.bvh").write_text("HIERARCHY changed\n")
    clips = resolve_clips(load_suite(tmp_path / "suite.toml"), [])
    changed, _ = runner.expand_jobs(load_suite(tmp_path / "suite.toml"), clips, tmp_path / "out", version="test")
    keys = {j.clip: j.run_key for j in changed}
    assert keys["c1"] != base["c1"] and keys["c2"] == base["c2"]
    other_code, _ = runner.expand_jobs(load_suite(tmp_path / "suite.toml"), clips, tmp_path / "out", version="x")
    assert {j.clip: j.run_key for j in other_code}["c2"] != base["c2"]
    tuned = _jobs(tmp_path, ["c2"], methods="[methods.fake]\ngain = 2.0")
    assert tuned[0].run_key != base["c2"] and tuned[0].config == {"gain": 2.0, "steps": 3}
    same_as_default = _jobs(tmp_path, ["c2"], methods="[methods.fake]\ngain = 1.0")
    assert same_as_default[0].run_key == base["c2"]  # the full config decides, not how it is written
    talos = load_suite(_suite(tmp_path, 'clips = ["clips/c1-c2"]\nrobots = ["talos"]\nmethods = ["fake"]\n'))
    t_jobs, _ = runner.expand_jobs(talos, clips, tmp_path / "out", version="test")
    assert {j.clip: j.run_key for j in t_jobs}["c2"] != base["c2"]


def test_code_version_hashes_the_source():
    v = runner.code_version()
    assert v.startswith("0.1.0+") and len(v.split("+")[1]) == 12
    assert runner.code_version() == v


def test_unknown_robot_is_bad_input(tmp_path, fake_method):
    from bench.errors import BadInput

    _clips(tmp_path / "clips", ["a"])  # noqa
    suite = load_suite(_suite(tmp_path, 'clips = ["clips"]\nrobots = ["r2d2"]\nmethods = ["fake"]\n'))
    with pytest.raises(BadInput, match="unknown robot 'r2d2'"):
        runner.expand_jobs(suite, resolve_clips(suite, []), tmp_path / "out", version="t")


def test_progress_prints_a_line_per_run_with_eta():
    stream = io.StringIO()
    p = runner.Progress(3, stream=stream)
    for i, status in enumerate(["ok", "failed", "infeasible"]):
        p.update(
            {
                "clip": f"c{i}",
                "robot": "g1",
                "method": "alm",
                "status": status,
                "error": "boom",
                "wall_time_s": 1.5,
                "plan_max_torque_ratio": 1.25,
            }
        )
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("[1/3, eta ") and "c0 g1 alm: ok in 1.5 s (torque 1.25)" in lines[0]
    assert "failed in 1.5 s: boom" in lines[1]
    assert lines[2].startswith("[3/3] ")


def test_schedule_runs_long_clips_first(tmp_path, fake_method):
    jobs = _jobs(tmp_path, ["short", "long"])
    Path(jobs[0].clip_path).write_text("x" * 10_000) if jobs[0].clip == "long" else Path(jobs[1].clip_path).write_text(
        "x" * 10_000
    )
    assert runner.schedule(jobs)[0].clip == "long"


def test_workers_keep_their_clip_and_robot(tmp_path, fake_method):
    jobs = _jobs(tmp_path, ["a", "b"], methods='[methods.fake]\n[methods.fake2]\nmethod = "fake"\ngain = 2.0')
    assert [(j.clip, j.label) for j in jobs] == [("a", "fake"), ("a", "fake2"), ("b", "fake"), ("b", "fake2")]
    a = (jobs[0].clip_path, "g1")
    pending = jobs[1:]  # a worker took (a, fake)
    # that worker gets clip a again (its clip and problem are cached) ...
    assert pending[runner.pick_next(pending, a, set())].clip == "a"
    # ... and a second worker starts on clip b rather than building clip a's problem too
    assert pending[runner.pick_next(pending, None, {a})].clip == "b"
    assert runner.pick_next(pending[:1], None, {a}) == 0


def test_unknown_replay_setting_is_bad_input_before_any_run(tmp_path, fake_method):
    from bench.errors import BadInput

    with pytest.raises(BadInput, match="unknown \\[replay\\] setting 'hold'.*hold_s"):
        _jobs(tmp_path, ["a"], methods="[methods.fake]\n[replay]\nhold = 1.0")
    assert _jobs(tmp_path, ["a"], methods="[methods.fake]\n[replay]\nhold_s = 0.5\nrrd = false")[0].replay == {
        "hold_s": 0.5,
        "rrd": False,
    }


def test_external_files_run_on_the_robot_they_are_for(clips_dir):
    """The shared GMR outputs are G1 motions: with talos and g1 in the suite they make g1 runs only."""
    from bench.suite import parse_suite

    peers = gmr_dir()
    if not peers.is_dir():
        pytest.skip("no shared GMR outputs")
    suite = parse_suite(
        {
            "clips": ["cmu_02_05", "cmu_02_06"],
            "robots": ["talos", "g1"],
            "methods": ["kinematic"],
            "external": [{"label": "gmr", "folder": str(peers)}],
        },
        None,
    )
    jobs, notes = runner.expand_jobs(suite, resolve_clips(suite, [clips_dir]), Path("/nonexistent"), version="t")
    ext = [(j.clip, j.robot, Path(j.motion_file).name) for j in jobs if j.source == "external"]
    assert ext == [("cmu_02_05_punch_strike", "g1", "cmu_02_05_punch_strike.pkl")]
    assert len([j for j in jobs if j.label == "kinematic"]) == 4
    assert any("no motion file for cmu_02_06" in n for n in notes)
