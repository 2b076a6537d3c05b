"""`mimicbench retarget` per CONTRACT: the --json fields, the motion file, failures."""

from __future__ import annotations

import json

import numpy as np
import pytest

import bench.pipeline as pipeline
from bench.cli import main
from bench.motion import load_motion
from bench.rnea import torques
from bench.robots import load_robot
from methods import MethodResult

CLIP = "bandai2_wave_right_hand_normal_001.bvh"  # the shortest clip: 187 frames at 30 fps
FIELDS = {
    "clip", "robot", "method", "status", "error", "solve_time_s", "iterations", "clip_duration_s",
    "motion_duration_s", "time_stretch", "plan", "fidelity",
}  # fmt: skip


def run(capsys, *args):
    code = main(["retarget", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def test_json_fields_and_motion_file(clips_dir, tmp_path, capsys):
    out_file = tmp_path / "wave.npz"
    code, out, err = run(
        capsys, clips_dir / CLIP, "--robot", "g1", "--method", "kinematic", "--json", "--out", out_file
    )
    assert code == 0, err
    assert out.count("\n") == 1
    rec = json.loads(out)
    assert set(rec) == FIELDS
    assert {"max_torque_ratio", "max_velocity_ratio", "max_position_violation_rad", "within_limits"} <= set(rec["plan"])
    assert {"joint_rmse_rad", "keypoint_rmse_m", "mpjpe_g_mm", "mpjpe_l_mm", "mpjpe_pa_mm"} <= set(rec["fidelity"])
    p = rec["plan"]
    assert p["within_limits"] == (
        p["max_velocity_ratio"] <= 1.005 and p["max_torque_ratio"] <= 1.005 and p["max_position_violation_rad"] <= 1e-6
    )
    f = rec["fidelity"]
    assert f["mpjpe_pa_mm"] <= f["mpjpe_l_mm"] == pytest.approx(f["mpjpe_g_mm"])  # pelvis frame: l = g
    assert f["mpjpe_g_mm"] <= 1e3 * f["keypoint_rmse_m"] + 1e-9  # a mean is at most the RMS
    collision = {"min_self_distance_m", "self_collision_fraction", "min_self_distance_pair", "min_self_distance_time_s"}
    assert collision <= set(rec["plan"])
    assert rec["plan"]["min_self_distance_m"] > -1 and 0 <= rec["plan"]["self_collision_fraction"] <= 1
    assert rec["status"] == "ok" and rec["error"] == ""
    assert rec["clip"] == CLIP.removesuffix(".bvh") and rec["robot"] == "g1" and rec["method"] == "kinematic"
    assert rec["time_stretch"] == pytest.approx(1.0)
    assert rec["plan"]["max_position_violation_rad"] <= 1e-6

    motion, raw = load_motion(out_file)
    robot = load_robot("g1")
    for key in ("robot", "method", "clip", "times", "joint_names", "q", "qd", "qdd", "tau", "reference_q", "meta"):
        assert key in raw, key
    T, J = raw["q"].shape
    assert len(robot.upper_joint_names) == J and tuple(raw["joint_names"]) == tuple(robot.upper_joint_names)
    assert raw["tau"].shape == raw["reference_q"].shape == (T, J)
    assert np.allclose(raw["tau"], torques(robot.upper_model, raw["q"], raw["qd"], raw["qdd"]))
    assert not np.allclose(raw["reference_q"], raw["q"])  # q_c, not the solution
    meta = json.loads(str(raw["meta"]))
    assert meta["plan"] == rec["plan"] and "config" in meta
    assert np.allclose(motion.sample(raw["times"]).q, raw["q"])


def test_text_output(clips_dir, capsys):
    code, out, _ = run(capsys, clips_dir / CLIP, "--robot", "talos", "--method", "kinematic")
    assert code == 0 and "ok" in out and "max_torque_ratio" in out


def test_bad_input_exits_2(clips_dir, tmp_path, capsys):
    code, _, err = run(capsys, tmp_path / "missing.bvh", "--robot", "g1", "--method", "kinematic")
    assert code == 2 and err.startswith("mimicbench: error:") and err.count("\n") == 1
    code, _, err = run(capsys, clips_dir / CLIP, "--robot", "g1", "--method", "kinematic", "--set", "nope=1")
    assert code == 2 and "nope" in err
    code, _, err = run(capsys, clips_dir / CLIP, "--robot", "nobot", "--method", "kinematic")
    assert code == 2


def test_set_overrides_reach_the_method(clips_dir, capsys):
    _, out_a, _ = run(capsys, clips_dir / CLIP, "--robot", "g1", "--method", "kinematic", "--json")
    _, out_b, _ = run(capsys, clips_dir / CLIP, "--robot", "g1", "--method", "kinematic", "--json", "--set", "sigma=0")
    a, b = json.loads(out_a), json.loads(out_b)
    assert b["fidelity"]["joint_rmse_rad"] < a["fidelity"]["joint_rmse_rad"]  # sigma 0: joints only


class Exploding:
    name = "exploding"
    description = "raises"
    tags = ()

    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Config:
        pass

    def retarget(self, problem, config):
        raise RuntimeError("solver blew up\nwith a second line")


class WrongJoints(Exploding):
    name = "wrong"

    def retarget(self, problem, config):
        motion = pipeline.methods.get("kinematic").retarget(problem, pipeline.methods.get("kinematic").Config())
        bad = motion.motion.__class__(**{**motion.motion.__dict__, "joint_names": ("a",) * problem.n_joints})
        return MethodResult("ok", bad, 1, 0.0)


@pytest.mark.parametrize("method", [Exploding(), WrongJoints()])
def test_a_failing_method_is_a_failed_run_not_a_crash(clips_dir, monkeypatch, capsys, method):
    monkeypatch.setattr(pipeline.methods, "get", lambda name: method)
    code, out, err = run(capsys, clips_dir / CLIP, "--robot", "g1", "--method", method.name, "--json")
    assert code == 0, err
    rec = json.loads(out)
    assert rec["status"] == "failed" and rec["error"] and "\n" not in rec["error"]
    assert rec["plan"]["max_torque_ratio"] is None  # NaN -> null
    assert rec["plan"]["within_limits"] is None
