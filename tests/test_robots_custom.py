"""A new robot is one TOML file and nothing else: a tiny URDF humanoid written to a temp folder.

It exercises what Talos and G1 do not: a COLLADA (.dae) mesh (converted with trimesh), a missing
mesh (dropped), a mimic joint (its MuJoCo equality deleted) and a joint locked at a nonzero angle
(the MuJoCo body rotated as Pinocchio's reduced model freezes it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from bench.errors import BadInput
from bench.robots import load_robot, robot_names
from bench.robots.agreement import body_agreement, inverse_dynamics_diff
from bench.robots.standing import stand


def _inertial(mass: float, xyz: str = "0 0 0", i: str = "0.01 0.01 0.01") -> str:
    ixx, iyy, izz = i.split()
    ixy = 0.1 * min(map(float, (ixx, iyy, izz)))  # off-diagonal and rotated: MuJoCo re-diagonalises
    return (
        f'<inertial><origin xyz="{xyz}" rpy="0.1 0.2 0.3"/><mass value="{mass}"/>'
        f'<inertia ixx="{ixx}" ixy="{ixy}" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial>'
    )


def _joint(name: str, parent: str, child: str, xyz: str, axis: str = "0 1 0", extra: str = "") -> str:
    return (
        f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}" rpy="0 0 0"/><axis xyz="{axis}"/>'
        f'<limit lower="-1.5" upper="1.5" effort="150" velocity="5"/>{extra}</joint>'
    )


def _leg(side: str, y: float) -> str:
    box = '<collision><origin xyz="0.02 0 -0.03"/><geometry><box size="0.22 0.12 0.02"/></geometry></collision>'
    return (
        f'<link name="{side}_thigh">{_inertial(2.0, "0 0 -0.2")}</link>'
        f'<link name="{side}_shank">{_inertial(1.5, "0 0 -0.2")}</link>'
        f'<link name="{side}_foot">{_inertial(0.6, "0.02 0 -0.03")}{box}</link>'
        + _joint(f"{side}_hip", "pelvis", f"{side}_thigh", f"0 {y} -0.05")
        + _joint(f"{side}_knee", f"{side}_thigh", f"{side}_shank", "0 0 -0.4")
        + _joint(f"{side}_ankle", f"{side}_shank", f"{side}_foot", "0 0 -0.4")
    )


def _arm(side: str, y: float) -> str:
    missing = '<collision><geometry><mesh filename="meshes/not_there.stl"/></geometry></collision>'
    return (
        f'<link name="{side}_arm">{_inertial(1.0, "0 0 -0.15")}{missing}</link>'
        f'<link name="{side}_hand">{_inertial(0.3)}</link>'
        f'<link name="{side}_finger">{_inertial(0.05, "0.02 0.01 -0.01", "1e-4 1e-4 1e-4")}</link>'
        f'<link name="{side}_finger2">{_inertial(0.05, "0.02 0.01 -0.01", "1e-4 1e-4 1e-4")}</link>'
        + _joint(f"{side}_shoulder", "chest", f"{side}_arm", f"0 {y} 0.2", "0 1 0")
        + f'<joint name="{side}_wrist_fix" type="fixed"><parent link="{side}_arm"/><child link="{side}_hand"/>'
        '<origin xyz="0 0 -0.3"/></joint>'
        + _joint(f"{side}_finger_joint", f"{side}_hand", f"{side}_finger", "0.03 0 -0.02", "1 0 0")
        + _joint(
            f"{side}_finger2_joint",
            f"{side}_hand",
            f"{side}_finger2",
            "-0.03 0 -0.02",
            "1 0 0",
            f'<mimic joint="{side}_finger_joint" multiplier="-1" offset="0"/>',
        )
    )


URDF = (
    '<robot name="tiny">'
    f'<link name="pelvis">{_inertial(5.0, "0 0 0.02", "0.05 0.04 0.05")}'
    '<collision><geometry><box size="0.2 0.3 0.1"/></geometry></collision></link>'
    f'<link name="chest">{_inertial(6.0, "0 0 0.15", "0.1 0.1 0.05")}'
    '<visual><geometry><mesh filename="meshes/chest.dae"/></geometry></visual></link>'
    '<link name="head"/>'
    + _joint("waist", "pelvis", "chest", "0 0 0.05", "0 0 1")
    + '<joint name="neck" type="fixed"><parent link="chest"/><child link="head"/><origin xyz="0 0 0.4"/></joint>'
    + _leg("left", 0.1)
    + _leg("right", -0.1)
    + _arm("left", 0.2)
    + _arm("right", -0.2)
    + "</robot>"
)

TOML = """
name = "tiny"
description = "a test robot"

[model]
urdf = "tiny.urdf"
pelvis = "pelvis"

[joints]
lock = ["*_finger*_joint"]
locked_q = { left_finger_joint = 0.4, right_finger_joint = -0.3 }
upper_body = ["waist", "left_shoulder", "right_shoulder"]

[standing.joints]
left_hip = -0.2
left_knee = 0.4
left_ankle = -0.2
right_hip = -0.2
right_knee = 0.4
right_ankle = -0.2

[rest]
left_shoulder = 0.1

[keypoints]
head = "head"
right_hand = "right_hand"
left_hand = "left_hand"

[[soles]]
name = "left"
body = "left_foot"
corners = [[0.13, 0.06, -0.04], [-0.09, 0.06, -0.04], [-0.09, -0.06, -0.04], [0.13, -0.06, -0.04]]

[[soles]]
name = "right"
body = "right_foot"
corners = [[0.13, 0.06, -0.04], [-0.09, 0.06, -0.04], [-0.09, -0.06, -0.04], [0.13, -0.06, -0.04]]

# --- retargeting: owned by bench/reference.py (see robots/README.md) ---
[retarget]
"""


@pytest.fixture
def tiny_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    (tmp_path / "meshes").mkdir()
    trimesh.creation.box(extents=(0.2, 0.3, 0.4)).export(str(tmp_path / "meshes" / "chest.dae"))
    (tmp_path / "tiny.urdf").write_text(URDF)
    (tmp_path / "tiny.toml").write_text(TOML)
    monkeypatch.setenv("MIMICBENCH_ROBOTS", str(tmp_path))
    monkeypatch.setenv("MIMICBENCH_CACHE", str(tmp_path / "cache"))
    return tmp_path


def test_one_toml_makes_a_robot(tiny_dir: Path) -> None:
    assert robot_names() == ["tiny"]
    robot = load_robot("tiny")
    assert robot.upper_joint_names == ("waist", "left_shoulder", "right_shoulder")
    np.testing.assert_allclose(robot.upper_rest_q, [0.0, 0.1, 0.0])
    assert len(robot.locked_joint_names) == 4 and robot.spec.retarget == {}
    m = robot.mj_model()
    assert m.neq == 0  # the mimic equalities are gone with the joints
    assert m.nq == robot.full_model.nq == 7 + 9
    assert robot.mj.dropped_meshes == ("meshes/not_there.stl",)
    assert m.nmesh == 1 and m.mesh_vertnum[0] >= 8  # the COLLADA chest, converted
    assert list((tiny_dir / "cache" / "meshes").glob("chest-*.stl"))


def test_suites_that_name_no_robot_run_the_new_one(tiny_dir: Path) -> None:
    from bench.suite import load_suite

    assert load_suite("default").robots == load_suite("balanced").robots == ("tiny",)
    suite = tiny_dir / "suites" / "s.toml"  # not in the robots folder: every TOML there is a robot
    suite.parent.mkdir()
    suite.write_text('methods = ["kinematic"]\n')
    assert load_suite(suite).robots == ("tiny",)
    assert load_suite("smoke").robots == ("g1",)  # a suite that names its robots keeps them


def test_tiny_robot_agrees_and_stands(tiny_dir: Path) -> None:
    robot = load_robot("tiny")
    m = robot.mj_model()
    bodies = body_agreement(robot, m)
    # the fingers are frozen at 0.4 / -0.3 rad: a wrong MuJoCo lock would move their COM
    assert bodies.max_mass_diff_kg < 1e-9 and bodies.max_com_diff_m < 1e-9 and bodies.max_inertia_diff < 1e-9
    assert inverse_dynamics_diff(robot, m, n_states=5) < 1e-6
    result = stand(robot, duration_s=3.0)
    assert result.stood, result.reason
    assert result.zmp_margin_m > 0.0


def test_leg_gains_table(tiny_dir: Path) -> None:
    """`[gains.legs]` sets the leg joints' rule, the upper body keeps `[gains]`; MuJoCo gets both."""
    text = TOML.replace(
        "[[soles]]", "[gains]\nkd_per_effort = 0.5\n\n[gains.legs]\nkd_per_effort = 2.0\n\n[[soles]]", 1
    )
    (tiny_dir / "tiny.toml").write_text(text)
    robot = load_robot("tiny")
    effort = robot.effort
    for j in robot.leg_joint_names:
        assert robot.kd[j] == pytest.approx(2.0 * effort[j]) and robot.kp[j] == pytest.approx(10.0 * effort[j])
    for j in robot.upper_joint_names:
        assert robot.kd[j] == pytest.approx(0.5 * effort[j])
    m = robot.mj_model()
    knee = m.actuator("left_knee_vel")
    assert knee.gainprm[0] == pytest.approx(2.0 * effort["left_knee"])
    (tiny_dir / "tiny.toml").write_text(text.replace("kd_per_effort = 2.0", "kv = 2.0"))
    with pytest.raises(BadInput, match="gains.legs"):
        load_robot("tiny")
