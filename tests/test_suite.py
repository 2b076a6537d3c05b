"""Suite files: parsing, errors with file:line, CLI overrides, clip resolution."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.errors import BadInput
from bench.robots import robot_names
from bench.suite import load_suite, resolve_clips, suite_names, with_overrides


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_shipped_suites():
    assert {"default", "smoke", "balanced"} <= set(suite_names())
    default = load_suite("default")
    assert default.robots == tuple(robot_names())  # every robot of the robots folder
    assert {"talos", "g1"} <= set(default.robots)
    assert [m.label for m in default.methods] == ["kinematic", "alm", "alm_sc", "sequential", "toppra"]
    assert default.methods[2].method == "alm" and dict(default.methods[2].overrides) == {"self_collision": True}
    assert default.replay["controllers"] == ["held", "wbc"]  # each plan under both (one row each)
    assert default.clips == () and default.external == ()
    assert load_suite("smoke").robots == ("g1",)
    balanced = load_suite("balanced")
    assert balanced.replay["balance"] == "cart-table"
    assert balanced.robots == default.robots
    assert [m.label for m in balanced.methods] == ["kinematic", "alm", "sequential"]


def test_methods_overrides_external_and_replay(tmp_path):
    (tmp_path / "peers").mkdir()
    path = _write(
        tmp_path,
        """
clips = ["cmu_02_05"]
robots = ["g1"]
timeout_s = 30
[methods.kinematic]
[methods.alm]
knot_spacing = 0.1
[methods.alm_fine]
method = "alm"
knot_spacing = 0.05
[replay]
hold_s = 0.5
rrd = false
[[external]]
label = "gmr"
folder = "peers"
robots = ["g1"]
""",
    )
    s = load_suite(path)
    assert [(m.label, m.method, m.overrides) for m in s.methods] == [
        ("kinematic", "kinematic", ()),
        ("alm", "alm", (("knot_spacing", 0.1),)),
        ("alm_fine", "alm", (("knot_spacing", 0.05),)),
    ]
    assert s.external[0].folder == tmp_path / "peers" and s.external[0].robots == ("g1",)
    assert s.replay == {"hold_s": 0.5, "rrd": False} and s.timeout_s == 30
    assert s.labels == ("kinematic", "alm", "alm_fine", "gmr")
    o = with_overrides(s, robots="talos, g1", methods="alm_fine,sequential,gmr")
    assert o.robots == ("talos", "g1")
    assert [(m.label, m.method, m.overrides) for m in o.methods] == [
        ("alm_fine", "alm", (("knot_spacing", 0.05),)),
        ("sequential", "sequential", ()),
    ]
    assert [e.label for e in o.external] == ["gmr"]
    assert with_overrides(s, methods="kinematic").external == ()


@pytest.mark.parametrize(
    "text, message, line",
    [
        ('clips = []\nrobots = ["g1" "talos"]\n', "not valid TOML", 2),
        ('clips = []\nrobot = ["g1"]\n[methods.alm]\n', "unknown suite key 'robot'", 2),
        ('methods = ["alm"]\ntimeout_s = -1\n', "timeout_s must be a positive", 2),
        ("robots = []\nmethods = ['alm']\n", "robots is empty", 1),
        ('robots = ["g1"]\n', "names no methods", None),
        ('methods = ["alm"]\n[[external]]\nlabel = "alm"\nfolder = "."\n', "label 'alm' is used twice", 1),
        ('methods = ["alm"]\n[[external]]\nlabel = "x"\nfolder = "."\nformat = "bvh"\n', "external format", 5),
    ],
)
def test_bad_suites_say_where(tmp_path, text, message, line):
    path = _write(tmp_path, text)
    with pytest.raises(BadInput, match=message) as info:
        load_suite(path)
    assert info.value.file == str(path.resolve()) or info.value.file == str(path)
    assert info.value.line == line


def test_unknown_suite_name():
    with pytest.raises(BadInput, match="unknown suite 'nope'.*default"):
        load_suite("nope")
    with pytest.raises(BadInput, match="no such suite file"):
        load_suite("missing/suite.toml")


def _clip_tree(tmp_path: Path) -> Path:
    root = tmp_path / "clips"
    (root / "asfamc").mkdir(parents=True)
    for name in ("cmu_02_05_punch.bvh", "cmu_02_06_bend.bvh", "walk.bvh"):
        (root / name).write_text("HIERARCHY\n")
    (root / "asfamc" / "02.asf").write_text(":version 1.10\n")
    (root / "asfamc" / "02_05.amc").write_text(":FULLY-SPECIFIED\n")
    return root


def test_clip_resolution(tmp_path):
    root = _clip_tree(tmp_path)
    names = lambda paths: [p.name for p in paths]  # noqa: E731
    everything = load_suite(_write(tmp_path, 'methods = ["kinematic"]\n'))
    assert names(resolve_clips(everything, [root])) == ["cmu_02_05_punch.bvh", "cmu_02_06_bend.bvh", "walk.bvh"]
    deep = load_suite(_write(tmp_path, 'subfolders = true\nmethods = ["kinematic"]\n'))
    assert "02_05.amc" in names(resolve_clips(deep, [root]))
    ids = load_suite(_write(tmp_path, 'clips = ["cmu_02_05", "walk"]\nmethods = ["kinematic"]\n'))
    assert names(resolve_clips(ids, [root])) == ["cmu_02_05_punch.bvh", "walk.bvh"]
    with pytest.raises(BadInput, match="clip 'cmu_09' is not on the clip search path"):
        resolve_clips(load_suite(_write(tmp_path, 'clips = ["cmu_09"]\nmethods = ["kinematic"]\n')), [root])
    globbed = load_suite(_write(tmp_path, 'clips = ["clips/cmu_*.bvh", "clips/walk.bvh"]\nmethods = ["alm"]\n'))
    assert names(resolve_clips(globbed, [])) == ["cmu_02_05_punch.bvh", "cmu_02_06_bend.bvh", "walk.bvh"]
    with pytest.raises(BadInput, match="matches no"):
        resolve_clips(load_suite(_write(tmp_path, 'clips = ["clips/*.xyz"]\nmethods = ["alm"]\n')), [])
    # --clips replaces the suite's folders and globs; its ids are looked up there
    other = tmp_path / "other"
    other.mkdir()
    (other / "cmu_02_05_again.bvh").write_text("HIERARCHY\n")
    assert names(resolve_clips(with_overrides(globbed, clips=[other]), [other])) == ["cmu_02_05_again.bvh"]
    with pytest.raises(BadInput, match="clip 'walk' is not on"):
        resolve_clips(with_overrides(ids, clips=[other]), [other])


def test_real_clip_folder_gives_the_twelve_public_clips(clips_dir):
    clips = resolve_clips(load_suite("default"), [clips_dir])
    assert len(clips) == 12 and all(p.suffix == ".bvh" for p in clips)
