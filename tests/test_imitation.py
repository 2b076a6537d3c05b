"""The field's metrics on a plan and a replay's keypoints (bench.imitation)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from bench.ik import Keypoints
from bench.imitation import plan_imitation, world_keypoints
from bench.motion import Motion
from bench.robots import load_robot


def test_world_keypoints_place_the_pelvis_frame():
    local = np.array([[[1.0, 0.0, 0.0], [0.0, 0.0, 2.0]]])
    yaw90 = np.array([[0.5, -1.0, 0.8, np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]])  # wxyz
    w = world_keypoints(local, yaw90)
    np.testing.assert_allclose(w[0, 0], [0.5, -1.0, 0.8])  # the pelvis first
    np.testing.assert_allclose(w[0, 1], [0.5, 0.0, 0.8], atol=1e-12)  # +x turned to +y
    np.testing.assert_allclose(w[0, 2], [0.5, -1.0, 2.8], atol=1e-12)


def test_a_plan_that_reproduces_the_reference_scores_zero_and_an_offset_one_scores_it():
    robot = load_robot("g1")
    names = robot.upper_joint_names
    t = np.linspace(0.0, 1.0, 31)
    q = np.tile(robot.upper_rest_q, (len(t), 1))
    q[:, names.index("left_elbow_joint")] += 0.4 * np.sin(np.pi * t)
    frames = tuple(robot.keypoint_frames[k] for k in ("head", "right_hand", "left_hand"))
    kp = Keypoints(robot.upper_model, frames)
    ref = kp.trajectory(q)
    problem = SimpleNamespace(
        model=robot.upper_model, keypoint_frames=frames, keypoints_ref=ref, n_frames=len(t), fps=30.0
    )
    motion = Motion.from_samples(t, q, names, robot="g1")
    same = plan_imitation(problem, motion)
    assert same["mpjpe_g_mm"] < 1e-6 and same["mpjpe_pa_mm"] < 1e-6 and same["vel_dist"] < 1e-6
    assert same["mpjpe_l_mm"] == same["mpjpe_g_mm"]  # the pelvis frame's origin is the root
    assert same["jerk_plan"] == pytest.approx(same["jerk_human"], rel=0.05)  # same path, same timing
    shifted = SimpleNamespace(**{**vars(problem), "keypoints_ref": ref + np.array([0.0, 0.0, 0.01])})
    off = plan_imitation(shifted, motion)
    assert off["mpjpe_g_mm"] == pytest.approx(10.0, rel=1e-6)  # every keypoint 1 cm off
    assert off["vel_dist"] < 1e-6  # a constant offset has no velocity error
