"""`Robot`: one robot built from its TOML spec and its URDF (Pinocchio now, MuJoCo on demand)."""

from __future__ import annotations

import copy
import functools
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from bench.errors import BadInput
from bench.names import check_name, is_name
from bench.paths import robots_dir
from bench.problem import Limits
from bench.robots import model as pm
from bench.robots.spec import RobotSpec, load_spec

if TYPE_CHECKING:
    import mujoco

    from bench.robots.mjcf import MjLayout


class Robot:
    """A robot, the same one in Pinocchio and in MuJoCo.

    Pinocchio (built at load):
      `full_model` free-flyer (`root_joint`, q = [x y z, qx qy qz qw (xyzw), joints]), locked joints
      removed; `upper_model` fixed base at the pelvis, joints = `upper_joint_names` (in that order).
      `joint_names` every actuated joint in `full_model` order (legs and upper body);
      `leg_joint_names` those not in the upper body.
    Postures: `upper_rest_q` [J] (upper_model order), `standing_q` [full_model.nq] (legs at the
      standing posture, upper body at rest, pelvis upright at x = y = 0, lowest sole corner at z = 0).
    Limits: `limits` (upper body, overrides applied), `full_limits` (every actuated joint, in
      `joint_names` order).
    Frames: `keypoint_frames` {"head", "right_hand", "left_hand"} -> frame name (valid in both
      Pinocchio models); `pelvis` the root link (MuJoCo body of the same name).
    Soles: `soles` tuple of spec.Sole (name, body = link name, corners in the link frame);
      `sole_corners(name)` -> [K, 3] array; `foot_bodies` the link names.
    Gains: `kp`, `kd` {joint name: gain} for every actuated joint (N.m/rad, N.m.s/rad).
    Passive joint terms: `joint_damping`, `joint_friction` {joint: URDF value};
      `joint_damping_in_replay` (bool) says whether the MuJoCo model keeps them (if False, MuJoCo
      joints have no damping/frictionloss, so simulated and planned (RNEA) torques are the same
      rigid-body torques).
    MuJoCo (compiled on first use): `mj_model()` a fresh MjModel per call; `mj` the MjLayout
      (addresses, actuator ids, foot bodies, sole geoms, standing qpos in MuJoCo order with wxyz
      quaternion, adjacent body pairs; see bench/robots/mjcf.py); `mj_joint_names` actuated joints
      in MuJoCo qpos order.
    """

    def __init__(self, spec: RobotSpec):
        self.spec = spec
        self.name = spec.name
        self.urdf_path: Path = spec.model.urdf
        self.srdf_path: Path | None = spec.model.srdf
        self.pelvis = spec.model.pelvis
        raw = pm.build_urdf_model(self.urdf_path, free_flyer=True)
        urdf_joints = list(raw.names)[2:]
        for jid in range(2, raw.njoints):
            if raw.joints[jid].nq != 1 or raw.joints[jid].nv != 1:
                raise BadInput(f"joint {raw.names[jid]}: only one-dof joints are supported", self.urdf_path)
        pelvis_id = raw.getFrameId(self.pelvis) if raw.existFrame(self.pelvis) else None
        if pelvis_id is None or raw.frames[pelvis_id].parentJoint != 1:
            raise BadInput(f"model.pelvis: {self.pelvis!r} is not the URDF root link", spec.path)
        self.locked_joint_names = pm.locked_joint_names(spec, urdf_joints)
        self.locked_q = {j: float(spec.locked_q.get(j, 0.0)) for j in self.locked_joint_names}
        for j in spec.locked_q:
            if j not in self.locked_q:
                raise BadInput(f"joints.locked_q: {j!r} is not a locked joint", spec.path)
        q_raw = pin.neutral(raw)
        for j, v in self.locked_q.items():
            pm.set_joint(raw, q_raw, j, v)
        actuated = [j for j in urdf_joints if j not in self.locked_q]
        self.full_model = pm.reduce(raw, set(actuated), q_raw)
        self.joint_names = tuple(self.full_model.names[2:])
        unknown = [j for j in spec.upper_body if j not in self.joint_names]
        if unknown:
            raise BadInput(f"joints.upper_body: not actuated joints of the URDF: {unknown}", spec.path)
        upper = set(spec.upper_body)
        self.leg_joint_names = tuple(j for j in self.joint_names if j not in upper)

        standing = self._posture(spec)
        self.standing_q = self._place_on_floor(standing)

        fixed = pm.build_urdf_model(self.urdf_path, free_flyer=False)
        q_fixed = pin.neutral(fixed)
        for j in list(fixed.names)[1:]:
            pm.set_joint(fixed, q_fixed, j, self.locked_q[j] if j in self.locked_q else standing[j])
        self.upper_model = pm.reduce(fixed, upper, q_fixed)
        self.upper_joint_names = tuple(self.upper_model.names[1:])
        self.upper_rest_q = np.array([standing[j] for j in self.upper_joint_names])

        self.keypoint_frames = dict(spec.keypoints)
        for key, frame in self.keypoint_frames.items():
            for m in (self.upper_model, self.full_model):
                if not m.existFrame(frame):
                    raise BadInput(f"keypoints.{key}: no frame {frame!r} in the model", spec.path)
        self.soles = spec.soles
        self.foot_bodies = tuple(s.body for s in spec.soles)
        for s in spec.soles:
            if not self.full_model.existFrame(s.body):
                raise BadInput(f"soles: no link {s.body!r} in the URDF", spec.path)

        for j in spec.limits:
            if j not in self.joint_names:
                raise BadInput(f"limits.{j}: not an actuated joint", spec.path)
        self.full_limits = self._limits(self.full_model, self.joint_names)
        self.limits = self._limits(self.upper_model, self.upper_joint_names)
        # the models carry the same limits as `limits` / `full_limits` (overrides included)
        for model, names, lim in (
            (self.full_model, self.joint_names, self.full_limits),
            (self.upper_model, self.upper_joint_names, self.limits),
        ):
            for i, j in enumerate(names):
                jm = model.joints[model.getJointId(j)]
                model.lowerPositionLimit[jm.idx_q] = lim.q_min[i]
                model.upperPositionLimit[jm.idx_q] = lim.q_max[i]
                model.velocityLimit[jm.idx_v] = lim.qd_max[i]
                model.effortLimit[jm.idx_v] = lim.tau_max[i]
        self.kp, self.kd = self._gains()
        self.joint_damping = self._per_joint(self.full_model.damping)
        self.joint_friction = self._per_joint(self.full_model.friction)
        self.joint_damping_in_replay = spec.mujoco.keep_joint_damping
        self.mass_kg = float(pin.computeTotalMass(self.full_model))

    # --- postures -------------------------------------------------------------------------
    def _posture(self, spec: RobotSpec) -> dict[str, float]:
        """Joint values: SRDF state, then the TOML's [standing.joints] (legs) and [rest] (upper)."""
        upper = set(spec.upper_body)
        for j in spec.standing:
            if j not in self.leg_joint_names:
                raise BadInput(f"standing.joints.{j}: not a leg (non-upper-body) actuated joint", spec.path)
        for j in spec.rest:
            if j not in upper:
                raise BadInput(f"rest.{j}: not an upper-body joint", spec.path)
        values: dict[str, float] = {}
        if spec.srdf_state is not None:
            if self.srdf_path is None:
                raise BadInput("standing.srdf_state given but model.srdf is not", spec.path)
            state = pm.srdf_state(self.srdf_path, spec.srdf_state)
            values.update({j: v for j, v in state.items() if j in self.joint_names})
        values.update(spec.standing)
        values.update(spec.rest)
        m = self.full_model
        q = pin.neutral(m)
        for j in self.joint_names:
            pm.set_joint(m, q, j, values.get(j, 0.0))
        clipped = pm.clip_to_limits(m, q)
        out = {}
        for j in self.joint_names:
            idx = m.joints[m.getJointId(j)].idx_q
            if j in values and abs(clipped[idx] - q[idx]) > 1e-9:
                lo, hi = m.lowerPositionLimit[idx], m.upperPositionLimit[idx]
                raise BadInput(f"{j} = {q[idx]:.4f} is outside its limits [{lo:.4f}, {hi:.4f}]", spec.path)
            out[j] = float(clipped[idx])
        return out

    def _place_on_floor(self, values: dict[str, float]) -> np.ndarray:
        m = self.full_model
        q = pin.neutral(m)
        for j, v in values.items():
            pm.set_joint(m, q, j, v)
        q[2] = 0.0
        corners = self.sole_points_world(q)
        q[2] = -float(corners[:, 2].min())
        return q

    def sole_points_world(self, q: np.ndarray) -> np.ndarray:
        """Every sole corner in the world at full_model configuration q, [sum K, 3]."""
        m = self.full_model
        d = m.createData()
        pin.framesForwardKinematics(m, d, q)
        pts = []
        for s in self.spec.soles:
            M = d.oMf[m.getFrameId(s.body)]
            pts += [M.act(np.array(c)) for c in s.corners]
        return np.array(pts)

    def sole_corners(self, name: str) -> np.ndarray:
        """The corners [K, 3] of sole `name` in its body frame."""
        for s in self.soles:
            if s.name == name:
                return np.array(s.corners)
        raise KeyError(name)

    # --- limits and gains ---------------------------------------------------------------
    def _limits(self, model: pin.Model, names: tuple[str, ...]) -> Limits:
        idx_q = [model.joints[model.getJointId(j)].idx_q for j in names]
        idx_v = [model.joints[model.getJointId(j)].idx_v for j in names]
        lim = {
            "q_min": model.lowerPositionLimit[idx_q].copy(),
            "q_max": model.upperPositionLimit[idx_q].copy(),
            "qd_max": model.velocityLimit[idx_v].copy(),
            "tau_max": model.effortLimit[idx_v].copy(),
        }
        for i, j in enumerate(names):
            override = self.spec.limits.get(j)
            if override is not None:
                for key in lim:
                    value = getattr(override, key)
                    if value is not None:
                        lim[key][i] = value
        for i, j in enumerate(names):
            if not (lim["q_min"][i] < lim["q_max"][i]) or lim["qd_max"][i] <= 0 or lim["tau_max"][i] <= 0:
                raise BadInput(
                    f"{j}: needs limits q_min < q_max, velocity > 0, effort > 0 (URDF <limit> or [limits.{j}])",
                    self.spec.path,
                )
        return Limits(**lim)

    def _gains(self) -> tuple[dict[str, float], dict[str, float]]:
        g = self.spec.gains
        for j in [*g.kp, *g.kd]:
            if j not in self.joint_names:
                raise BadInput(f"gains: {j!r} is not an actuated joint", self.spec.path)
        effort = dict(zip(self.joint_names, self.full_limits.tau_max, strict=True))
        legs = set(self.leg_joint_names)

        def rule(j: str, per_effort: float, legs_per_effort: float | None) -> float:
            return (legs_per_effort if j in legs and legs_per_effort is not None else per_effort) * effort[j]

        kp = {j: float(g.kp.get(j, rule(j, g.kp_per_effort, g.legs_kp_per_effort))) for j in self.joint_names}
        kd = {j: float(g.kd.get(j, rule(j, g.kd_per_effort, g.legs_kd_per_effort))) for j in self.joint_names}
        return kp, kd

    def _per_joint(self, values: np.ndarray) -> dict[str, float]:
        m = self.full_model
        return {j: float(values[m.joints[m.getJointId(j)].idx_v]) for j in self.joint_names}

    @property
    def effort(self) -> dict[str, float]:
        """Effort limit (N.m) of every actuated joint, overrides applied."""
        return dict(zip(self.joint_names, map(float, self.full_limits.tau_max), strict=True))

    # --- MuJoCo -------------------------------------------------------------------------
    @functools.cached_property
    def _mj_compiled(self) -> tuple[mujoco.MjSpec, mujoco.MjModel, MjLayout]:
        from bench.mujoco_log import route_warnings
        from bench.robots import mjcf

        route_warnings()  # MuJoCo's warnings to stderr, not MUJOCO_LOG.TXT in the cwd
        return mjcf.build(self)

    def mj_model(self) -> mujoco.MjModel:
        """A fresh copy of the compiled MuJoCo model (free joint, floor, 1 kHz, implicitfast)."""
        return copy.deepcopy(self._mj_compiled[1])

    def mj_spec(self) -> mujoco.MjSpec:
        """A fresh copy of the MjSpec `mj_model()` is compiled from (add sensors, then compile).

        Adding elements (sensors, sites) keeps every id in `mj` valid; deleting or adding bodies,
        joints or actuators does not.
        """
        return self._mj_compiled[0].copy()

    @property
    def mj(self) -> MjLayout:
        """Addresses and ids in `mj_model()` (see bench.robots.mjcf.MjLayout)."""
        return self._mj_compiled[2]

    @property
    def mj_joint_names(self) -> tuple[str, ...]:
        """Actuated joints in MuJoCo qpos order (after the free joint)."""
        return self.mj.joint_names

    def __reduce__(self) -> tuple:
        # pickled by reference (worker processes rebuild it from the TOML, and cache it)
        return (load_robot, (self.spec.path,))

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, {len(self.joint_names)} joints, {len(self.upper_joint_names)} upper body)"


def robot_names() -> list[str]:
    """Every robot: one `<name>.toml` in robots_dir() (a folder that must exist)."""
    folder = robots_dir()
    if not folder.is_dir():
        raise BadInput("the robot folder does not exist (check $MIMICBENCH_ROBOTS)", folder)
    return sorted(p.stem for p in folder.glob("*.toml") if is_name(p.stem))


def load_robot(name: str | Path) -> Robot:
    """The robot `name` (robots_dir()/name.toml, a plain name: bench.names) or the TOML at a
    `Path`; cached per process."""
    path = name if isinstance(name, Path) else robots_dir() / f"{check_name('robot name', name)}.toml"
    if not path.is_file():
        raise BadInput(f"unknown robot {str(name)!r} (known: {', '.join(robot_names()) or 'none'})")
    return _load(path.resolve(), path.stat().st_mtime_ns)


@functools.cache
def _load(path: Path, mtime_ns: int) -> Robot:
    from bench.reference import warn_unreachable_tpose

    robot = Robot(load_spec(path))
    warn_unreachable_tpose(robot)
    return robot
