"""The problem every method solves: one clip on one robot (the seed paper's problems (1) and (3))."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

KEYPOINTS = ("head", "right_hand", "left_hand")  # the order of P in the seed's eq. (2)


@dataclass(frozen=True)
class Limits:
    """Per-joint bounds, each [J]: q_min <= q <= q_max, |qd| <= qd_max, |tau| <= tau_max."""

    q_min: np.ndarray
    q_max: np.ndarray
    qd_max: np.ndarray
    tau_max: np.ndarray


@dataclass(frozen=True, eq=False)
class Problem:
    """Imitate `q_ref` (q_c) and `keypoints_ref` (P_c) on the fixed-base upper-body model.

    `model` is the robot's upper body rooted at the pelvis (fixed base, gravity -Z in the pelvis
    frame, which stands upright); its joints are `joint_names`, in `model` order.
    `keypoint_frames[k]` is the pinocchio frame whose position in the pelvis frame should follow
    `keypoints_ref[:, k]`. Methods must start at `q_start` and end at `q_end` at rest.
    """

    robot: str
    clip: str
    model: pin.Model
    joint_names: tuple[str, ...]
    limits: Limits
    times: np.ndarray  # [N] the clip's frame times, from 0
    q_ref: np.ndarray  # [N, J] q_c: joint angles that reproduce the human's joint rotations
    keypoint_frames: tuple[str, ...]  # pinocchio frame names, one per keypoint
    keypoints_ref: np.ndarray  # [N, K, 3] P_c: scaled keypoints in the pelvis frame, metres
    sigma: float  # weight of the keypoint term against the joint term
    q_start: np.ndarray  # [J] rest posture at the start
    q_end: np.ndarray  # [J] rest posture at the end
    branch_switches: int = 0  # jumps of q_c to another IK branch (bench.reference.joints)
    collision: Any = None  # bench.selfcollision.SelfCollision on `model`, or None (no self-collision)
    pelvis_z_ref: np.ndarray | None = (
        None  # [N] the human's vertical pelvis motion from frame 0, scaled to the robot, m
    )

    @property
    def n_frames(self) -> int:
        return len(self.times)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def fps(self) -> float:
        return float((len(self.times) - 1) / (self.times[-1] - self.times[0]))

    @property
    def duration_s(self) -> float:
        return float(self.times[-1] - self.times[0])
