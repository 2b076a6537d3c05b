"""The imitation metrics of the field, under the field's names, as pure functions on keypoints.

Every function takes keypoint trajectories [T, K, 3] (metres, one row a frame) so that each can be
checked by hand. The definitions follow the code that made them standard:

- SMPLSim / PHC `smpl_sim/smpllib/smpl_eval.py::compute_metrics_lite` (Luo et al., PHC, ICCV 2023;
  https://github.com/ZhengyiLuo/SMPLSim), with the velocity and acceleration errors it takes
  from VIBE (`compute_error_vel`, `compute_error_accel`):
  - `mpjpe_g`: mean over frames and joints of |p - p_gt| (global positions), mm;
  - `mpjpe_l`: the same after subtracting each frame's root joint from both (root-relative), mm;
  - `mpjpe_pa`: the root-relative error after a per-frame similarity Procrustes (scale, rotation,
    translation) of the prediction onto the ground truth, mm;
  - `vel_dist`: mean over frames and joints of |(p[n+1] - p[n]) - (p_gt[n+1] - p_gt[n])|, of the
    root-relative positions, in mm per frame (a per-frame difference, not divided by the frame
    time: the figure depends on the frame rate, which callers report beside it);
  - `accel_dist`: the same with second differences p[n-1] - 2 p[n] + p[n+1], mm per frame^2.
- Success (ProtoMotions / PHC evaluation: a tracking episode fails once the mean body position
  error exceeds the termination distance of 0.5 m): here no fall and the per-sample mean
  keypoint error below 0.5 m throughout.
- Normalised jerk: the dimensionless jerk of Hogan & Flash (J. Neurosci. 1987), the smoothness
  measure ProtoMotions and motion-generation work report: sqrt(1/2 * integral |x'''|^2 dt *
  D^5 / L^2) for a trajectory of duration D and path length L, averaged over keypoints. It is
  invariant to time and space scaling, so a re-timed plan and its human compare directly.
  (We could not read ProtoMotions' own code here; this is the textbook definition.)
- Foot sliding and penetration (OmniRetarget, Yang et al. 2025; holosoma's retargeting
  evaluation): horizontal displacement of a foot while it is in contact, and depth of the sole
  below the floor.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

SUCCESS_DISTANCE_M = 0.5  # ProtoMotions / PHC termination distance


def _as_points(p: np.ndarray) -> np.ndarray:
    a = np.asarray(p, dtype=float)
    if a.ndim != 3 or a.shape[-1] != 3:
        raise ValueError(f"keypoints must be [T, K, 3], not {a.shape}")
    return a


def per_frame_error(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """[T]: mean over keypoints of |pred - gt| in each frame (m)."""
    return np.linalg.norm(_as_points(pred) - _as_points(gt), axis=-1).mean(axis=1)


def mpjpe(pred: np.ndarray, gt: np.ndarray) -> float:
    """Mean per-joint position error over frames and keypoints (m)."""
    e = np.linalg.norm(_as_points(pred) - _as_points(gt), axis=-1)
    return float(e.mean()) if e.size else float("nan")


def root_relative(p: np.ndarray, root: int) -> np.ndarray:
    """Positions minus each frame's root keypoint `root`."""
    a = _as_points(p)
    return a - a[:, root : root + 1]


def procrustes_align(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """`pred` [T, K, 3] moved onto `gt` frame by frame by the similarity transform (s, R, t) that
    minimises sum_k |s R pred_k + t - gt_k|^2 (Umeyama 1991; no reflection), as SMPLSim's
    `p_mpjpe`."""
    X, Y = _as_points(pred), _as_points(gt)
    mx, my = X.mean(axis=1, keepdims=True), Y.mean(axis=1, keepdims=True)
    X0, Y0 = X - mx, Y - my
    cov = np.einsum("tki,tkj->tij", Y0, X0)  # [T, 3, 3] sum_k y_k x_k^T
    U, S, Vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(U @ Vt))  # -1: the best orthogonal map is a reflection
    D = np.ones_like(S)
    D[:, -1] = d
    R = U @ (D[:, :, None] * Vt)
    var_x = np.einsum("tki,tki->t", X0, X0)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(var_x > 0, (S * D).sum(axis=1) / var_x, 1.0)
    return s[:, None, None] * np.einsum("tij,tkj->tki", R, X0) + my


def vel_dist(pred: np.ndarray, gt: np.ndarray) -> float:
    """Mean over frames and keypoints of the first-difference error (m per frame)."""
    dp, dg = np.diff(_as_points(pred), axis=0), np.diff(_as_points(gt), axis=0)
    e = np.linalg.norm(dp - dg, axis=-1)
    return float(e.mean()) if e.size else float("nan")


def accel_dist(pred: np.ndarray, gt: np.ndarray) -> float:
    """Mean over frames and keypoints of the second-difference error (m per frame^2)."""
    ap, ag = np.diff(_as_points(pred), n=2, axis=0), np.diff(_as_points(gt), n=2, axis=0)
    e = np.linalg.norm(ap - ag, axis=-1)
    return float(e.mean()) if e.size else float("nan")


class Imitation(NamedTuple):
    mpjpe_g_mm: float
    mpjpe_l_mm: float
    mpjpe_pa_mm: float
    vel_dist: float  # mm / frame
    accel_dist: float  # mm / frame^2


def imitation(pred: np.ndarray, gt: np.ndarray, root: int | None = None) -> Imitation:
    """SMPLSim's five figures for keypoints [T, K, 3] against the ground truth.

    `root`: the index of the root keypoint (subtracted for the local figures, and counted in the
    global one as SMPLSim does); None when the positions are already in the root's frame (its
    origin is the root): then mpjpe_l equals mpjpe_g."""
    P, G = _as_points(pred), _as_points(gt)
    g = mpjpe(P, G)
    if root is not None:
        P, G = root_relative(P, root), root_relative(G, root)
    local = mpjpe(P, G)
    pa = mpjpe(procrustes_align(P, G), G) if len(P) else float("nan")
    return Imitation(1e3 * g, 1e3 * local, 1e3 * pa, 1e3 * vel_dist(P, G), 1e3 * accel_dist(P, G))


def normalised_jerk(p: np.ndarray, dt: float) -> float:
    """Dimensionless jerk sqrt(1/2 integral |x'''|^2 dt D^5 / L^2) of each keypoint's trajectory
    in `p` [T, K, 3] sampled every `dt` s, averaged over keypoints (a keypoint that does not move
    is left out). Third differences / dt^3 give x''' at the middle of each four samples (exact for
    polynomials up to degree 4); the integral is their sum times dt, D = (T - 1) dt, L the
    polygonal path length. NaN with fewer than four samples or nothing moving."""
    P = _as_points(p)
    if len(P) < 4 or dt <= 0:
        return float("nan")
    jerk = np.diff(P, n=3, axis=0) / dt**3  # [T-3, K, 3]
    integral = (np.einsum("tki,tki->tk", jerk, jerk) * dt).sum(axis=0)  # [K]
    length = np.linalg.norm(np.diff(P, axis=0), axis=-1).sum(axis=0)  # [K]
    duration = (len(P) - 1) * dt
    moving = length > 1e-9
    if not moving.any():
        return float("nan")
    return float(np.mean(np.sqrt(0.5 * integral[moving] * duration**5 / length[moving] ** 2)))


def success(fell: bool, error_per_sample: np.ndarray, distance_m: float = SUCCESS_DISTANCE_M) -> bool:
    """ProtoMotions' success: the robot did not fall and its mean keypoint error stayed below
    `distance_m` at every sample."""
    e = np.asarray(error_per_sample, dtype=float)
    return bool(not fell and (e.size == 0 or np.nanmax(e) < distance_m))


class FootContact(NamedTuple):
    sliding_m: float  # sum over feet of the horizontal path of the sole centre while in contact
    max_slip_speed_m_s: float  # fastest horizontal speed of a sole in contact
    penetration_max_m: float  # deepest sole corner below the floor z = 0 while in contact


def foot_contact(corners: np.ndarray, in_contact: np.ndarray, dt: float) -> FootContact:
    """Foot sliding and penetration from sole corners [T, F, C, 3] (world) and contact flags
    [T, F]: a step counts for a foot when the foot touches the floor at both of its ends."""
    c = np.asarray(corners, dtype=float)
    on = np.asarray(in_contact, dtype=bool)
    if len(c) < 2:
        return FootContact(0.0, 0.0, 0.0)
    centre = c[..., :2].mean(axis=2)  # [T, F, 2]
    step = np.linalg.norm(np.diff(centre, axis=0), axis=-1)  # [T-1, F]
    both = on[1:] & on[:-1]
    slide = step[both]
    depth = np.clip(-c[..., 2].min(axis=2), 0.0, None)[on]
    return FootContact(
        float(slide.sum()),
        float(slide.max() / dt) if slide.size else 0.0,
        float(depth.max()) if depth.size else 0.0,
    )
