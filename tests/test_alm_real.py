"""alm on a real clip, end to end: the motion file it writes, read back and re-checked at 1 kHz by
the independent plan check (`mimicbench check`), gives the figures the run reported, within the
limits the certification promises."""

from __future__ import annotations

import json

import pytest

from bench.cli import main
from bench.pipeline import retarget_clip, write_motion
from methods.alm import CERTIFY_Q_TOL, CERTIFY_TOL

CLIP = "bandai2_wave_right_hand_normal_001.bvh"  # 6 s at 30 fps, the shortest public clip


def test_alm_motion_file_rechecked_at_1khz(clips_dir, tmp_path, capsys):
    run = retarget_clip(clips_dir / CLIP, "g1", "alm")
    assert run.result.status == "ok", run.result.message
    cert = run.result.log["certification"]
    assert cert["checker"] == "bench.plancheck.check_plan" and cert["passed"]
    path = write_motion(tmp_path / "alm.npz", run)
    assert main(["check", str(path), "--json"]) == 0
    checked = json.loads(capsys.readouterr().out)
    assert checked["robot"] == "g1" and checked["format"] == "npz"
    plan = checked["plan"]
    for key in ("max_torque_ratio", "max_velocity_ratio", "max_position_violation_rad"):
        # the file keeps the exact spline: the re-check is the run's own check, to rounding
        assert plan[key] == pytest.approx(run.record["plan"][key], rel=1e-9, abs=1e-12), key
    assert plan["max_torque_ratio"] <= CERTIFY_TOL and plan["max_velocity_ratio"] <= CERTIFY_TOL
    assert plan["max_position_violation_rad"] <= CERTIFY_Q_TOL
    assert plan["max_torque_ratio"] > 0.1  # a real motion, not a standstill
