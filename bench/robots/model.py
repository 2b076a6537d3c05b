"""The Pinocchio models of a robot, both from its URDF.

- full model: free-flyer root (`root_joint`, q = [x y z, qx qy qz qw, joints]) at the pelvis, the
  spec's locked joints removed (frozen at `spec.locked_q`, default 0).
- upper model: FIXED base at the pelvis (the URDF root link, so gravity is -Z in the upright pelvis
  frame), only the upper-body joints; every other joint is frozen at its standing value.
"""

from __future__ import annotations

import fnmatch
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin

from bench.errors import BadInput
from bench.robots.spec import RobotSpec

ROOT_JOINT = "root_joint"


def locked_joint_names(spec: RobotSpec, urdf_joints: list[str]) -> tuple[str, ...]:
    """The URDF joints the spec locks (exact names or fnmatch patterns), in URDF model order."""
    out = []
    for pattern in spec.lock:
        hits = [j for j in urdf_joints if fnmatch.fnmatchcase(j, pattern)]
        if not hits:
            raise BadInput(f"joints.lock: {pattern!r} matches no joint of {spec.model.urdf.name}", spec.path)
        out += hits
    return tuple(j for j in urdf_joints if j in set(out))


def srdf_state(path: Path, state: str) -> dict[str, float]:
    """Joint values of an SRDF `<group_state name=state>` (single-value joints only)."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise BadInput(f"cannot read SRDF: {exc}", path) from exc
    for gs in root.iter("group_state"):
        if gs.get("name") == state:
            values = {}
            for j in gs.iter("joint"):
                parts = (j.get("value") or "").split()
                if len(parts) == 1:
                    values[j.get("name")] = float(parts[0])
            return values
    raise BadInput(f"SRDF has no group_state {state!r}", path)


def build_urdf_model(urdf: Path, free_flyer: bool) -> pin.Model:
    try:
        if free_flyer:
            return pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer(), ROOT_JOINT)
        return pin.buildModelFromUrdf(str(urdf))
    except (RuntimeError, ValueError) as exc:
        raise BadInput(f"pinocchio cannot read the URDF: {exc}", urdf) from exc


def set_joint(model: pin.Model, q: np.ndarray, name: str, value: float) -> None:
    jid = model.getJointId(name)
    if jid >= model.njoints or model.joints[jid].nq != 1:
        raise BadInput(f"{name}: not a one-dof joint of the model")
    q[model.joints[jid].idx_q] = value


def clip_to_limits(model: pin.Model, q: np.ndarray) -> np.ndarray:
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    finite = np.isfinite(lo) & np.isfinite(hi) & (lo <= hi)
    out = q.copy()
    out[finite] = np.clip(q[finite], lo[finite], hi[finite])
    return out


def reduce(model: pin.Model, keep: set[str], q_ref: np.ndarray) -> pin.Model:
    """Lock every one-dof joint not in `keep` at its value in `q_ref`."""
    lock_ids = [
        jid for jid in range(1, model.njoints) if model.names[jid] not in keep and model.names[jid] != ROOT_JOINT
    ]
    if not lock_ids:
        return pin.Model(model)
    return pin.buildReducedModel(model, lock_ids, q_ref)
