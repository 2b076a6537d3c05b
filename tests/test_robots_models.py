"""Robot specs and the Pinocchio models: every TOML in robots/ is tested, no per-robot code."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from bench.errors import BadInput
from bench.robots import load_robot, robot_names
from bench.robots.spec import load_spec

NAMES = robot_names()


def test_the_two_contract_robots_exist() -> None:
    assert {"talos", "g1"} <= set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_load_is_cached_and_upper_body_matches_spec(name: str) -> None:
    robot = load_robot(name)
    assert load_robot(name) is robot
    assert set(robot.upper_joint_names) == set(robot.spec.upper_body)
    assert tuple(robot.upper_model.names[1:]) == robot.upper_joint_names
    assert robot.upper_model.nq == robot.upper_model.nv == len(robot.upper_joint_names)
    assert robot.full_model.nq == 7 + len(robot.joint_names)
    assert robot.full_model.names[1] == "root_joint"
    assert not set(robot.locked_joint_names) & set(robot.full_model.names)
    assert robot.limits.q_min.shape == (len(robot.upper_joint_names),)
    assert set(robot.kp) == set(robot.kd) == set(robot.joint_names)


@pytest.mark.parametrize("name", NAMES)
def test_postures_within_limits(name: str) -> None:
    robot = load_robot(name)
    lim = robot.limits
    assert np.all(robot.upper_rest_q >= lim.q_min) and np.all(robot.upper_rest_q <= lim.q_max)
    q = robot.standing_q[7:]
    assert np.all(q >= robot.full_limits.q_min) and np.all(q <= robot.full_limits.q_max)
    idx = [robot.joint_names.index(j) for j in robot.upper_joint_names]
    np.testing.assert_array_equal(q[idx], robot.upper_rest_q)


@pytest.mark.parametrize("name", NAMES)
def test_standing_feet_flat_on_the_floor(name: str) -> None:
    robot = load_robot(name)
    z = robot.sole_points_world(robot.standing_q)[:, 2]
    assert z.min() == pytest.approx(0.0, abs=1e-12)
    assert z.max() < 1e-3  # flat: every corner within 1 mm of the floor
    np.testing.assert_array_equal(robot.standing_q[3:7], [0, 0, 0, 1])  # pelvis upright


@pytest.mark.parametrize("name", NAMES)
def test_upper_model_is_the_full_model_seen_from_the_pelvis(name: str) -> None:
    """Keypoints and gravity torques agree between the fixed-base and the free-flyer model."""
    robot = load_robot(name)
    full, up = robot.full_model, robot.upper_model
    df, du = full.createData(), up.createData()
    q = robot.standing_q.copy()
    rng = np.random.default_rng(0)
    qu = robot.limits.q_min + rng.uniform(size=len(robot.upper_joint_names)) * (robot.limits.q_max - robot.limits.q_min)
    for j, v in zip(robot.upper_joint_names, qu, strict=True):
        q[full.joints[full.getJointId(j)].idx_q] = v
    pin.framesForwardKinematics(full, df, q)
    pin.framesForwardKinematics(up, du, qu)
    pelvis = df.oMf[full.getFrameId(robot.pelvis)]
    for frame in robot.keypoint_frames.values():
        rel = pelvis.actInv(df.oMf[full.getFrameId(frame)])
        np.testing.assert_allclose(du.oMf[up.getFrameId(frame)].homogeneous, rel.homogeneous, atol=1e-12)
    tau_full = pin.rnea(full, df, q, np.zeros(full.nv), np.zeros(full.nv))
    tau_up = pin.rnea(up, du, qu, np.zeros(up.nv), np.zeros(up.nv))
    idx = [full.joints[full.getJointId(j)].idx_v for j in robot.upper_joint_names]
    np.testing.assert_allclose(tau_up, tau_full[idx], atol=1e-9)
    assert np.abs(tau_up).max() > 0.1  # gravity loads the arms: the comparison is not 0 == 0


def test_talos_locks_grippers_and_reads_urdf_limits() -> None:
    robot = load_robot("talos")
    assert len(robot.locked_joint_names) == 14
    assert all(j.startswith("gripper_") for j in robot.locked_joint_names)
    assert len(robot.upper_joint_names) == 18 and len(robot.joint_names) == 30
    i = robot.upper_joint_names.index("arm_left_4_joint")
    assert robot.limits.tau_max[i] == 70.0 and robot.limits.qd_max[i] == 4.58
    assert robot.limits.q_min[i] == pytest.approx(-2.23402144255)
    assert robot.kp["leg_left_4_joint"] == pytest.approx(10 * 300)
    assert robot.joint_damping["arm_left_1_joint"] == 1.0 and robot.joint_friction["arm_left_1_joint"] == 1.0
    # SRDF half_sitting: the root height there is 1.01927 m (ours puts the lowest sole corner at 0)
    assert robot.standing_q[2] == pytest.approx(1.01927, abs=2e-3)
    assert robot.mass_kg == pytest.approx(93.3, abs=0.1)


def test_g1_upper_body_has_17_joints() -> None:
    robot = load_robot("g1")
    assert len(robot.upper_joint_names) == 17 and len(robot.joint_names) == 29
    assert robot.locked_joint_names == ()


def _write_variant(tmp_path: Path, old: str, new: str) -> Path:
    src = load_spec(load_robot("g1").spec.path)
    text = src.path.read_text()
    assert old in text
    path = tmp_path / "g1.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def test_bad_toml_names_file_and_line(tmp_path: Path) -> None:
    path = _write_variant(tmp_path, '"waist_yaw_joint", "waist_roll_joint"', '"waist_yaw_joint", "no_such_joint"')
    with pytest.raises(BadInput, match="no_such_joint") as err:
        load_robot(path)
    assert err.value.file == str(path)
    path = _write_variant(tmp_path, "[gains]", "[gains\n")
    with pytest.raises(BadInput, match="invalid TOML") as err:
        load_spec(path)
    assert err.value.line is not None


def test_misspelt_key_is_bad_input(tmp_path: Path) -> None:
    path = _write_variant(tmp_path, "keep_joint_damping = false", "keep_joint_dampin = false")
    with pytest.raises(BadInput, match="mujoco.keep_joint_dampin: unknown key") as err:
        load_spec(path)
    assert err.value.line is not None and "keep_joint_dampin" in path.read_text().splitlines()[err.value.line - 1]


def test_posture_outside_limits_is_bad_input(tmp_path: Path) -> None:
    path = _write_variant(tmp_path, "left_knee_joint = 0.669", "left_knee_joint = 3.5")
    with pytest.raises(BadInput, match="left_knee_joint.*outside its limits"):
        load_robot(path)


def test_pickled_by_reference() -> None:
    import pickle

    robot = load_robot("g1")
    assert pickle.loads(pickle.dumps(robot)) is robot


def test_unknown_robot_is_bad_input() -> None:
    with pytest.raises(BadInput, match="unknown robot"):
        load_robot("nobody")


def test_limit_override_applies(tmp_path: Path) -> None:
    path = _write_variant(tmp_path, "[limits]", "[limits]\nleft_elbow_joint = { tau_max = 12.5, q_max = 2.0 }")
    robot = load_robot(path)
    i = robot.upper_joint_names.index("left_elbow_joint")
    assert robot.limits.tau_max[i] == 12.5 and robot.limits.q_max[i] == 2.0
    assert robot.kp["left_elbow_joint"] == pytest.approx(125.0)  # gains follow the effort override
    m = robot.upper_model  # the models carry the overrides too
    jm = m.joints[m.getJointId("left_elbow_joint")]
    assert m.effortLimit[jm.idx_v] == 12.5 and m.upperPositionLimit[jm.idx_q] == 2.0
    assert robot.mj_model().actuator("left_elbow_joint_ff").forcerange[1] == 12.5


@pytest.mark.parametrize("name", NAMES)
def test_retarget_table_is_last_and_raw(name: str) -> None:
    robot = load_robot(name)
    text = robot.spec.path.read_text()
    marker = "# --- retargeting: owned by bench/reference.py (see robots/README.md) ---"
    assert text.count(marker) == 1
    before, after = text.split(marker)
    assert "[retarget]" not in before and after.lstrip().startswith("[retarget]")
    assert isinstance(robot.spec.retarget, dict)


def test_robots_list_json(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from bench.cli import main

    assert main(["robots", "list", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["robots"]
    assert [r["name"] for r in rows] == NAMES
    assert all(r["upper_body_joints"] == list(load_robot(r["name"]).upper_joint_names) for r in rows)
