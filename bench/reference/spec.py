"""The `[retarget]` table of a robot TOML, read into a frozen spec.

[retarget]
tpose = { arm_left_2_joint = 1.5708, ... }   # robot posture matching the human T-pose
                                            # (bench/reference/anatomy.py); unnamed joints 0
[[retarget.chain]]                           # solved in file order, parents first
name = "left_arm"
joints = ["arm_left_1_joint", ...]           # the robot joints this chain moves
bones = { left_shoulder = "arm_left_3_link", left_elbow = "arm_left_4_link", ... }
weights = { left_wrist = 0.5 }               # optional, default 1 per bone
[retarget.scale]                             # keypoint -> robot frames along the limb,
right_hand = { robot = ["arm_right_2_link", "arm_right_4_link", "gripper_right_base_link"] }
                                             # anchor first, keypoint frame last; optional
                                             # `human = [...]` canonical joints (defaults below)
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from bench.errors import BadInput
from bench.problem import KEYPOINTS
from bench.reference.anatomy import BONE_BY_NAME

HUMAN_SCALE_CHAINS = {
    "head": ("neck", "head"),
    "right_hand": ("right_shoulder", "right_elbow", "right_wrist"),
    "left_hand": ("left_shoulder", "left_elbow", "left_wrist"),
}


@dataclass(frozen=True)
class Chain:
    name: str
    joints: tuple[str, ...]
    bones: tuple[tuple[str, str, float], ...]  # (human bone, robot frame, weight)


@dataclass(frozen=True)
class ScaleChain:
    keypoint: str
    human: tuple[str, ...]  # canonical joints, anchor first
    robot: tuple[str, ...]  # robot frames, anchor first, the keypoint frame last


@dataclass(frozen=True)
class RetargetSpec:
    tpose: MappingProxyType  # joint -> angle (rad)
    chains: tuple[Chain, ...]
    scale: tuple[ScaleChain, ...]

    @property
    def bone_frames(self) -> dict[str, str]:
        return {bone: frame for chain in self.chains for bone, frame, _ in chain.bones}


def parse_retarget(
    raw: dict[str, Any], robot: str, joint_names: tuple[str, ...], keypoint_frames: dict[str, str]
) -> RetargetSpec:
    where = f"robots/{robot}.toml [retarget]"
    if not raw:
        raise BadInput("the robot has no [retarget] table: it cannot be retargeted to", where)
    known = {"tpose", "chain", "scale"}
    extra = set(raw) - known
    if extra:
        raise BadInput(f"unknown keys {sorted(extra)} (known: {sorted(known)})", where)
    tpose = dict(raw.get("tpose", {}))
    for joint, value in tpose.items():
        if joint not in joint_names:
            raise BadInput(f"tpose names {joint!r}, not an upper-body joint", where)
        if not isinstance(value, (int, float)):
            raise BadInput(f"tpose.{joint} must be a number", where)
    chains = []
    used: set[str] = set()
    for k, table in enumerate(raw.get("chain", [])):
        name = str(table.get("name", f"chain{k}"))
        joints = tuple(table.get("joints", ()))
        bones = dict(table.get("bones", {}))
        weights = dict(table.get("weights", {}))
        for joint in joints:
            if joint not in joint_names:
                raise BadInput(f"chain {name!r}: {joint!r} is not an upper-body joint", where)
            if joint in used:
                raise BadInput(f"chain {name!r}: joint {joint!r} is already in another chain", where)
            used.add(joint)
        for bone in list(bones) + list(weights):
            if bone not in BONE_BY_NAME:
                raise BadInput(f"chain {name!r}: unknown human bone {bone!r} (known: {', '.join(BONE_BY_NAME)})", where)
        if not joints or not bones:
            raise BadInput(f"chain {name!r} needs joints and bones", where)
        chains.append(Chain(name, joints, tuple((b, str(f), float(weights.get(b, 1.0))) for b, f in bones.items())))
    if not chains:
        raise BadInput("no [[retarget.chain]]", where)
    scale = []
    for kp in KEYPOINTS:
        table = dict(raw.get("scale", {}).get(kp, {}))
        robot_frames = tuple(table.get("robot", (keypoint_frames[kp],)))
        if robot_frames[-1] != keypoint_frames[kp]:
            robot_frames = robot_frames + (keypoint_frames[kp],)
        human = tuple(table.get("human", HUMAN_SCALE_CHAINS[kp]))
        scale.append(ScaleChain(kp, human, robot_frames))
    return RetargetSpec(MappingProxyType(tpose), tuple(chains), tuple(scale))
