"""The rerun recording of one replay: one .rrd with its default blueprint.

Entities (timeline `time`, seconds from the start of the replay):
  world/floor                      static box
  world/robot/<body>               Transform3D columns (body pose, 50 Hz); its visual meshes are
  world/robot/<body>/mesh<k>       static Mesh3D in the body frame, logged once
  world/human                      static offset (beside the robot) and scale
  world/human/bones                LineStrips3D columns (the mocap skeleton, 50 Hz)
  world/zmp                        Points3D columns (ZMP / centre of pressure on the floor, 100 Hz)
  world/plan_zmp                   Points3D columns (the plan's rigid-body ZMP, robot standing still, 100 Hz)
  world/support                    LineStrips3D columns (support polygon, 50 Hz, only where it changes)
  plots/torque_ratio/<chain>       Scalars: |tau demanded| / tau_max per joint of the chain (200 Hz);
                                   chains: torso_head, left_arm, right_arm (`chains`), one tab each
  plots/q/<chain>/<joint>          Scalars: q simulated and q planned, shoulders and elbows (200 Hz)
  plots/zmp_margin                 Scalars: signed ZMP margin over samples with support, m (200 Hz;
                                   NaN where no foot pushes on the floor)
  plots/zmp_margin/no_support      SeriesPoints: a mark at -0.09 m for each sample without support
  plots/zmp_margin/plan            Scalars: the plan's rigid-body ZMP margin, m (100 Hz)
  plots/self_contact/penetration_mm  Scalars: deepest robot-robot penetration, mm (every contact step,
                                   0 at the plot rate elsewhere); plots/self_contact/over_1mm the line
  events                           TextLog: the motion's start and end, the fall (and why), and where
                                   the simulation stopped after it (bench.replay.simulate), a tab
Everything goes through `rr.send_columns` (one call per entity), never per-frame `rr.log`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from bench import metrics as mt

TIMELINE = "time"
POSE_HZ = 50.0
ZMP_HZ = 100.0
PLOT_HZ = 200.0
HUMAN_OFFSET_Y = -1.0  # m: the human stands beside the robot, on its right


def blueprint(chains: tuple[str, ...] = ("torso_head", "left_arm", "right_arm")) -> rrb.Blueprint:
    """The default layout: the 3-D scene left; right, one tab per chain for the torque ratios and
    for q (a chain's legend fits its plot; 17+ joints in one plot covered half of it), then the ZMP
    margin."""

    legend = rrb.PlotLegend(corner="RightTop")  # short labels (`short_name`), out of the curves' way

    def tabs(root: str, name: str, of: tuple[str, ...], **kw) -> rrb.Tabs:
        views = [
            rrb.TimeSeriesView(origin=f"{root}/{c}", name=f"{name}: {c.replace('_', ' ')}", plot_legend=legend, **kw)
            for c in of
        ]
        return rrb.Tabs(*views)

    arms = tuple(c for c in chains if c != "torso_head") or chains
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="robot, human, ZMP and support polygon"),
            rrb.Vertical(
                # fixed y ranges around what matters (the limit at 1; margins of a few cm): a
                # 40x spike would otherwise flatten the rest
                tabs("plots/torque_ratio", "|tau demanded| / tau_max", chains, axis_y=rrb.ScalarAxis(range=(0.0, 1.5))),
                tabs("plots/q", "q sim vs plan", arms),
                rrb.Tabs(
                    rrb.TimeSeriesView(
                        origin="plots/zmp_margin",
                        name="ZMP margin (m, + inside; marks: no support)",
                        axis_y=rrb.ScalarAxis(range=(-0.1, 0.15)),
                    ),
                    rrb.TimeSeriesView(origin="plots/self_contact", name="self-contact: deepest penetration (mm)"),
                    rrb.TextLogView(origin="events", name="events: motion, fall, stop"),
                ),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=False,
    )


def chains(robot: Any) -> dict[str, list[str]]:
    """The upper-body joints per chain, in `upper_joint_names` order: `left_arm` and `right_arm`
    (a hand's chain minus what the two hands share), `torso_head` (the rest)."""
    model = robot.upper_model
    arm: dict[str, set[str]] = {}
    for side in ("left", "right"):
        f = model.getFrameId(robot.keypoint_frames[f"{side}_hand"])
        arm[side] = {model.names[j] for j in model.supports[model.frames[f].parentJoint] if j > 0}
    shared = arm["left"] & arm["right"]
    out: dict[str, list[str]] = {"torso_head": [], "left_arm": [], "right_arm": []}
    for j in robot.upper_joint_names:
        side = next((s for s in ("left", "right") if j in arm[s] and j not in shared), None)
        out[f"{side}_arm" if side else "torso_head"].append(j)
    return {k: v for k, v in out.items() if v}


def _every(times: np.ndarray, hz: float) -> np.ndarray:
    dt = float(times[1] - times[0]) if len(times) > 1 else 1.0
    return np.arange(0, len(times), max(1, int(round(1.0 / (hz * dt)))))


def _vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # area-weighted face normals
    idx = f.reshape(-1)
    n = np.column_stack([np.bincount(idx, np.repeat(fn[:, k], 3), minlength=len(v)) for k in range(3)])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(norm > 0, norm, 1.0)


def _visual_meshes(model: mujoco.MjModel) -> dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """body id -> [(vertices in the body frame, faces, rgba)] of its visual mesh geoms (collision
    meshes where a body has no visual one)."""
    out: dict[int, list] = {}
    mesh = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH and model.geom_bodyid[g]]
    visual = {g for g in mesh if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0}
    visual_bodies = {int(model.geom_bodyid[g]) for g in visual}
    for g in mesh:
        body = int(model.geom_bodyid[g])
        if body in visual_bodies and g not in visual:
            continue  # a collision mesh where the body has a visual one
        mid = int(model.geom_dataid[g])
        va, vn = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        fa, fnum = model.mesh_faceadr[mid], model.mesh_facenum[mid]
        v = model.mesh_vert[va : va + vn].astype(float)
        f = model.mesh_face[fa : fa + fnum].astype(np.uint32)
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, model.geom_quat[g])
        v = v @ R.reshape(3, 3).T + model.geom_pos[g]
        mat = int(model.geom_matid[g])
        rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
        out.setdefault(body, []).append((v, f, rgba))
    return out


_MESH_CACHE: dict[int, tuple[mujoco.MjModel, dict[int, list[rr.Mesh3D]]]] = {}


def _mesh_archetypes(model: mujoco.MjModel) -> dict[int, list[rr.Mesh3D]]:
    """The robot's meshes as rerun archetypes, built once per model (a benchmark logs many runs)."""
    hit = _MESH_CACHE.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    out = {
        b: [
            rr.Mesh3D(
                vertex_positions=v.astype(np.float32),
                triangle_indices=f,
                vertex_normals=_vertex_normals(v, f).astype(np.float32),
                albedo_factor=(np.clip(rgba, 0, 1) * 255).astype(np.uint8),
            )
            for v, f, rgba in parts
        ]
        for b, parts in _visual_meshes(model).items()
    }
    _MESH_CACHE[id(model)] = (model, out)
    return out


def _quat_xyzw(wxyz: np.ndarray) -> np.ndarray:
    return np.concatenate([wxyz[..., 1:], wxyz[..., :1]], axis=-1)


def _arm_joints(robot: Any) -> list[str]:
    """Shoulder and elbow joints: the first four joints of each hand's chain that the two hands
    do not share (the torso or waist joints are shared)."""
    model = robot.upper_model
    chains = []
    for hand in ("left_hand", "right_hand"):
        f = model.getFrameId(robot.keypoint_frames[hand])
        chains.append([model.names[j] for j in model.supports[model.frames[f].parentJoint] if j > 0])
    shared = set(chains[0]) & set(chains[1])
    return [j for chain in chains for j in [n for n in chain if n not in shared][:4]]


def write_replay(
    path: str | Path,
    robot: Any,
    rm: Any,
    series: Any,
    *,
    human: Any = None,
    motion: Any = None,
) -> Path:
    """Write the recording of a replay (bench.replay.ReplaySeries) to `path` (.rrd)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(application_id="mimicbench", recording_id=f"replay-{robot.name}-{path.stem}")
    rec.save(path, default_blueprint=blueprint(tuple(chains(robot))))
    try:
        _log_scene(rec, robot, rm, series)
        if human is not None:
            _log_human(rec, robot, series, human, motion)
        _log_plots(rec, robot, series)
    finally:
        rec.flush()
        rec.disconnect()
    return path


def _time(times: np.ndarray) -> rr.TimeColumn:
    return rr.TimeColumn(TIMELINE, duration=np.asarray(times, dtype=float))


def _log_scene(rec: rr.RecordingStream, robot: Any, rm: Any, series: Any) -> None:
    model = rm.model
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(
        "world/floor",
        rr.Boxes3D(centers=[[0.0, -0.5, -0.005]], half_sizes=[[1.5, 1.5, 0.005]], colors=[[200, 200, 200, 120]]),
        static=True,
    )
    meshes = _mesh_archetypes(model)
    bodies = sorted(meshes)
    for b in bodies:
        name = model.body(b).name
        for k, mesh in enumerate(meshes[b]):
            rec.log(f"world/robot/{name}/mesh{k}", mesh, static=True)
    # body poses at POSE_HZ from the recorded states
    rows = _every(series.times, POSE_HZ)
    data = mujoco.MjData(model)
    pos = np.empty((len(rows), len(bodies), 3))
    quat = np.empty((len(rows), len(bodies), 4))
    for i, r in enumerate(rows):
        data.qpos[:] = series.qpos[r]
        mujoco.mj_kinematics(model, data)
        pos[i] = data.xpos[bodies]
        quat[i] = data.xquat[bodies]
    t = _time(series.times[rows])
    for j, b in enumerate(bodies):
        rec.send_columns(
            f"world/robot/{model.body(b).name}",
            indexes=[t],
            columns=rr.Transform3D.columns(translation=pos[:, j], quaternion=_quat_xyzw(quat[:, j])),
        )
    # ZMP on the floor (where defined) and the support polygon
    zr = _every(series.times, ZMP_HZ)
    zmp = series.zmp_xy[zr]
    ok = np.all(np.isfinite(zmp), axis=1)
    if ok.any():
        pts = np.column_stack([zmp[ok], np.full(ok.sum(), 0.002)])
        margin = series.zmp_margin_m[zr][ok]
        colors = np.where((margin >= 0)[:, None], [[40, 180, 60, 255]], [[220, 40, 40, 255]]).astype(np.uint8)
        rec.send_columns(
            "world/zmp",
            indexes=[_time(series.times[zr][ok])],
            columns=rr.Points3D.columns(positions=pts, colors=colors, radii=np.full(len(pts), 0.02, np.float32)),
        )
    if series.plan_zmp_xy is not None and len(series.plan_zmp_xy):
        pz = np.column_stack([series.plan_zmp_xy, np.full(len(series.plan_zmp_xy), 0.003)])
        keep = np.all(np.isfinite(pz), axis=1) & (np.abs(pz[:, :2]).max(axis=1) < 10.0)  # off the floor: not drawn
        rec.log("world/plan_zmp", rr.Points3D.from_fields(colors=[[150, 60, 200, 255]], radii=[0.012]), static=True)
        if keep.any():
            rec.send_columns(
                "world/plan_zmp",
                indexes=[_time(series.plan_zmp_times[keep])],
                columns=rr.Points3D.columns(positions=pz[keep]),
            )
    strips, lengths = [], []
    polys = _support_polygons(series.corners_xy[rows], series.foot_contact[rows])
    # only where the polygon changes: the viewer shows the latest one (most rows repeat it)
    changed = [i for i, poly in enumerate(polys) if i == 0 or poly is not polys[i - 1]]
    for poly in (polys[i] for i in changed):
        if len(poly):
            loop = np.vstack([poly, poly[:1]])
            strips.append(np.column_stack([loop, np.full(len(loop), 0.001)]))
            lengths.append(1)
        else:
            lengths.append(0)
    if strips:
        rec.log("world/support", rr.LineStrips3D.from_fields(colors=[[30, 110, 230, 255]]), static=True)
        rec.send_columns(
            "world/support",
            indexes=[_time(series.times[rows][changed])],
            columns=rr.LineStrips3D.columns(strips=strips).partition(lengths),
        )


def _support_polygons(corners_xy: np.ndarray, feet: np.ndarray, quantum_m: float = 2e-3) -> list[np.ndarray]:
    """Support polygon of each row; rows whose feet and corners (to `quantum_m`) agree share one."""
    T = len(corners_xy)
    grid = np.round(corners_xy / quantum_m).astype(np.int64)
    grid[~feet] = 0
    key = np.concatenate([feet.astype(np.int64), grid.reshape(T, -1)], axis=1)
    first, inverse = mt.unique_rows(key)
    polys = [mt.support_polygon(corners_xy[t][feet[t]].reshape(-1, 2)) for t in first]
    return [polys[i] for i in inverse]


def _log_human(rec: rr.RecordingStream, robot: Any, series: Any, human: Any, motion: Any) -> None:
    """The mocap skeleton, scaled to the robot's pelvis height, beside the robot, on the replay's
    clock: human frame n plays when the motion plays it (`motion.frame_times[n]`)."""
    P = np.asarray(human.positions, dtype=float)  # [T, J, 3]
    parents = np.asarray(human.parents)
    try:
        pelvis_h = float(human.position("pelvis")[0, 2])
    except Exception:  # noqa: BLE001 - no canonical pelvis: use the root
        pelvis_h = float(P[0, int(np.flatnonzero(parents < 0)[0]), 2])
    scale = float(robot.standing_q[2]) / pelvis_h if pelvis_h > 0 else 1.0
    times = np.asarray(human.times, dtype=float)
    if motion is not None and len(motion.frame_times) == len(times):
        times = np.asarray(motion.frame_times, dtype=float) - motion.t_start
    times = times + series.settle_s
    step = max(1, int(round(len(times) / max(times[-1] - times[0], 1e-9) / POSE_HZ)))
    rows = np.arange(0, len(times), step)
    child = np.flatnonzero(parents >= 0)
    seg = np.stack([P[rows][:, parents[child]], P[rows][:, child]], axis=2)  # [N, B, 2, 3]
    rec.log(
        "world/human",
        rr.Transform3D(translation=[0.0, HUMAN_OFFSET_Y, 0.0], scale=scale),
        static=True,
    )
    rec.log("world/human/bones", rr.LineStrips3D.from_fields(colors=[[230, 140, 20, 255]]), static=True)
    rec.send_columns(
        "world/human/bones",
        indexes=[_time(times[rows])],
        columns=rr.LineStrips3D.columns(strips=seg.reshape(-1, 2, 3).astype(np.float32)).partition(
            [len(child)] * len(rows)
        ),
    )


def short_name(joint: str) -> str:
    """A legend label: the joint name without `_joint` and the side its tab already says
    (`left_elbow_joint` -> `elbow`, `arm_right_4_joint` -> `arm 4`)."""
    out = joint.removesuffix("_joint")
    for side in ("left", "right"):
        out = out.replace(f"{side}_", "").replace(f"_{side}", "")
    return out.replace("_", " ")


def _log_plots(rec: rr.RecordingStream, robot: Any, series: Any) -> None:
    rows = _every(series.times, PLOT_HZ)
    t = _time(series.times[rows])
    names = list(series.joint_names)
    ratio = np.abs(series.tau_demand[rows]) / series.tau_limit
    ends = _time(series.times[[0, -1]])
    arm_joints = set(_arm_joints(robot))
    for chain, joints in chains(robot).items():
        cols = [names.index(j) for j in joints if j in names]
        if not cols:
            continue
        root = f"plots/torque_ratio/{chain}"
        rec.log(root, rr.SeriesLines(names=[short_name(names[k]) for k in cols]), static=True)
        rec.send_columns(
            root,
            indexes=[t],
            columns=rr.Scalars.columns(scalars=ratio[:, cols].reshape(-1)).partition([len(cols)] * len(rows)),
        )
        rec.log(f"{root}/limit", rr.SeriesLines(names=["limit"], colors=[[0, 0, 0]]), static=True)
        rec.send_columns(f"{root}/limit", indexes=[ends], columns=rr.Scalars.columns(scalars=[1.0, 1.0]))
        for k in cols:
            j = names[k]
            if j not in arm_joints:
                continue
            both = np.column_stack([series.q[rows, k], series.q_ref[rows, k]])
            label = short_name(j)
            rec.log(f"plots/q/{chain}/{j}", rr.SeriesLines(names=[f"{label} sim", f"{label} plan"]), static=True)
            rec.send_columns(
                f"plots/q/{chain}/{j}",
                indexes=[t],
                columns=rr.Scalars.columns(scalars=both.reshape(-1)).partition([2] * len(rows)),
            )
    _log_margins(rec, series, rows)
    _log_self_contact(rec, series)
    _log_events(rec, series)


def event_lines(series: Any) -> list[tuple[float, str, str]]:
    """(time s, level, text) of the replay's events: the motion's start and end, the fall, the stop."""
    end = float(series.times[-1])
    out = [(float(series.settle_s), "INFO", "motion starts")]
    if series.settle_s + series.motion_s <= end:
        out.append((float(series.settle_s + series.motion_s), "INFO", "motion ends"))
    fall = getattr(series, "fall_s", None)
    if fall is not None:
        reason = getattr(series, "fall_reason", "")
        out.append((float(fall), "WARN", f"fell ({reason}): every figure is scored up to here" if reason else "fell"))
    if getattr(series, "stopped_after_fall", False) and fall is not None:
        out.append((end, "WARN", f"simulation stopped {end - fall:.2f} s after the fall"))
    return sorted(out, key=lambda e: e[0])


def _log_events(rec: rr.RecordingStream, series: Any) -> None:
    events = event_lines(series)
    rec.send_columns(
        "events",
        indexes=[_time([t for t, _, _ in events])],
        columns=rr.TextLog.columns(text=[e[2] for e in events], level=[e[1] for e in events]),
    )


def _log_self_contact(rec: rr.RecordingStream, series: Any) -> None:
    """The deepest robot-robot penetration over time (mm, every step with a contact, 0 elsewhere at
    the plot rate) and the 1 mm line the tables count steps over."""
    pen = getattr(series, "self_penetration_m", None)
    if pen is None:
        return
    rows = np.union1d(_every(series.times, PLOT_HZ), np.flatnonzero(pen > 0))
    rec.log(
        "plots/self_contact/penetration_mm",
        rr.SeriesLines(names=["deepest robot-robot penetration (mm)"], colors=[[200, 40, 40]]),
        static=True,
    )
    rec.send_columns(
        "plots/self_contact/penetration_mm",
        indexes=[_time(series.times[rows])],
        columns=rr.Scalars.columns(scalars=1000.0 * pen[rows]),
    )
    rec.log("plots/self_contact/over_1mm", rr.SeriesLines(names=["1 mm"], colors=[[0, 0, 0]]), static=True)
    ends = _time(series.times[[0, -1]])
    rec.send_columns("plots/self_contact/over_1mm", indexes=[ends], columns=rr.Scalars.columns(scalars=[1.0, 1.0]))


def _log_margins(rec: rr.RecordingStream, series: Any, rows: np.ndarray) -> None:
    """The measured margin (NaN where there is no support: a gap, never the -1 m sentinel), a
    mark at the bottom of the plot for each sample without support, and the plan's margin."""
    margin = series.zmp_margin_m[rows]
    scored = series.times[rows] >= series.settle_s
    rec.log("plots/zmp_margin", rr.SeriesLines(names=["ZMP margin (measured)"], colors=[[40, 160, 60]]), static=True)
    if scored.any():
        rec.send_columns(
            "plots/zmp_margin",
            indexes=[_time(series.times[rows][scored])],
            columns=rr.Scalars.columns(scalars=margin[scored]),
        )
    gaps = scored & ~np.isfinite(margin)
    if gaps.any():
        rec.log(
            "plots/zmp_margin/no_support",
            rr.SeriesPoints(names=["no support (no foot pushing)"], colors=[[220, 40, 40]], marker_sizes=[3.0]),
            static=True,
        )
        rec.send_columns(
            "plots/zmp_margin/no_support",
            indexes=[_time(series.times[rows][gaps])],
            columns=rr.Scalars.columns(scalars=np.full(int(gaps.sum()), -0.09)),
        )
    if series.plan_zmp_margin_m is not None and len(series.plan_zmp_margin_m):
        pm = np.clip(series.plan_zmp_margin_m, -1.0, None)  # a plan 80 m out would flatten the plot
        rec.log(
            "plots/zmp_margin/plan",
            rr.SeriesLines(names=["plan's rigid-body ZMP margin (clipped at -1 m)"], colors=[[150, 60, 200]]),
            static=True,
        )
        rec.send_columns(
            "plots/zmp_margin/plan", indexes=[_time(series.plan_zmp_times)], columns=rr.Scalars.columns(scalars=pm)
        )
