"""The rerun recording of a replay: it opens with the SDK's own reader and holds the entities."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from bench.clips import load_clip
from bench.motion import Motion
from bench.replay import replay
from bench.robots import load_robot

# the venv's own `rerun` even when the venv is not activated (as in CI)
RERUN = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")


@pytest.fixture(scope="module")
def recording(tmp_path_factory, clips_dir):
    robot = load_robot("g1")
    human = load_clip(clips_dir / "cmu_05_12_dance_arms_high_slow.bvh")
    names = robot.upper_joint_names
    times = np.linspace(0.0, 2.0, 21)
    q = np.tile(robot.upper_rest_q, (len(times), 1))
    q[:, names.index("left_elbow_joint")] += 0.3 * np.sin(np.pi * times / 2.0)
    motion = Motion.from_samples(times, q, names, robot="g1")
    path = tmp_path_factory.mktemp("rrd") / "g1.rrd"
    result = replay(robot, motion, human=human, rrd_path=str(path), settle_s=0.5, hold_s=0.5)
    return path, result, robot


def test_rrd_holds_the_entities(recording):
    path, result, robot = recording
    assert result.rrd_path == str(path) and path.stat().st_size > 0
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1
    assert len(reader.blueprints()) == 1  # the saved default blueprint
    store = reader.store()
    entities = set(store.schema().entity_paths())
    for e in (
        f"/world/robot/{robot.pelvis}",
        "/world/human/bones",
        "/world/zmp",
        "/world/plan_zmp",
        "/world/support",
        "/world/floor",
        "/plots/torque_ratio/left_arm",
        "/plots/torque_ratio/right_arm",
        "/plots/torque_ratio/torso_head",
        "/plots/zmp_margin",
        "/plots/zmp_margin/plan",
        "/plots/q/left_arm/left_elbow_joint",
        "/plots/q/right_arm/right_shoulder_pitch_joint",
        "/plots/self_contact/penetration_mm",
    ):
        assert e in entities, e
    # the self-contact series is the one the replay's figures come from
    pen = result.series.self_penetration_m
    assert pen is not None and len(pen) == len(result.series.times) and np.all(pen >= 0)
    assert pen.max() == pytest.approx(result.metrics["self_penetration_max_m"], abs=1e-12)
    assert np.count_nonzero(pen > 1e-3) == result.metrics["self_contact_steps_over_1mm"]
    meshes = [e for e in entities if e.startswith("/world/robot/") and "/mesh" in e]
    assert len(meshes) > 10
    summary = store.summary()
    assert "timelines=['time']" in summary
    # the pelvis pose is sent as one column at 50 Hz over the 3 s replay
    line = next(ln for ln in summary.splitlines() if ln.startswith(f"/world/robot/{robot.pelvis} ") and "time" in ln)
    assert "rows=150" in line
    assert result.metrics["log_wall_time_s"] > 0


def test_joints_are_grouped_per_chain_so_legends_fit(recording):
    from bench.rrlog import chains

    _, _, robot = recording
    groups = chains(robot)
    assert set(groups) == {"torso_head", "left_arm", "right_arm"}
    assert sorted(j for js in groups.values() for j in js) == sorted(robot.upper_joint_names)
    assert all(j.startswith("left_") for j in groups["left_arm"]) and "left_elbow_joint" in groups["left_arm"]
    assert all(j.startswith("right_") for j in groups["right_arm"])
    assert max(len(js) for js in groups.values()) <= 7  # was one legend of every upper-body joint


@pytest.mark.skipif(RERUN is None, reason="no rerun command")
def test_rrd_verify(recording):
    path, _, _ = recording
    out = subprocess.run([RERUN, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr


def test_view_without_display_says_how(recording, monkeypatch, capsys):
    from bench.commands.replay import view

    path, _, _ = recording
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    view(path.parent)  # a run directory: every .rrd below it
    out = capsys.readouterr().out
    assert "rerun --serve-web" in out and str(path) in out


def test_view_rejects_what_is_not_a_recording(tmp_path):
    from bench.commands.replay import view
    from bench.errors import BadInput

    (tmp_path / "x.txt").write_text("hi")
    with pytest.raises(BadInput):
        view(tmp_path / "x.txt")
    with pytest.raises(BadInput):
        view(tmp_path)  # no .rrd inside
