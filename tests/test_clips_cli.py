"""`mimicbench clips list` / `clips info` (CONTRACT.md) on the real clips, the catalog, and the demo clips."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from bench.cli import main
from bench.clips import demo, find_clips
from bench.clips.catalog import load_catalog, sha256_file
from bench.paths import CATALOG_PATH

INFO_FIELDS = {
    "path", "format", "skeleton_convention", "frames", "fps", "duration_s", "joints", "joint_names", "units_to_m",
    "up_axis",
}  # fmt: skip
# PROVENANCE.md: file -> (frames, seconds, joints)
PROVENANCE = {
    "cmu_02_05_punch_strike.bvh": (1855, 15.46),
    "cmu_02_06_bend_scoop_lift_arm.bvh": (2236, 18.63),
    "cmu_02_07_swordplay.bvh": (2252, 18.77),
    "cmu_02_10_wash_self.bvh": (2646, 22.05),
    "cmu_05_02_dance_expressive_arms_pirouette.bvh": (1124, 9.37),
    "cmu_05_04_dance_arabesque_folding_arms.bvh": (1200, 10.00),
    "cmu_05_06_dance_pirouettes_jete_fast.bvh": (886, 7.38),
    "cmu_05_12_dance_arms_high_slow.bvh": (1355, 11.29),
    "cmu_09_12_walk_fwd_back_sideways.bvh": (1919, 15.99),
    "cmu_03_03_walk_uneven_terrain.bvh": (4564, 38.03),
    "cmu_01_01_playground_forward_jumps.bvh": (2752, 22.93),
    "bandai2_wave_right_hand_normal_001.bvh": (187, 6.23),
    "asfamc/02_05.amc": (1854, 15.45),
    "asfamc/02_07.amc": (2251, 18.76),
    "asfamc/135_06.amc": (3261, 27.18),
}


def run_json(capsys: pytest.CaptureFixture[str], *args: str) -> dict:
    code = main([*args, "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert out.count("\n") == 1
    return json.loads(out)


@pytest.mark.parametrize("name", sorted(PROVENANCE))
def test_info_json_matches_provenance(name: str, clips_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = clips_dir / name
    if not path.exists():
        pytest.skip(f"{name} is not here")
    info = run_json(capsys, "clips", "info", str(path))
    assert set(info) == INFO_FIELDS
    frames, seconds = PROVENANCE[name]
    assert info["frames"] == frames
    assert info["duration_s"] == pytest.approx(seconds, abs=0.006)
    bandai = name.startswith("bandai")
    assert info["fps"] == (30 if bandai else 120)
    assert info["format"] == ("asf/amc" if name.endswith(".amc") else "bvh")
    assert info["joints"] == len(info["joint_names"]) == (22 if bandai else 31)
    assert info["skeleton_convention"] == ("bandai" if bandai else "cmu_asf" if name.endswith(".amc") else "cmu_mb")
    assert info["units_to_m"] == pytest.approx(0.01 if bandai else 0.0254 / 0.45)
    assert info["up_axis"] == "Y"


def test_catalog_covers_the_shared_clips(clips_dir: Path) -> None:
    catalog = {e.file: e for e in load_catalog()}
    files = sorted(p for p in clips_dir.rglob("*") if p.suffix in (".bvh", ".amc", ".asf"))
    assert len(files) >= len(PROVENANCE)  # every clip the provenance lists, at least
    for path in files:
        entry = catalog[path.name]
        assert entry.sha256 == sha256_file(path)
        assert entry.bytes == path.stat().st_size
        assert entry.licence and entry.citation and entry.description and entry.database
        rel = str(path.relative_to(clips_dir))
        if path.suffix != ".asf":
            assert entry.frames == PROVENANCE[rel][0]
            assert entry.fps == (30 if rel.startswith("bandai") else 120)
    raw = tomllib.loads(CATALOG_PATH.read_text())
    ids = [c["id"] for c in raw["clip"]]
    assert len(ids) == len(set(ids))


def test_list_marks_verified_modified_unknown(
    clips_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    listing = run_json(capsys, "clips", "list", "--clips", str(clips_dir))
    by_file = {Path(c["path"]).name: c for c in listing["clips"]}
    assert {"cmu_02_05_punch_strike.bvh", "02_05.amc", "135_06.amc"} <= set(by_file)
    assert all(c["status"] == "verified" for c in listing["clips"])
    assert by_file["02_05.amc"]["asf_status"] == "verified"
    assert listing["demo"] is False

    # a file with a catalogued name but other bytes, and a file nobody knows (written here, not copied)
    src = demo.demo_clips_dir() / "demo_slow_reach.bvh"
    (tmp_path / "cmu_02_05_punch_strike.bvh").write_bytes(src.read_bytes())
    (tmp_path / "my_take.bvh").write_bytes(src.read_bytes())
    listing = run_json(capsys, "clips", "list", "--clips", str(tmp_path))
    status = {Path(c["path"]).name: c["status"] for c in listing["clips"]}
    assert status == {"cmu_02_05_punch_strike.bvh": "modified", "my_take.bvh": "unknown"}
    assert listing["counts"] == {"verified": 0, "modified": 1, "unknown": 1, "demo": 0}


def test_list_uses_env_then_demo(
    clips_dir: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("MIMICBENCH_CLIPS", str(clips_dir))
    assert len(run_json(capsys, "clips", "list")["clips"]) == len(find_clips([clips_dir]))
    monkeypatch.delenv("MIMICBENCH_CLIPS")
    listing = run_json(capsys, "clips", "list")
    assert listing["demo"] is True
    assert [c["status"] for c in listing["clips"]] == ["demo"] * len(demo.DEMOS)
    code = main(["clips", "list"])
    assert code == 0 and "synthetic" in capsys.readouterr().out


def test_missing_clip_dir_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["clips", "list", "--clips", str(tmp_path / "nope")]) == 2
    assert capsys.readouterr().err.startswith(f"mimicbench: error: {tmp_path / 'nope'}: ")


def test_info_text(clips_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["clips", "info", str(clips_dir / "cmu_02_05_punch_strike.bvh")]) == 0
    out = capsys.readouterr().out
    assert "frames: 1855 (row 0 dropped" in out and "right_elbow=RightForeArm" in out


def test_info_amc_with_explicit_asf(asfamc_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    info = run_json(capsys, "clips", "info", str(asfamc_dir / "02_05.amc"), "--asf", str(asfamc_dir / "02.asf"))
    assert info["frames"] == 1854 and info["skeleton_convention"] == "cmu_asf"


def test_find_clips_pairs_amc_with_asf(asfamc_dir: Path, clips_dir: Path) -> None:
    found = find_clips([clips_dir])
    bvh = [*clips_dir.glob("*.bvh"), *asfamc_dir.glob("*.bvh")]
    assert sum(p.suffix == ".bvh" for p in found) == len(bvh) > 0
    subjects = {p.stem for p in asfamc_dir.glob("*.asf")}
    paired = sorted(p.name for p in asfamc_dir.glob("*.amc") if p.stem.split("_")[0] in subjects)
    assert sorted(p.name for p in found if p.suffix == ".amc") == paired != []
    assert np.all([p.exists() for p in found])
