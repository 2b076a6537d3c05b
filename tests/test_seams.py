"""One way in: a new clip format is one reader module registered in bench.clips.formats, a new
importer one module registered in bench.importers; every user of clips (load_clip, find_clips,
`clips list` / `clips info`, suites, run keys) and of motion files (detection, load_motion_file,
suites' external entries, match_external) takes them with no other change."""

from __future__ import annotations

import json
from pathlib import Path

import fake_clipformat
import fake_importer
import numpy as np
import pytest

from bench import importers
from bench.cli import main
from bench.clips import demo, find_clips, formats, load_clip, sidecars
from bench.errors import BadInput
from bench.jobs import expand_jobs
from bench.robots import load_robot
from bench.suite import load_suite, resolve_clips


@pytest.fixture
def mocap(tmp_path: Path):
    formats.register(fake_clipformat)
    folder = tmp_path / "clips"
    folder.mkdir()
    clip = demo.write_demo_clip(demo.DEMOS[1], folder / "wave.mocap")
    (folder / "wave.rate").write_text("30\n")
    (folder / "lone.mocap").write_text(clip.read_text())  # no .rate beside it
    yield folder
    formats.unregister(fake_clipformat)


@pytest.fixture
def tsv():
    importers.register(fake_importer)
    yield
    importers.unregister(fake_importer)


def test_a_registered_clip_format_is_read_found_listed_and_keyed(mocap: Path, tmp_path: Path, capsys):
    clip = mocap / "wave.mocap"
    human = load_clip(clip)
    assert human.format == "test/mocap" and human.fps == 30.0  # the rate came from the sidecar
    assert human.duration_s == pytest.approx(2 * demo.DEMOS[1].duration_s, rel=0.01)  # 60 fps frames at 30
    assert find_clips([mocap]) == [clip]  # lone.mocap has no sidecar: not listed
    assert sidecars(clip) == (mocap / "wave.rate",)
    with pytest.raises(BadInput, match="no lone.rate beside"):
        load_clip(mocap / "lone.mocap")
    with pytest.raises(BadInput, match="frame rate, not a motion"):
        load_clip(mocap / "wave.rate")
    assert main(["clips", "list", "--clips", str(mocap), "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["clips"]
    assert row["format"] == "test/mocap" and row["rate"] == str(mocap / "wave.rate")
    assert main(["clips", "info", str(clip), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["format"] == "test/mocap"
    (tmp_path / "s.toml").write_text('clips = ["clips/*.mocap"]\nrobots = ["g1"]\nmethods = ["kinematic"]\n')
    suite = load_suite(tmp_path / "s.toml")
    assert resolve_clips(suite, []) == [(mocap / "lone.mocap").resolve(), clip.resolve()]  # a pattern takes any
    (job,), _ = expand_jobs(suite, [clip], tmp_path / "out", version="t")
    assert job.asf == str(mocap / "wave.rate")  # the runner hands the sidecar to load_clip
    (mocap / "wave.rate").write_text("25\n")
    (again,), _ = expand_jobs(suite, [clip], tmp_path / "out", version="t")
    assert again.run_key != job.run_key  # the sidecar's bytes are in the key


def test_a_registered_importer_is_detected_read_and_accepted_by_suites(tsv, mocap: Path, tmp_path: Path):
    robot = load_robot("g1")
    names = robot.upper_joint_names
    times = np.arange(40) / fake_importer.FPS
    q = 0.2 * np.sin(np.outer(times, 1.0 + np.arange(len(names)) / 10))
    path = tmp_path / "peers" / "wave.tsv"
    path.parent.mkdir()
    path.write_text("\n".join(["\t".join(names)] + ["\t".join(f"{v:.17g}" for v in row) for row in q]) + "\n")
    assert importers.detect_format(path) == "tsv"
    imported = importers.load_motion_file(path)  # the robot is the one whose joints the names fit
    assert imported.format == "tsv" and imported.robot == "g1" and imported.motion.joint_names == names
    np.testing.assert_allclose(imported.motion.sample(times).q, q, atol=1e-12)  # it interpolates the rows
    assert importers.match_external(path.parent, mocap / "wave.mocap") == path  # clip suffix of the new format
    (tmp_path / "s.toml").write_text(
        'robots = ["g1"]\nmethods = []\n[[external]]\nlabel = "peer"\nfolder = "peers"\nformat = "tsv"\n'
    )
    assert load_suite(tmp_path / "s.toml").external[0].format == "tsv"
    with pytest.raises(BadInput, match="formats: auto, npz, gmr, csv, mjlab, tsv"):
        importers.load_motion_file(path, format="bogus")


def test_registering_twice_is_refused(mocap, tsv):
    with pytest.raises(ValueError, match="already registered"):
        formats.register(fake_clipformat)
    with pytest.raises(ValueError, match="already registered"):
        importers.register(fake_importer)
