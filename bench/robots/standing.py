"""Standing: the MuJoCo robot at its standing posture under PD, and its static ZMP margin.

The centre of pressure (CoP, the ZMP on flat ground) comes from the foot-floor contact forces
(`mujoco.mj_contactForce`); the support polygon is the convex hull of the corners of the soles in
contact (`scipy.spatial.ConvexHull`); the margin is the signed distance of the CoP to the
polygon's boundary, positive inside.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import mujoco
import numpy as np
from scipy.spatial import ConvexHull, QhullError

if TYPE_CHECKING:
    from bench.robots.mjcf import MjLayout
    from bench.robots.robot import Robot


class Standing(NamedTuple):
    stood: bool  # the pelvis stayed up and upright, only the feet touched the floor
    zmp_margin_m: float  # mean over the last second of the CoP's signed distance to the polygon
    min_pelvis_height_m: float
    max_tilt_rad: float  # pelvis z axis against the vertical
    drift_m: float  # horizontal pelvis displacement at the end
    cop_xy: np.ndarray  # mean CoP over the last second, world
    reason: str  # why it did not stand ("" if it did)


def signed_distance(point: np.ndarray, polygon: np.ndarray) -> float:
    """Signed distance (m) from 2-D `point` to the convex hull of `polygon` [K, 2]: + inside."""
    try:
        hull = ConvexHull(polygon)
    except (QhullError, ValueError):
        return -np.inf
    pts = polygon[hull.vertices]
    edges = np.roll(pts, -1, axis=0) - pts
    t = np.clip(np.einsum("ij,ij->i", point - pts, edges) / np.einsum("ij,ij->i", edges, edges), 0.0, 1.0)
    dist = np.linalg.norm(pts + t[:, None] * edges - point, axis=1).min()
    inside = np.all(hull.equations[:, :2] @ point + hull.equations[:, 2] <= 0.0)
    return float(dist if inside else -dist)


def foot_contacts(model: mujoco.MjModel, data: mujoco.MjData, layout: MjLayout) -> list[tuple[int, np.ndarray]]:
    """(contact index, force the floor applies to the robot, world) for every foot-floor contact."""
    out = []
    f6 = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        if layout.floor_geom_id not in (c.geom1, c.geom2):
            continue
        other = c.geom2 if c.geom1 == layout.floor_geom_id else c.geom1
        if model.geom_bodyid[other] not in layout.foot_body_ids:
            continue
        mujoco.mj_contactForce(model, data, i, f6)
        force = c.frame.reshape(3, 3).T @ f6[:3]  # on geom2, from geom1
        out.append((i, force if c.geom1 == layout.floor_geom_id else -force))
    return out


def center_of_pressure(model: mujoco.MjModel, data: mujoco.MjData, layout: MjLayout) -> np.ndarray | None:
    """CoP on the floor (z = 0) from the foot contact forces; None when nothing pushes."""
    moment_y, moment_x, fz = 0.0, 0.0, 0.0
    for i, f in foot_contacts(model, data, layout):
        p = data.contact[i].pos
        moment_y += p[0] * f[2] - p[2] * f[0]
        moment_x += p[1] * f[2] - p[2] * f[1]
        fz += f[2]
    if fz <= 1e-9:
        return None
    return np.array([moment_y / fz, moment_x / fz])


def support_polygon(model: mujoco.MjModel, data: mujoco.MjData, layout: MjLayout, robot: Robot) -> np.ndarray:
    """Corners (world x, y) [K, 2] of every sole whose foot touches the floor."""
    touching = set()
    for i, _ in foot_contacts(model, data, layout):
        c = data.contact[i]
        other = c.geom2 if c.geom1 == layout.floor_geom_id else c.geom1
        touching.add(_sole_body(model, int(model.geom_bodyid[other]), layout))
    pts = [
        data.site_xpos[s][:2]
        for sole in robot.soles
        if model.body(sole.body).id in touching
        for s in layout.sole_corner_sites[sole.name]
    ]
    return np.array(pts).reshape(-1, 2)


def _sole_body(model: mujoco.MjModel, body: int, layout: MjLayout) -> int:
    """The sole body a foot body is welded below (itself if it is one)."""
    while model.body_parentid[body] in layout.foot_body_ids and model.body_jntnum[body] == 0:
        body = int(model.body_parentid[body])
    return body


def zmp_margin(model: mujoco.MjModel, data: mujoco.MjData, layout: MjLayout, robot: Robot) -> float:
    cop = center_of_pressure(model, data, layout)
    poly = support_polygon(model, data, layout, robot)
    if cop is None or len(poly) < 3:
        return -np.inf
    return signed_distance(cop, poly)


def stand(robot: Robot, duration_s: float = 10.0, average_s: float = 1.0) -> Standing:
    """Hold the standing posture under PD for `duration_s` from `standing_qpos` (feet on the floor)."""
    model = robot.mj_model()
    layout = robot.mj
    data = mujoco.MjData(model)
    data.qpos[:] = layout.standing_qpos
    data.ctrl[:] = layout.standing_ctrl
    mujoco.mj_forward(model, data)
    pelvis = layout.pelvis_body_id
    z0, xy0 = float(data.xpos[pelvis][2]), data.xpos[pelvis][:2].copy()
    n = int(round(duration_s / model.opt.timestep))
    n_avg = int(round(average_s / model.opt.timestep))
    min_z, max_tilt, reason = z0, 0.0, ""
    margins, cops = [], []
    for k in range(n):
        mujoco.mj_step(model, data)
        z = float(data.xpos[pelvis][2])
        tilt = float(np.arccos(np.clip(data.xmat[pelvis][8], -1.0, 1.0)))
        min_z, max_tilt = min(min_z, z), max(max_tilt, tilt)
        if not reason:
            if z < 0.8 * z0:
                reason = f"pelvis dropped to {z:.3f} m at t = {data.time:.2f} s"
            elif tilt > 0.3:
                reason = f"pelvis tilted {tilt:.2f} rad at t = {data.time:.2f} s"
            elif _non_foot_floor_contact(model, data, layout):
                reason = f"a body other than a foot touched the floor at t = {data.time:.2f} s"
        if k >= n - n_avg:
            margins.append(zmp_margin(model, data, layout, robot))
            cop = center_of_pressure(model, data, layout)
            if cop is not None:
                cops.append(cop)
    drift = float(np.linalg.norm(data.xpos[pelvis][:2] - xy0))
    if not reason and drift > 0.05:
        reason = f"pelvis drifted {drift:.3f} m"
    return Standing(
        stood=not reason,
        zmp_margin_m=float(np.mean(margins)) if margins and np.all(np.isfinite(margins)) else float("-inf"),
        min_pelvis_height_m=min_z,
        max_tilt_rad=max_tilt,
        drift_m=drift,
        cop_xy=np.mean(cops, axis=0) if cops else np.full(2, np.nan),
        reason=reason,
    )


def _non_foot_floor_contact(model: mujoco.MjModel, data: mujoco.MjData, layout: MjLayout) -> bool:
    for i in range(data.ncon):
        c = data.contact[i]
        if layout.floor_geom_id in (c.geom1, c.geom2):
            other = c.geom2 if c.geom1 == layout.floor_geom_id else c.geom1
            if model.geom_bodyid[other] not in layout.foot_body_ids:
                return True
    return False
