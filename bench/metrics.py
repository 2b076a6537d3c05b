"""What a replay measured: centre of pressure, support polygon, ZMP margin, torque and tracking.

Pure numpy on arrays recorded by bench.replay (one row per 1 kHz sample), so every metric can be
checked against a hand computation.

Conventions:
- The floor is the plane z = 0; the support polygon is the convex hull of the sole corners of the
  feet in contact, projected on the floor. One foot: its sole. Corners that collapse to a segment
  or a point (a foot on its edge, a toe) still make a support: a point inside neither, so the
  margin there is minus the distance to that segment or point (never NaN).
- The signed margin is + inside the polygon (distance to the nearest edge), - outside.
- With no foot in contact there is no support at all: the margin is `NO_SUPPORT_MARGIN_M`
  (-1 m, far outside any sole), and the sample counts as outside.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial import ConvexHull, QhullError

NO_SUPPORT_MARGIN_M = -1.0  # margin of a sample with no foot on the floor (documented above)
_COLLINEAR_TOL = 1e-9  # m: hulls thinner than this are treated as segments
_CHUNK = 1024  # samples per block in signed_distance_batch (bounds its memory)


def cop_from_wrench(force: np.ndarray, torque: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Centre of pressure on the floor z = 0 of contact wrenches.

    `force`, `torque` [..., 3] world-frame net contact force and moment about `point` [..., 3]
    (any consistent sign: the floor on the robot, or the robot on the floor). Where the normal
    force vanishes the result is NaN; callers decide what that means.
    """
    force, torque, point = (np.asarray(a, dtype=float) for a in (force, torque, point))
    fz = force[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = point[..., 0] - (torque[..., 1] + point[..., 2] * force[..., 0]) / fz
        y = point[..., 1] + (torque[..., 0] - point[..., 2] * force[..., 1]) / fz
    return np.stack([x, y], axis=-1)


def zmp_from_base_wrench(force: np.ndarray, torque: np.ndarray) -> np.ndarray:
    """ZMP on z = 0 from the total external wrench (about the world origin) that the floor must
    supply, e.g. from RNEA of the free-flyer model (the second algorithm for the CoP)."""
    return cop_from_wrench(force, torque, np.zeros_like(np.asarray(force, dtype=float)))


def support_polygon(points_xy: np.ndarray) -> np.ndarray:
    """Convex hull [K, 2] of floor points, counter-clockwise. K = 1 (a point) or K = 2 (a segment)
    when the points are degenerate; [0, 2] when there are none."""
    pts = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    if len(pts) == 0:
        return pts
    pts = np.unique(np.round(pts, 12), axis=0)
    if len(pts) >= 3:
        try:
            hull = ConvexHull(pts)
            if hull.volume > _COLLINEAR_TOL * np.ptp(pts, axis=0).max():
                return pts[hull.vertices]  # scipy gives 2-D hulls counter-clockwise
        except QhullError:
            pass
    if len(pts) == 1:
        return pts
    # collinear: the two extreme points along the main direction
    d = pts - pts.mean(axis=0)
    axis = np.linalg.svd(d, full_matrices=False)[2][0]
    s = d @ axis
    seg = pts[[np.argmin(s), np.argmax(s)]]
    return seg[:1] if np.linalg.norm(seg[1] - seg[0]) < _COLLINEAR_TOL else seg


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    denom = float(ab @ ab)
    t = 0.0 if denom == 0.0 else float(np.clip((p - a) @ ab / denom, 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def signed_distance(point_xy: np.ndarray, polygon: np.ndarray) -> float:
    """Signed distance from a floor point to a support polygon from `support_polygon`:
    + inside (distance to the nearest edge), - outside; a segment or point support has no
    inside. An empty polygon (no support) gives `NO_SUPPORT_MARGIN_M`; a NaN point too."""
    p = np.asarray(point_xy, dtype=float)
    poly = np.asarray(polygon, dtype=float).reshape(-1, 2)
    if len(poly) == 0 or not np.all(np.isfinite(p)):
        return NO_SUPPORT_MARGIN_M
    if len(poly) == 1:
        return -float(np.linalg.norm(p - poly[0]))
    if len(poly) == 2:
        return -_point_segment_distance(p, poly[0], poly[1])
    edges = np.roll(poly, -1, axis=0) - poly
    rel = p - poly
    cross = edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0]  # > 0: left of a CCW edge = inside
    dists = [_point_segment_distance(p, poly[i], poly[(i + 1) % len(poly)]) for i in range(len(poly))]
    nearest = min(dists)
    return nearest if np.all(cross >= 0.0) else -nearest


def hull_edges(corners_xy: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Which ordered corner pairs (i, j) (`np.where(~np.eye(N))` order) are counter-clockwise edges
    of the convex hull of the active corners: [T, P] bool, for corners [T, N, 2], active [T, N].

    A pair of active corners is an edge when no active corner lies to its right. Collinear
    corners make every pair an edge both ways (the hull is a segment)."""
    c = np.asarray(corners_xy, dtype=float)
    act = np.asarray(active, dtype=bool)
    if len(c) > _CHUNK:
        return np.concatenate([hull_edges(c[k : k + _CHUNK], act[k : k + _CHUNK]) for k in range(0, len(c), _CHUNK)])
    N = c.shape[1]
    i, j = np.where(~np.eye(N, dtype=bool))
    a = c[:, i]
    e = c[:, j] - a
    scale = np.maximum(np.abs(c).max(axis=(1, 2)), 1.0)[:, None, None] if len(c) else 1.0
    rel = c[:, None, :, :] - a[:, :, None, :]  # [T, P, N, 2]
    cross = e[..., 0:1] * rel[..., 1] - e[..., 1:2] * rel[..., 0]
    right = (cross < -1e-12 * scale * scale) & act[:, None, :]
    return act[:, i] & act[:, j] & ~right.any(axis=2)


def _distance_to_edges(p: np.ndarray, c: np.ndarray, act: np.ndarray, edge: np.ndarray) -> np.ndarray:
    """Signed distance of points [T, 2] to hulls given by their edges (see `hull_edges`); only the
    (sample, edge) pairs that are hull edges are computed."""
    T, N, _ = c.shape
    i, j = np.where(~np.eye(N, dtype=bool))
    tt, pp = np.nonzero(edge)
    a = c[tt, i[pp]]
    e = c[tt, j[pp]] - a
    ap = p[tt] - a
    ee = np.einsum("pk,pk->p", e, e)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(ee > 0, np.einsum("pk,pk->p", ap, e) / ee, 0.0)
    s = np.clip(s, 0.0, 1.0)
    d = np.linalg.norm(ap - s[:, None] * e, axis=-1)
    nearest = np.full(T, np.inf)
    with np.errstate(invalid="ignore"):  # a NaN point (no normal force): set below
        np.minimum.at(nearest, tt, d)
    side = e[:, 0] * ap[:, 1] - e[:, 1] * ap[:, 0]
    outside = np.bincount(tt, weights=side < 0.0, minlength=T) > 0
    inside = ~outside & (np.bincount(tt, minlength=T) > 0)
    out = np.where(inside, nearest, -nearest)
    n_act = act.sum(axis=1)
    # one active corner, or coincident ones only (no proper edge): minus the distance to it
    point_like = (n_act == 1) | ((n_act > 1) & ~np.isfinite(out))
    if point_like.any():
        k = np.argmax(act[point_like], axis=1)
        out[point_like] = -np.linalg.norm(p[point_like] - c[point_like, k], axis=1)
    out[n_act == 0] = NO_SUPPORT_MARGIN_M
    out[~np.all(np.isfinite(p), axis=1)] = NO_SUPPORT_MARGIN_M
    return out


def signed_distance_batch(points_xy: np.ndarray, corners_xy: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Vectorised `signed_distance` of points [T, 2] to the convex hulls of corners [T, N, 2]
    (only those with `active` [T, N] true), without building the hulls: the point is inside
    when it lies left of every hull edge (`hull_edges`), and its distance to the boundary is the
    nearest edge's. Collinear corners give minus the distance to their segment; one corner minus
    the distance to it; none `NO_SUPPORT_MARGIN_M`.
    """
    p = np.asarray(points_xy, dtype=float)
    c = np.asarray(corners_xy, dtype=float)
    act = np.asarray(active, dtype=bool)
    return _distance_to_edges(p, c, act, hull_edges(c, act))


def unique_rows(key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """np.unique(key, axis=0)'s first indices and inverse [T], for rows [T, K] that mostly repeat
    their predecessor (a replay's feet and sole corners): runs of equal rows are collapsed first,
    so the row sort sees one row a run (the same answer, ~10x faster at 1 kHz)."""
    T = len(key)
    if T == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    change = np.r_[True, np.any(key[1:] != key[:-1], axis=1)]
    starts = np.flatnonzero(change)
    _, first, inverse = np.unique(key[starts], axis=0, return_index=True, return_inverse=True)
    return starts[first], inverse.reshape(-1)[np.cumsum(change) - 1]


class ZmpTrace(NamedTuple):
    zmp_xy: np.ndarray  # [T, 2] CoP of all robot-floor contacts (NaN where no normal force)
    margin_m: np.ndarray  # [T] signed distance to the support polygon (+ inside)


def zmp_margins(
    force: np.ndarray,
    torque: np.ndarray,
    point: np.ndarray,
    corners_xy: np.ndarray,
    in_contact: np.ndarray,
    min_normal_force: float = 1e-6,
    quantum_m: float = 1e-3,
) -> ZmpTrace:
    """Per sample: CoP from the net floor wrench and its signed distance to the support polygon
    of the feet in contact.

    force, torque, point: [T, 3] net robot-floor contact wrench (world) about `point`;
    corners_xy: [T, F, C, 2] the sole corners of F feet; in_contact: [T, F] bool.
    Samples whose feet in contact and corners (rounded to `quantum_m`) agree share the hull's
    edges (which corners make it), found once; the distances use each sample's own corners.
    `signed_distance_batch` (edges found for every sample) is the exact, slower route.
    """
    zmp = cop_from_wrench(force, torque, point)
    zmp[np.abs(np.asarray(force, dtype=float)[:, 2]) < min_normal_force] = np.nan
    corners = np.asarray(corners_xy, dtype=float)
    T, F, C, _ = corners.shape
    feet = np.asarray(in_contact, dtype=bool)
    flat = corners.reshape(T, F * C, 2)
    active = np.repeat(feet, C, axis=1)
    grid = np.round(corners / quantum_m).astype(np.int64)
    grid[~feet] = 0
    key = np.concatenate([feet.astype(np.int64), grid.reshape(T, -1)], axis=1)
    first, inverse = unique_rows(key)
    edge = hull_edges(flat[first], active[first])[inverse]
    margin = _distance_to_edges(zmp, flat, active, edge)
    return ZmpTrace(zmp, margin)


class TorqueStats(NamedTuple):
    max_ratio: float  # max over samples and joints of |demand| / limit
    saturation_fraction: float  # fraction of samples with any joint's |demand| > limit
    max_ratio_per_joint: np.ndarray  # [J]
    saturation_fraction_per_joint: np.ndarray  # [J]


def torque_stats(demand: np.ndarray, limit: np.ndarray, tol: float = 1e-9) -> TorqueStats:
    """Demanded torque [T, J] (before the actuator clamp) against the effort limits [J]."""
    demand = np.asarray(demand, dtype=float)
    if demand.size == 0:
        J = demand.shape[1] if demand.ndim == 2 else 0
        return TorqueStats(0.0, 0.0, np.zeros(J), np.zeros(J))
    ratio = np.abs(demand) / np.asarray(limit, dtype=float)
    saturated = ratio > 1.0 + tol
    return TorqueStats(
        float(ratio.max()),
        float(saturated.any(axis=1).mean()),
        ratio.max(axis=0),
        saturated.mean(axis=0),
    )


def joint_rmse(q_sim: np.ndarray, q_ref: np.ndarray) -> float:
    """RMS over samples and joints of the joint error, rad."""
    err = np.asarray(q_sim, dtype=float) - np.asarray(q_ref, dtype=float)
    return float(np.sqrt(np.mean(err**2))) if err.size else 0.0


class HandError(NamedTuple):
    rms_m: float  # sqrt of the mean over samples and hands of |p_sim - p_plan|^2
    max_m: float  # max over samples and hands of |p_sim - p_plan|


def hand_error(p_sim: np.ndarray, p_plan: np.ndarray) -> HandError:
    """Hand positions [T, H, 3] of the simulated robot against the plan (same frame)."""
    e = np.linalg.norm(np.asarray(p_sim, dtype=float) - np.asarray(p_plan, dtype=float), axis=-1)
    if e.size == 0:
        return HandError(0.0, 0.0)
    return HandError(float(np.sqrt(np.mean(e**2))), float(e.max()))


class FallCheck(NamedTuple):
    fell: bool
    pelvis_drop_m: float  # max drop of the pelvis below its height at the start
    first_fall_time_s: float | None  # when either criterion first held
    non_foot_floor_contact: bool  # a body other than a foot touched the floor


def fall_check(
    times: np.ndarray,
    pelvis_z: np.ndarray,
    non_foot_floor_contacts: np.ndarray,
    z0: float | None = None,
    max_drop_m: float = 0.15,
) -> FallCheck:
    """`fell`: the pelvis drops more than `max_drop_m` below `z0` (default: its first height), or
    any body other than a foot touches the floor (`non_foot_floor_contacts` [T] counts)."""
    pelvis_z = np.asarray(pelvis_z, dtype=float)
    z0 = float(pelvis_z[0]) if z0 is None else z0
    drop = z0 - pelvis_z
    bad = (drop > max_drop_m) | (np.asarray(non_foot_floor_contacts) > 0)
    first = float(np.asarray(times)[np.argmax(bad)]) if bad.any() else None
    return FallCheck(
        bool(bad.any()), float(max(drop.max(), 0.0)), first, bool(np.any(np.asarray(non_foot_floor_contacts) > 0))
    )
