"""`mimicbench check FILE`: refuses pickles that run code; prints the plan block for any format."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import gmr_dir

from bench.cli import main

GMR_DIR = gmr_dir()


class _Evil:
    def __init__(self, command: str):
        self.command = command

    def __reduce__(self):
        return (os.system, (self.command,))


class _EvalInside:
    def __reduce__(self):
        return (eval, ("__import__('os').system('touch NEVER')",))


def _evil_pickle(tmp_path: Path, marker: Path) -> Path:
    path = tmp_path / "evil.pkl"
    # the payload sits inside an otherwise plausible GMR dict
    payload = {"fps": 30.0, "dof_pos": np.zeros((5, 29)), "root_pos": _Evil(f"touch {marker}")}
    path.write_bytes(pickle.dumps(payload))
    return path


def test_malicious_pickle_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    marker = tmp_path / "MARKER"
    path = _evil_pickle(tmp_path, marker)
    for argv in (["check", str(path), "--robot", "g1"], ["check", str(path), "--json"]):
        code = main(argv)
        err = capsys.readouterr().err
        assert code == 2
        assert err.startswith(f"mimicbench: error: refusing to load {path}: pickle wants {os.system.__module__}.system")
        assert err.count("\n") == 1 and "Traceback" not in err
    assert not marker.exists()


def test_malicious_pickle_refused_by_the_installed_command(tmp_path: Path) -> None:
    marker = tmp_path / "MARKER"
    path = _evil_pickle(tmp_path, marker)
    evil2 = tmp_path / "evil2.bin"  # no extension: detected as a pickle by its first byte
    evil2.write_bytes(pickle.dumps({"fps": 30.0, "x": [_EvalInside()]}, protocol=2))
    script = Path(sys.executable).with_name("mimicbench")
    command = [str(script)] if script.is_file() else [sys.executable, "-m", "bench.cli"]
    for file in (path, evil2):
        proc = subprocess.run(
            [*command, "check", str(file), "--robot", "g1", "--format", "auto"],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.startswith("mimicbench: error: refusing to load"), proc.stderr
        assert proc.stdout == ""
    assert "builtin__.eval" in proc.stderr  # protocol 2 names Python 2's module
    assert not marker.exists() and not (tmp_path / "NEVER").exists()


@pytest.fixture(scope="module")
def plancheck():
    from bench import plancheck

    return plancheck


@pytest.mark.parametrize("stem", ["cmu_02_05_punch_strike", "bandai2_wave_right_hand_normal_001"])
def test_check_gmr_file_json(stem: str, plancheck, capsys: pytest.CaptureFixture[str]) -> None:
    path = GMR_DIR / f"{stem}.pkl"
    if not path.is_file():
        pytest.skip(f"no GMR output at {path}")
    assert main(["check", str(path), "--robot", "g1", "--json"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    obj = json.loads(out)
    assert obj["robot"] == "g1" and obj["format"] == "gmr"
    assert len(obj["imported_joints"]) == 17 and obj["ignored_joints"][0] == "root"
    assert "not-a-knot" in obj["interpolation"]
    for key in ("max_torque_ratio", "max_velocity_ratio", "max_position_violation_rad"):
        assert np.isfinite(obj["plan"][key]) and obj["plan"][key] >= 0


def test_check_round_trip_formats_give_the_same_plan(tmp_path: Path, plancheck) -> None:
    """The same known motion in CSV, mjlab npz, GMR pickle and our npz: the same plan figures."""
    from test_importers import write_all

    from bench.commands.check import check_file
    from bench.robots import load_robot

    files = write_all(tmp_path, load_robot("g1"))
    plans = {fmt: check_file(p, "g1", fps=50.0 if fmt == "csv" else None)["plan"] for fmt, p in files.items()}
    first = plans["npz"]
    assert first["max_torque_ratio"] > 0 and first["max_velocity_ratio"] > 0
    for fmt, plan in plans.items():
        for key in ("max_torque_ratio", "max_velocity_ratio", "max_position_violation_rad"):
            assert plan[key] == pytest.approx(first[key], rel=1e-7, abs=1e-9), (fmt, key)


def test_check_text_output(plancheck, capsys: pytest.CaptureFixture[str]) -> None:
    path = GMR_DIR / "bandai2_wave_right_hand_normal_001.pkl"
    if not path.is_file():
        pytest.skip(f"no GMR output at {path}")
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "robot: g1" in out and "max_torque_ratio" in out and "ignored (13): root, left_hip_pitch_joint" in out
