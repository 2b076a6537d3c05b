"""The BVH reader on the real clips in $MIMICBENCH_CLIPS (or ../shared/clips) (figures from its PROVENANCE.md)."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest

from bench.clips import HumanMotion, load_clip

# file -> (MOTION rows, fps, convention), from PROVENANCE.md
PROVENANCE = {
    "cmu_02_05_punch_strike.bvh": (1855, 120),
    "cmu_02_06_bend_scoop_lift_arm.bvh": (2236, 120),
    "cmu_02_07_swordplay.bvh": (2252, 120),
    "cmu_02_10_wash_self.bvh": (2646, 120),
    "cmu_05_02_dance_expressive_arms_pirouette.bvh": (1124, 120),
    "cmu_05_04_dance_arabesque_folding_arms.bvh": (1200, 120),
    "cmu_05_06_dance_pirouettes_jete_fast.bvh": (886, 120),
    "cmu_05_12_dance_arms_high_slow.bvh": (1355, 120),
    "cmu_09_12_walk_fwd_back_sideways.bvh": (1919, 120),
    "cmu_03_03_walk_uneven_terrain.bvh": (4564, 120),
    "cmu_01_01_playground_forward_jumps.bvh": (2752, 120),
    "bandai2_wave_right_hand_normal_001.bvh": (187, 30),
}
FILES = sorted(PROVENANCE)


@cache
def clip(path: str) -> HumanMotion:
    return load_clip(path)


@pytest.fixture(params=FILES)
def human(request: pytest.FixtureRequest, clips_dir: Path) -> HumanMotion:
    return clip(str(clips_dir / request.param))


def test_frames_and_fps_match_provenance(human: HumanMotion) -> None:
    rows, fps = PROVENANCE[human.path.name]
    assert human.file_frames == rows
    assert human.fps == fps
    cmu = human.path.name.startswith("cmu_")
    assert human.dropped_frames == ((0,) if cmu else ())
    assert human.frames == rows - len(human.dropped_frames)
    assert human.times[1] - human.times[0] == pytest.approx(1 / fps)


def test_world_frame(human: HumanMotion) -> None:
    """Z up, floor at the first frame's lowest foot point, pelvis over the origin, facing +X."""
    assert human.up_axis == "Y"  # both databases write Y-up files
    pelvis = human.position("pelvis")[0]
    assert abs(pelvis[0]) < 1e-9 and abs(pelvis[1]) < 1e-9
    feet = [human.position(k)[0, 2] for k in ("left_ankle", "right_ankle", "left_toe", "right_toe")]
    assert min(feet) >= -1e-9
    left = human.position("left_hip")[0] - human.position("right_hip")[0]
    left += human.position("left_shoulder")[0] - human.position("right_shoulder")[0]
    assert left[1] > 0 and abs(left[0]) < 1e-9  # the performer's left is +Y, so they face +X


def test_head_above_pelvis_above_ankles_at_frame_1(human: HumanMotion) -> None:
    z = {k: human.position(k)[0, 2] for k in ("head", "pelvis", "left_ankle", "right_ankle")}
    assert z["head"] > z["pelvis"] + 0.3
    assert z["pelvis"] > max(z["left_ankle"], z["right_ankle"]) + 0.5


def test_units(human: HumanMotion) -> None:
    if human.path.name.startswith("cmu_"):
        assert human.units_to_m == pytest.approx(0.0254 / 0.45)  # CMU's ASF unit, ~0.0564 m
        assert 0.85 <= human.position("pelvis")[0, 2] <= 1.05  # standing hip height
    else:
        assert human.units_to_m == 0.01  # Bandai: centimetres, Hips about 93
        assert 0.8 <= human.position("pelvis")[0, 2] <= 1.05


def test_convention_detected(human: HumanMotion) -> None:
    expected = "cmu_mb" if human.path.name.startswith("cmu_") else "bandai"
    assert human.convention == expected
    assert human.canonical["right_elbow"] == ("RightForeArm" if expected == "cmu_mb" else "LowerArm_R")


def test_bone_lengths_constant_and_rotations_orthonormal(human: HumanMotion) -> None:
    """FK keeps every bone's length (Bandai's position channels replace the OFFSETs, not add)."""
    pos = human.positions
    for j, p in enumerate(human.parents):
        if p > 0 or (p == 0 and human.joint_names[0] != "joint_Root"):  # joint_Root -> Hips is root motion
            length = np.linalg.norm(pos[:, j] - pos[:, p], axis=1)
            assert np.ptp(length) < 1e-5
            assert np.allclose(length, np.linalg.norm(human.offsets[j]), atol=1e-5)
    R = human.global_rotations[:: max(1, human.frames // 50)]
    assert np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(R), 1.0)


def test_hand_speeds_are_human(human: HumanMotion) -> None:
    """Rotations as matrices are continuous through the files' +-180 deg Euler wraps."""
    v = np.linalg.norm(np.diff(human.position("right_wrist"), axis=0), axis=1) * human.fps
    assert np.percentile(v, 99) < 8.0  # PROVENANCE: the fastest clip (05_06) reaches about 7 m/s
    R = human.local_rotations[:, human.index("right_shoulder")]
    step = np.arccos(np.clip((np.trace(np.swapaxes(R[:-1], -1, -2) @ R[1:], axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert np.degrees(step).max() < 60  # no frame-to-frame flips although the Euler channels wrap


def test_window_keeps_the_frames_in_it(clips_dir: Path) -> None:
    human = load_clip(clips_dir / "cmu_05_12_dance_arms_high_slow.bvh")
    part = human.window(2.0, 4.0)
    inside = (human.times >= 2.0 - 1e-9) & (human.times <= 4.0 + 1e-9)
    assert part.frames == inside.sum() == 241  # 120 fps, both ends included
    assert part.times[0] == 0.0 and part.duration_s == pytest.approx(2.0)
    np.testing.assert_array_equal(part.positions, human.positions[inside])
    np.testing.assert_array_equal(part.global_rotations, human.global_rotations[inside])
    with pytest.raises(Exception, match="no frames"):
        human.window(50.0, 60.0)
