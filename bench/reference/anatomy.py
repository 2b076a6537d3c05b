"""Anatomical bone frames of a human clip, independent of the file's local axes and zero pose.

Mocap files disagree on local axes and on what the all-zero pose is (CMU's is a T-pose,
Bandai's is a straight line along local X with large constant rotations on Hips/Spine), so the
file's rotations cannot be compared with a robot's directly. For each bone we find one constant
rotation A (per clip) from the file's local axes to an anatomical frame, such that the
anatomical frame F(t) = G(t) A is the identity (pelvis frame: x forward, y left, z up) when the
human stands in the canonical T-pose: upright, arms straight out sideways, elbows bending
forward (the elbow hinge vertical), palms down.

A is fixed by two directions known in the bone's own local frame, each averaged over the clip
(they are constant for a rigid bone):
- primary: the bone's direction (joint -> child joint), mapped to its T-pose direction;
- secondary: a second direction rigid in the bone -- the hips' or shoulders' left-right line for
  pelvis and chest, the elbow hinge (upper arm x forearm, weighted by the sine of the bend) for
  upper arm and forearm. Bones with no second point (head, hand) take their parent's axis: the
  clip's mean twist of that bone about its parent is taken as neutral.
Only the positions and global rotations of HumanMotion are used, so BVH (CMU, Bandai) and ASF/AMC
clips go through the same code.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bench.clips.human import HumanMotion
from bench.errors import BadInput

X, Y, Z = np.eye(3)


class Bone(NamedTuple):
    name: str  # canonical joint whose rotation carries the bone
    parent: str | None  # anatomical parent bone (robot chains skip spine and clavicle)
    tips: tuple[str, ...]  # first candidate child joint with a usable offset gives the direction
    primary: np.ndarray  # direction of the bone in the T-pose (pelvis frame)
    hint: tuple[str, str] | str  # (from, to) joints, "hinge:<child>", or "parent"
    secondary: np.ndarray  # direction of the hint in the T-pose


BONES: tuple[Bone, ...] = (
    Bone("pelvis", None, ("spine", "chest", "neck"), Z, ("right_hip", "left_hip"), Y),
    Bone("chest", "pelvis", ("neck", "head"), Z, ("right_shoulder", "left_shoulder"), Y),
    Bone("head", "chest", ("<end>",), Z, "parent", Y),
    Bone("left_shoulder", "chest", ("left_elbow",), Y, "hinge:left_elbow", -Z),
    Bone("left_elbow", "left_shoulder", ("left_wrist",), Y, "hinge:left_elbow", -Z),
    Bone("left_wrist", "left_elbow", ("<children>", "<end>"), Y, "parent", -Z),
    Bone("right_shoulder", "chest", ("right_elbow",), -Y, "hinge:right_elbow", Z),
    Bone("right_elbow", "right_shoulder", ("right_wrist",), -Y, "hinge:right_elbow", Z),
    Bone("right_wrist", "right_elbow", ("<children>", "<end>"), -Y, "parent", Z),
)
BONE_BY_NAME = {b.name: b for b in BONES}
MIN_BONE_M = 0.01  # a child closer than this gives no direction (CMU's zero-offset joints)


def anatomical_frames(human: HumanMotion, bones: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """{bone: F [T, 3, 3]}: anatomical frame of each bone in the world (identity in the T-pose).

    `bones` selects some (their anatomical parents are computed too); default all of BONES."""
    wanted = set(BONE_BY_NAME) if bones is None else set(bones)
    for name in list(wanted):
        parent = BONE_BY_NAME[name].parent
        while parent is not None:
            wanted.add(parent)
            parent = BONE_BY_NAME[parent].parent
    frames: dict[str, np.ndarray] = {}
    for bone in BONES:  # parents come first in BONES
        if bone.name in wanted:
            frames[bone.name] = human_bone_frame(human, bone, frames)
    return frames


def human_bone_frame(human: HumanMotion, bone: Bone, done: dict[str, np.ndarray]) -> np.ndarray:
    i = human.index(bone.name)
    G = human.global_rotations[:, i]
    p = human.positions[:, i]
    primary = _bone_direction(human, bone, i, G, p)
    if primary is None:
        if bone.parent is None:
            raise BadInput(f"cannot find the direction of bone {bone.name!r}", human.path)
        primary = _mean_local(G, done[bone.parent] @ BONE_BY_NAME[bone.parent].primary, normalise=True)
        canon_primary = BONE_BY_NAME[bone.parent].primary
    else:
        canon_primary = bone.primary
    secondary = _hint_direction(human, bone, G, done)
    canon_secondary = bone.secondary
    if secondary is None or np.linalg.norm(np.cross(primary, secondary)) < 0.2 * np.linalg.norm(secondary):
        if bone.parent is None:
            raise BadInput(f"cannot find a second axis for bone {bone.name!r}", human.path)
        parent = BONE_BY_NAME[bone.parent]
        secondary = _mean_local(G, done[bone.parent] @ parent.secondary, normalise=True)
        canon_secondary = parent.secondary
    A = _basis(primary, secondary) @ _basis(canon_primary, canon_secondary).T
    return G @ A


def _bone_direction(human: HumanMotion, bone: Bone, i: int, G: np.ndarray, p: np.ndarray) -> np.ndarray | None:
    for tip in bone.tips:
        if tip == "<end>":
            site = human.end_sites.get(human.joint_names[i])
            ends = [np.asarray(site)] if site is not None else []
        elif tip == "<children>":
            kids = [k for k, parent in enumerate(human.parents) if parent == i]
            ends = [human.positions[:, k] for k in kids]
        else:
            try:
                ends = [human.position(tip)]
            except BadInput:
                ends = []
        ends = [e for e in ends if np.median(np.linalg.norm(e - p, axis=1)) > MIN_BONE_M]
        if ends:
            return _mean_local(G, np.mean(ends, axis=0) - p, normalise=True)
    return None


def _hint_direction(human: HumanMotion, bone: Bone, G: np.ndarray, done: dict[str, np.ndarray]) -> np.ndarray | None:
    if bone.hint == "parent":
        return None
    try:
        if isinstance(bone.hint, tuple):
            a, b = (human.position(n) for n in bone.hint)
            return _mean_local(G, b - a, normalise=True)
        elbow = bone.hint.split(":", 1)[1]
        side = elbow.split("_", 1)[0]
        shoulder, wrist = human.position(f"{side}_shoulder"), human.position(f"{side}_wrist")
        e = human.position(elbow)
    except BadInput:
        return None
    upper = _unit(e - shoulder)
    fore = _unit(wrist - e)
    n = np.cross(upper, fore)  # length sin(bend): a straight arm says nothing
    v = _mean_local(G, n, normalise=False)
    return v if np.linalg.norm(v) > 0.05 else None


def _mean_local(G: np.ndarray, v: np.ndarray, normalise: bool) -> np.ndarray:
    """Mean over the clip of the world vectors v(t) seen in the bone's local frame."""
    if normalise:
        v = _unit(v)
    return np.einsum("tji,tj->ti", G, v).mean(axis=0)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def _basis(primary: np.ndarray, secondary: np.ndarray) -> np.ndarray:
    """Orthonormal columns [p, s', p x s'] (s' = s made orthogonal to p)."""
    p = primary / np.linalg.norm(primary)
    s = secondary - (secondary @ p) * p
    s = s / np.linalg.norm(s)
    return np.column_stack([p, s, np.cross(p, s)])
