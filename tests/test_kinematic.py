"""The kinematic baseline (eq. 1) on the real clips and robots.

To stay within the test budget the clips are subsampled here (and only here): every 6th frame
(20 fps) for the all-clips check, every 2nd frame (60 fps) for the fidelity and elbow checks.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from bench.clips import load_clip
from bench.clips.human import HumanMotion
from bench.ik import Keypoints
from bench.plancheck import check_plan, fidelity
from bench.reference import build_problem, retarget_spec
from bench.robots import load_robot
from methods import get, make_config

ROBOTS = ("talos", "g1")


def subsample(human: HumanMotion, step: int) -> HumanMotion:
    return human.subsample(step)


@functools.cache
def clip(path: str, asf: str | None = None) -> HumanMotion:
    return load_clip(Path(path), asf=None if asf is None else Path(asf))


@functools.cache
def solved(path: str, robot: str, step: int, asf: str | None = None):
    human = subsample(clip(path, asf), step)
    problem = build_problem(human, load_robot(robot))
    method = get("kinematic")
    result = method.retarget(problem, make_config(method))
    return human, problem, result


def all_clips(clips_dir: Path) -> list[tuple[str, str | None]]:
    found = [(str(p), None) for p in sorted(clips_dir.glob("*.bvh"))]
    asfamc = clips_dir / "asfamc"
    for amc in sorted(asfamc.glob("*.amc")) if asfamc.is_dir() else []:
        found.append((str(amc), str(amc.with_name(amc.stem.split("_")[0] + ".asf"))))
    return found


@pytest.mark.parametrize("robot", ROBOTS)
def test_every_clip_retargets_within_position_limits(clips_dir, robot):
    clips = all_clips(clips_dir)
    assert len(clips) >= 12
    for path, asf in clips:
        human, problem, result = solved(path, robot, 6, asf)
        assert result.status == "ok", (path, result.message)
        assert result.motion.joint_names == problem.joint_names
        assert np.array_equal(result.motion.frame_times, problem.times)  # the clip's own timing
        plan = check_plan(problem.model, problem.limits, result.motion)
        assert plan.max_position_violation_rad <= 1e-6, (path, plan)
        assert np.isfinite(plan.max_torque_ratio) and np.isfinite(plan.max_velocity_ratio)


def elbow_flexion(points: np.ndarray) -> np.ndarray:
    """Angle between upper arm and forearm from [T, 3, 3] shoulder, elbow, hand positions."""
    upper = points[:, 1] - points[:, 0]
    fore = points[:, 2] - points[:, 1]
    cos = np.sum(upper * fore, axis=1) / np.linalg.norm(upper, axis=1) / np.linalg.norm(fore, axis=1)
    return np.arccos(np.clip(cos, -1, 1))


@pytest.mark.parametrize("robot", ROBOTS)
def test_robot_right_elbow_follows_the_human(clips_dir, robot):
    human, problem, result = solved(str(clips_dir / "cmu_02_05_punch_strike.bvh"), robot, 2)
    frames = next(s for s in retarget_spec(load_robot(robot)).scale if s.keypoint == "right_hand").robot
    q = result.motion.sample(problem.times).q
    robot_pts = Keypoints(problem.model, [frames[0], frames[1], frames[-1]]).trajectory(q)
    human_pts = np.stack([human.position(n) for n in ("right_shoulder", "right_elbow", "right_wrist")], axis=1)
    r = np.corrcoef(elbow_flexion(robot_pts), elbow_flexion(human_pts))[0, 1]
    assert r >= 0.9, r


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("name", ["cmu_05_12_dance_arms_high_slow", "cmu_02_10_wash_self"])
def test_slow_clips_keep_the_keypoints(clips_dir, robot, name):
    _, problem, result = solved(str(clips_dir / f"{name}.bvh"), robot, 2)
    fid = fidelity(problem, result.motion)
    assert fid.keypoint_rmse_m < 0.10, fid
    # eq. (1) trades joints against keypoints: the result is closer to P_c than q_c itself is
    kp = Keypoints(problem.model, problem.keypoint_frames)
    err_ref = np.sqrt(np.mean(np.sum((kp.trajectory(problem.q_ref) - problem.keypoints_ref) ** 2, axis=-1)))
    assert fid.keypoint_rmse_m < err_ref


def test_fastest_clip_exceeds_the_limits_the_baseline_ignores(clips_dir):
    _, problem, result = solved(str(clips_dir / "cmu_05_06_dance_pirouettes_jete_fast.bvh"), "talos", 6)
    plan = check_plan(problem.model, problem.limits, result.motion)
    assert max(plan.max_torque_ratio, plan.max_velocity_ratio) > 1.0
