"""A fresh install on any day: the lock, `run`'s exit status, failed rows that keep their figures
and name their stage, clip folders of symlinks, stage progress on stderr."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import mujoco
import pytest
from packaging.requirements import Requirement

from bench import lock, progress, runjob, runner
from bench.paths import REPO_ROOT
from bench.robots.mjcf import _GEOM_ATTRS
from bench.suite import load_suite, resolve_clips

MIMICBENCH = Path(sys.executable).with_name("mimicbench")


def test_lock_pins_every_requirement_inside_the_pyproject_ranges():
    pins = lock.read_lock()
    project = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    reqs += [Requirement(r) for extra in project["optional-dependencies"].values() for r in extra]
    for req in reqs:
        name = lock.normalise(req.name)
        assert name in pins, f"{req.name} is not in constraints.txt"
        assert req.specifier.contains(pins[name]), f"{req.name}: lock {pins[name]} outside {req.specifier}"
    # the physics pair moves together: dm-control 1.0.53 was built against mujoco 4.1.0
    assert (pins["mujoco"], pins["dm-control"]) == ("4.1.0", "1.0.53")


def test_lock_differences_name_the_package_and_both_versions(monkeypatch):
    pins = {"numpy": "0.0.1", "mujoco": mujoco.__version__, "not-installed-extra": "99"}
    diffs = lock.differences(pins)
    assert [(d.package, d.locked) for d in diffs] == [("numpy", "0.0.1")]  # an absent extra is no difference
    assert diffs[0].installed and diffs[0].installed != "0.0.1"


def test_moved_geoms_copy_what_this_mujoco_offers():
    # the fixed list broke when MuJoCo 4.1 dropped `solmix`: the fields now come from the spec object
    geom = mujoco.MjSpec().worldbody.add_geom()
    assert {"size", "contype", "conaffinity", "friction", "solref", "meshname"} <= set(_GEOM_ATTRS)
    assert "solmix" not in _GEOM_ATTRS or hasattr(geom, "solmix")
    assert not {"name", "pos", "quat", "alt", "parent"} & set(_GEOM_ATTRS)
    for attr in _GEOM_ATTRS:
        setattr(geom, attr, getattr(geom, attr))  # every one readable and writable


def _bvh(path: Path, text: str = "HIERARCHY fake\n") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_a_folder_of_symlinks_is_that_folders_clips_and_one_clip_is_one(tmp_path):
    real = [_bvh(tmp_path / "store" / f"c{i}.bvh", f"HIERARCHY {i}\n") for i in range(3)]
    links = tmp_path / "set"
    links.mkdir()
    (links / "first.bvh").symlink_to(real[0])
    (links / "second.bvh").symlink_to(real[1])
    (links / "again.bvh").symlink_to(real[1])  # the same clip twice
    (links / "folder").symlink_to(tmp_path / "store", target_is_directory=True)
    suite = load_suite(_write(tmp_path / "s.toml", 'robots = ["g1"]\n[methods.kinematic]\n'))
    found = resolve_clips(suite, [links])
    assert [p.name for p in found] == ["again.bvh", "first.bvh"]  # sorted, `second` is `again`
    assert {p.resolve() for p in found} == {real[0].resolve(), real[1].resolve()}
    body = f'clips = ["{links / "folder"}"]\nrobots = ["g1"]\n[methods.kinematic]\n'
    nested = load_suite(_write(tmp_path / "n.toml", body))
    assert [p.name for p in resolve_clips(nested, [])] == ["c0.bvh", "c1.bvh", "c2.bvh"]


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_stage_listeners_see_each_stage_once_and_stderr_lines_name_it(capsys):
    seen = []
    with progress.listening(lambda name, info: seen.append((name, dict(info)))):
        progress.stage("reference")
        progress.stage("replay", plan_max_torque_ratio=0.5)
    progress.stage("not heard")
    assert seen == [("reference", {}), ("replay", {"plan_max_torque_ratio": 0.5})]
    with progress.listening(progress.StderrLines("clip on g1, alm")):
        progress.stage("reference")  # the first stage is not announced (bad input stays one line)
        assert capsys.readouterr().err == ""
        progress.stage("solve", iteration=3)
    assert "mimicbench: clip on g1, alm: solve (reference took " in capsys.readouterr().err


def test_a_replay_that_raises_keeps_the_plan_figures_and_names_the_stage(tmp_path, monkeypatch):
    import bench.replay

    def broken(*args, **kwargs):
        raise RuntimeError("the physics engine moved")

    monkeypatch.setattr(bench.replay, "replay", broken)
    from bench.clips.demo import demo_clips_dir

    suite = load_suite(_write(tmp_path / "s.toml", 'robots = ["g1"]\n[methods.kinematic]\n[replay]\nrrd = false\n'))
    clip = [p for p in resolve_clips(suite, [demo_clips_dir()]) if "wave" in p.name]
    jobs, _ = runner.expand_jobs(suite, clip, tmp_path / "out", version="test")
    row = runjob.execute(jobs[0])
    assert row["status"] == "failed" and row["failed_stage"] == "replay"
    assert "RuntimeError: the physics engine moved" in row["error"]
    assert row["plan_max_torque_ratio"] > 0 and row["fidelity_joint_rmse_rad"] >= 0  # computed before
    assert (tmp_path / "out" / row["motion_path"]).is_file()


def test_a_suite_whose_runs_all_fail_exits_1_after_writing_every_row(tmp_path):
    """`timeout_s = 0.001`: every run is killed at its deadline; the rows say failed and where; the
    clips come from a folder of symlinks."""
    from bench.clips.demo import demo_clips_dir

    links = tmp_path / "links"
    links.mkdir()
    for clip in sorted(demo_clips_dir().glob("*.bvh"))[:2]:
        (links / clip.name).symlink_to(clip)
    suite = _write(tmp_path / "s.toml", 'robots = ["g1"]\ntimeout_s = 0.001\n[methods.kinematic]\n')
    out = tmp_path / "out"
    env = {**os.environ, "MIMICBENCH_CODE_VERSION": "test"}
    cmd = [str(MIMICBENCH), "run", "--suite", str(suite), "--clips", str(links), "--out", str(out), "--workers", "1"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 1, res.stderr
    assert "mimicbench: error: 2 of 2 runs failed; first: " in res.stderr
    rows = [json.loads(p.read_text()) for p in (out / "rows").glob("*.json")]
    assert sorted(r["clip"] for r in rows) == sorted(p.stem for p in links.iterdir())
    for row in rows:
        assert row["status"] == "failed" and "timed out after 0.001 s in stage" in row["error"]
        assert row["failed_stage"] in ("start", "clip", "reference", "solve")
    assert (out / "runs.parquet").is_file() and (out / "summary.md").is_file()
    meta = json.loads((out / "meta.json").read_text())
    assert meta["lock"]["lock_file"] == "constraints.txt" and isinstance(meta["lock"]["matches_lock"], bool)


@pytest.mark.parametrize("as_json", [False, True])
def test_retarget_prints_its_stages_on_stderr_unless_json(tmp_path, as_json):
    from bench.clips.demo import demo_clips_dir

    clip = sorted(demo_clips_dir().glob("*wave*.bvh"))[0]
    cmd = [str(MIMICBENCH), "retarget", str(clip), "--robot", "g1", "--method", "kinematic"]
    res = subprocess.run(cmd + (["--json"] if as_json else []), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    stages = [line.split(": ")[2].split(" ")[0] for line in res.stderr.splitlines() if line.startswith("mimicbench:")]
    assert stages == ([] if as_json else ["reference", "solve", "plan_check", "fidelity"])
    if as_json:
        json.loads(res.stdout)
