"""A clip as read from its file, before units, axes and names are settled; and forward kinematics.

Every reader produces a `RawClip`: joints in parent-before-child order, each joint's local
rotation and local translation per frame, in the file's own length unit and axes. `bench.clips.build`
turns it into a `HumanMotion`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class RawClip(NamedTuple):
    format: str  # "bvh" | "asf/amc"
    names: tuple[str, ...]
    parents: tuple[int, ...]  # -1 for the root; parents[j] < j
    offsets: np.ndarray  # [J, 3] rest offsets (file units) from the header
    local_rotations: np.ndarray  # [T, J, 3, 3] joint frame in the parent's frame
    local_translations: np.ndarray  # [T, J, 3] joint origin in the parent's frame (file units)
    end_sites: dict[int, np.ndarray]  # joint index -> [3] tip offset in that joint's frame
    fps: float
    file_frames: int  # rows / frames as written in the file
    dropped_frames: tuple[int, ...]  # file rows not kept (e.g. CMU's added T-pose row 0)
    units_to_m: float | None  # known from the file (ASF `:units length`), else None: detect


def forward_kinematics(
    parents: tuple[int, ...], local_rotations: np.ndarray, local_translations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Global rotations [T, J, 3, 3] and joint origins [T, J, 3] of a tree given parent-first.

    R_j = R_parent(j) @ L_j and p_j = p_parent(j) + R_parent(j) @ t_j; the root's parent is the world.
    """
    T, J = local_rotations.shape[:2]
    rot = np.empty((T, J, 3, 3))
    pos = np.empty((T, J, 3))
    for j, p in enumerate(parents):
        if p < 0:
            rot[:, j] = local_rotations[:, j]
            pos[:, j] = local_translations[:, j]
        else:
            rot[:, j] = rot[:, p] @ local_rotations[:, j]
            pos[:, j] = pos[:, p] + np.einsum("tab,tb->ta", rot[:, p], local_translations[:, j])
    return rot, pos


def end_site_positions(
    end_sites: dict[int, np.ndarray], rotations: np.ndarray, positions: np.ndarray
) -> dict[int, np.ndarray]:
    """[T, 3] world tip of every End Site: the joint's origin plus its rotated tip offset."""
    return {j: positions[:, j] + rotations[:, j] @ np.asarray(tip, float) for j, tip in end_sites.items()}
