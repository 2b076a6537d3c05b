"""Skeleton convention detection: the built-in tables, user TOML files, unknown skeletons."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.clips import conventions
from bench.errors import BadInput

CMU_MB = [
    "Hips",
    "LHipJoint",
    "LeftUpLeg",
    "LeftLeg",
    "LeftFoot",
    "LeftToeBase",
    "RHipJoint",
    "RightUpLeg",
    "RightLeg",
    "RightFoot",
    "RightToeBase",
    "LowerBack",
    "Spine",
    "Spine1",
    "Neck",
    "Neck1",
    "Head",
    "LeftShoulder",
    "LeftArm",
    "LeftForeArm",
    "LeftHand",
    "LeftFingerBase",
    "LeftHandIndex1",
    "LThumb",
    "RightShoulder",
    "RightArm",
    "RightForeArm",
    "RightHand",
    "RightFingerBase",
    "RightHandIndex1",
    "RThumb",
]
CMU_MAX = [
    "Hips",
    "LHipJoint",
    "LeftHip",
    "LeftKnee",
    "LeftAnkle",
    "LeftToe",
    "RHipJoint",
    "RightHip",
    "RightKnee",
    "RightAnkle",
    "RightToe",
    "LowerBack",
    "Spine",
    "Spine1",
    "Neck",
    "Neck1",
    "Head",
    "LeftCollar",
    "LeftShoulder",
    "LeftElbow",
    "LeftWrist",
    "RightCollar",
    "RightShoulder",
    "RightElbow",
    "RightWrist",
]
ASF = [
    "root",
    "lhipjoint",
    "rhipjoint",
    "lowerback",
    "lfemur",
    "rfemur",
    "upperback",
    "ltibia",
    "rtibia",
    "thorax",
    "lfoot",
    "rfoot",
    "lowerneck",
    "lclavicle",
    "rclavicle",
    "ltoes",
    "rtoes",
    "upperneck",
    "lhumerus",
    "rhumerus",
    "head",
    "lradius",
    "rradius",
    "lwrist",
    "rwrist",
    "lhand",
    "lthumb",
    "rhand",
    "rthumb",
    "lfingers",
    "rfingers",
]
BANDAI = [
    "joint_Root",
    "Hips",
    "Spine",
    "Chest",
    "Neck",
    "Head",
    "Shoulder_L",
    "UpperArm_L",
    "LowerArm_L",
    "Hand_L",
    "Shoulder_R",
    "UpperArm_R",
    "LowerArm_R",
    "Hand_R",
    "UpperLeg_L",
    "LowerLeg_L",
    "Foot_L",
    "Toes_L",
    "UpperLeg_R",
    "LowerLeg_R",
    "Foot_R",
    "Toes_R",
]
LAFAN1 = [
    "Hips",
    "LeftUpLeg",
    "LeftLeg",
    "LeftFoot",
    "LeftToe",
    "RightUpLeg",
    "RightLeg",
    "RightFoot",
    "RightToe",
    "Spine",
    "Spine1",
    "Spine2",
    "Neck",
    "Head",
    "LeftShoulder",
    "LeftArm",
    "LeftForeArm",
    "LeftHand",
    "RightShoulder",
    "RightArm",
    "RightForeArm",
    "RightHand",
]
MIXAMO = [
    "mixamorig:" + n
    for n in [
        "Hips",
        "Spine",
        "Spine1",
        "Spine2",
        "Neck",
        "Head",
        "HeadTop_End",
        "LeftShoulder",
        "LeftArm",
        "LeftForeArm",
        "LeftHand",
        "LeftHandIndex1",
        "RightShoulder",
        "RightArm",
        "RightForeArm",
        "RightHand",
        "LeftUpLeg",
        "LeftLeg",
        "LeftFoot",
        "LeftToeBase",
        "LeftToe_End",
        "RightUpLeg",
        "RightLeg",
        "RightFoot",
        "RightToeBase",
        "RightToe_End",
    ]
]
POSER = [
    "hip",
    "abdomen",
    "chest",
    "neck",
    "head",
    "leftEye",
    "rightEye",
    "rCollar",
    "rShldr",
    "rForeArm",
    "rHand",
    "lCollar",
    "lShldr",
    "lForeArm",
    "lHand",
    "rButtock",
    "rThigh",
    "rShin",
    "rFoot",
    "lButtock",
    "lThigh",
    "lShin",
    "lFoot",
]
DAZ = [
    "hip",
    "pelvis",
    "abdomenLower",
    "abdomenUpper",
    "chestLower",
    "chestUpper",
    "neckLower",
    "neckUpper",
    "head",
    "lCollar",
    "lShldrBend",
    "lShldrTwist",
    "lForearmBend",
    "lForearmTwist",
    "lHand",
    "rCollar",
    "rShldrBend",
    "rShldrTwist",
    "rForearmBend",
    "rForearmTwist",
    "rHand",
    "lThighBend",
    "lThighTwist",
    "lShin",
    "lFoot",
    "lToe",
    "rThighBend",
    "rThighTwist",
    "rShin",
    "rFoot",
    "rToe",
]


@pytest.mark.parametrize(
    ("names", "expected", "right_elbow"),
    [
        (CMU_MB, "cmu_mb", "RightForeArm"),
        (CMU_MAX, "cmu_max", "RightElbow"),
        (ASF, "cmu_asf", "rradius"),
        (BANDAI, "bandai", "LowerArm_R"),
        (LAFAN1, "lafan1", "RightForeArm"),
        (MIXAMO, "mixamo", "mixamorig:RightForeArm"),
        ([n.replace("mixamorig:", "mixamorig1_") for n in MIXAMO], "mixamo", "mixamorig1_RightForeArm"),
        (POSER, "poser", "rForeArm"),
        ([n.lower() for n in POSER], "poser", "rforearm"),
        (DAZ, "poser", "rForearmBend"),
    ],
)
def test_builtin_detection(names: list[str], expected: str, right_elbow: str) -> None:
    m = conventions.detect(names)
    assert m.convention.name == expected
    assert m.canonical["right_elbow"] == right_elbow
    assert not m.missing
    assert set(conventions.REQUIRED) <= set(m.canonical)
    assert len(set(m.canonical.values())) == len(m.canonical)  # one file joint per canonical joint


def test_semantics_cmu_and_asf_agree_on_the_joint_at_the_bone_start() -> None:
    mb, asf = conventions.detect(CMU_MB).canonical, conventions.detect(ASF).canonical
    assert (mb["left_shoulder"], asf["left_shoulder"]) == ("LeftArm", "lhumerus")
    assert (mb["left_elbow"], asf["left_elbow"]) == ("LeftForeArm", "lradius")
    assert (mb["left_hip"], asf["left_hip"]) == ("LeftUpLeg", "lfemur")
    assert (mb["chest"], asf["chest"]) == ("Spine1", "thorax")


def test_poser_without_toes_maps_the_rest() -> None:
    m = conventions.detect(POSER)
    assert "left_toe" not in m.canonical and m.canonical["left_ankle"] == "lFoot"


def test_unknown_skeleton_lists_what_is_missing() -> None:
    names = [n for n in BANDAI if n not in ("LowerArm_L", "Head")]
    with pytest.raises(BadInput) as err:
        conventions.detect(names, "x.bvh")
    assert "head, left_elbow" in str(err.value)
    assert "closest convention: bandai" in str(err.value)
    assert str(err.value).startswith("x.bvh: unknown skeleton")


def test_user_convention_from_one_toml(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    names = [f"bone_{c}" for c in conventions.CANONICAL] + ["bone_tail"]
    with pytest.raises(BadInput):
        conventions.detect(names)
    toml = ['name = "studio_x"', 'signature = ["bone_tail"]', "[joints]"]
    toml += [f'{c} = "bone_{c}"' for c in conventions.CANONICAL]
    (tmp_path / "studio_x.toml").write_text("\n".join(toml) + "\n")
    monkeypatch.setenv("MIMICBENCH_CONVENTIONS", str(tmp_path))
    m = conventions.detect(names)
    assert m.convention.name == "studio_x" and m.canonical["right_wrist"] == "bone_right_wrist"


def test_user_convention_default_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("MIMICBENCH_CONVENTIONS", raising=False)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    folder = tmp_path / "mimicbench" / "conventions"
    folder.mkdir(parents=True)
    (folder / "bad.toml").write_text('name = "bad"\n[joints]\nelbow_left = "x"\n')
    with pytest.raises(BadInput, match="'elbow_left' is not a canonical joint"):
        conventions.detect(CMU_MB)
    (folder / "bad.toml").write_text("name = \n")
    with pytest.raises(BadInput, match="not a valid convention TOML"):
        conventions.detect(CMU_MB)
