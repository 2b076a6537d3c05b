"""`robots check`: is the MuJoCo robot the Pinocchio robot? Masses, inertias, inverse dynamics.

Conventions converted (Pinocchio free-flyer vs MuJoCo free joint):
- q: Pinocchio [p, qx qy qz qw, joints], MuJoCo [p, qw qx qy qz, joints in its own order];
- velocity: Pinocchio [v, w] both in the pelvis frame; MuJoCo [R v, w] (linear in the world,
  angular in the pelvis frame);
- acceleration: Pinocchio's is d/dt of its body-frame velocity, MuJoCo's is d/dt of qvel, so the
  linear part is R (a + w x v);
- generalized force on the free joint: Pinocchio [f, tau] in the pelvis frame, MuJoCo [R f, tau].
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING, Any, NamedTuple

import mujoco
import numpy as np
import pinocchio as pin

from bench.robots.mjcf import FREE_JOINT
from bench.robots.model import ROOT_JOINT

if TYPE_CHECKING:
    from bench.robots.robot import Robot


class BodyAgreement(NamedTuple):
    max_mass_diff_kg: float
    max_com_diff_m: float
    max_inertia_diff: float  # kg.m^2, rotational inertia about the body's COM, world axes
    worst_body: str  # the Pinocchio joint whose rigid body differs most in mass


def check(robot: Robot, n_states: int = 20, seed: int = 0, standing_s: float = 10.0) -> dict[str, Any]:
    """The CONTRACT `robots check --json` dict (standing: bench.robots.standing)."""
    from bench.robots.standing import stand

    model = robot.mj_model()
    bodies = body_agreement(robot, model)
    id_diff = inverse_dynamics_diff(robot, model, n_states=n_states, seed=seed)
    st = stand(robot, duration_s=standing_s)
    return {
        "robot": robot.name,
        "pinocchio": {"nq": robot.full_model.nq, "nv": robot.full_model.nv, "mass_kg": robot.mass_kg},
        "mujoco": {"nq": model.nq, "nv": model.nv, "mass_kg": float(model.body_mass.sum())},
        "max_body_mass_diff_kg": bodies.max_mass_diff_kg,
        "max_inertia_diff": bodies.max_inertia_diff,
        "inverse_dynamics_max_diff_nm": id_diff,
        "upper_body_joints": list(robot.upper_joint_names),
        "stands_10s": st.stood,
        "standing_zmp_margin_m": st.zmp_margin_m,
    }


def to_mujoco_state(
    robot: Robot, model: mujoco.MjModel, q: np.ndarray, v: np.ndarray, a: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Pinocchio full-model (q, v, a) as MuJoCo (qpos, qvel, qacc)."""
    full = robot.full_model
    R = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
    qpos, qvel = np.zeros(model.nq), np.zeros(model.nv)
    qacc = None if a is None else np.zeros(model.nv)
    fq, fv = int(model.joint(FREE_JOINT).qposadr[0]), int(model.joint(FREE_JOINT).dofadr[0])
    qpos[fq : fq + 3] = q[:3]
    qpos[fq + 3 : fq + 7] = [q[6], q[3], q[4], q[5]]
    qvel[fv : fv + 3] = R @ v[:3]
    qvel[fv + 3 : fv + 6] = v[3:6]
    if qacc is not None:
        qacc[fv : fv + 3] = R @ (a[:3] + np.cross(v[3:6], v[:3]))
        qacc[fv + 3 : fv + 6] = a[3:6]
    for j in robot.joint_names:
        jm = full.joints[full.getJointId(j)]
        mq, mv = int(model.joint(j).qposadr[0]), int(model.joint(j).dofadr[0])
        qpos[mq] = q[jm.idx_q]
        qvel[mv] = v[jm.idx_v]
        if qacc is not None:
            qacc[mv] = a[jm.idx_v]
    return qpos, qvel, qacc


def to_pinocchio_force(robot: Robot, model: mujoco.MjModel, q: np.ndarray, qfrc: np.ndarray) -> np.ndarray:
    """A MuJoCo generalized force [nv] as Pinocchio's tau [nv] at configuration q (Pinocchio)."""
    full = robot.full_model
    R = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
    fv = int(model.joint(FREE_JOINT).dofadr[0])
    tau = np.zeros(full.nv)
    tau[:3] = R.T @ qfrc[fv : fv + 3]
    tau[3:6] = qfrc[fv + 3 : fv + 6]
    for j in robot.joint_names:
        tau[full.joints[full.getJointId(j)].idx_v] = qfrc[int(model.joint(j).dofadr[0])]
    return tau


def random_state(robot: Robot, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    full, lim = robot.full_model, robot.full_limits
    q = pin.neutral(full)
    q[:3] = rng.uniform(-1, 1, 3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    for i, j in enumerate(robot.joint_names):
        q[full.joints[full.getJointId(j)].idx_q] = rng.uniform(lim.q_min[i], lim.q_max[i])
    return q, rng.normal(size=full.nv), rng.normal(size=full.nv) * 3.0


def rigid_dynamics_only(model: mujoco.MjModel) -> mujoco.MjModel:
    """A copy with contacts, limits, equalities, damping, friction loss and armature off."""
    m = copy.deepcopy(model)
    flags = mujoco.mjtDisableBit
    for bit in (
        flags.mjDSBL_CONSTRAINT,
        flags.mjDSBL_CONTACT,
        flags.mjDSBL_LIMIT,
        flags.mjDSBL_EQUALITY,
        flags.mjDSBL_FRICTIONLOSS,
        flags.mjDSBL_SPRING,
        flags.mjDSBL_DAMPER,
        flags.mjDSBL_ACTUATION,
    ):
        m.opt.disableflags |= int(bit)
    m.dof_armature[:] = 0.0
    m.dof_damping[:] = 0.0
    m.dof_frictionloss[:] = 0.0
    return m


def inverse_dynamics_diff(robot: Robot, model: mujoco.MjModel, n_states: int = 20, seed: int = 0) -> float:
    """max |pin.rnea - mj_inverse| (N.m or N) over random states (q, v, a)."""
    m = rigid_dynamics_only(model)
    d = mujoco.MjData(m)
    full = robot.full_model
    pd = full.createData()
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(n_states):
        q, v, a = random_state(robot, rng)
        tau = pin.rnea(full, pd, q, v, a)
        d.qpos[:], d.qvel[:], d.qacc[:] = to_mujoco_state(robot, m, q, v, a)
        mujoco.mj_inverse(m, d)
        worst = max(worst, float(np.abs(to_pinocchio_force(robot, m, q, d.qfrc_inverse) - tau).max()))
    return worst


def body_agreement(robot: Robot, model: mujoco.MjModel, q: np.ndarray | None = None) -> BodyAgreement:
    """Each Pinocchio body (a joint's rigid group: its link, fixed links, locked links) against the
    MuJoCo bodies welded to the same joint, compared in the world at configuration q."""
    full = robot.full_model
    q = robot.standing_q if q is None else q
    pd = full.createData()
    pin.forwardKinematics(full, pd, q)
    d = mujoco.MjData(model)
    d.qpos[:] = to_mujoco_state(robot, model, q, np.zeros(full.nv))[0]
    mujoco.mj_kinematics(model, d)
    groups: dict[str, list[int]] = {}
    for b in range(1, model.nbody):
        c = b
        while model.body_jntnum[c] == 0 and c != 0:
            c = int(model.body_parentid[c])
        name = model.joint(int(model.body_jntadr[c])).name if c != 0 else "universe"
        groups.setdefault(ROOT_JOINT if name == FREE_JOINT else name, []).append(b)
    worst_mass, worst_com, worst_inertia, worst_body = 0.0, 0.0, 0.0, ""
    for jid in range(1, full.njoints):
        name = full.names[jid]
        Y = pd.oMi[jid].act(full.inertias[jid])
        members = groups.pop(name, [])
        mass = float(sum(model.body_mass[b] for b in members))
        if mass > 0:
            com = sum(model.body_mass[b] * d.xipos[b] for b in members) / mass
            inertia = np.zeros((3, 3))
            for b in members:
                Rb = d.ximat[b].reshape(3, 3)
                r = d.xipos[b] - com
                inertia += Rb @ np.diag(model.body_inertia[b]) @ Rb.T
                inertia += model.body_mass[b] * (r @ r * np.eye(3) - np.outer(r, r))
        else:
            com, inertia = np.zeros(3), np.zeros((3, 3))
        dm = abs(mass - Y.mass)
        if dm >= worst_mass:
            worst_mass, worst_body = dm, name
        worst_com = max(worst_com, float(np.abs(com - Y.lever).max()) if Y.mass > 0 else 0.0)
        worst_inertia = max(worst_inertia, float(np.abs(inertia - Y.inertia).max()))
    for name, members in groups.items():  # MuJoCo bodies no Pinocchio joint accounts for
        extra = float(sum(model.body_mass[b] for b in members))
        if extra >= worst_mass:
            worst_mass, worst_body = extra, name
    return BodyAgreement(worst_mass, worst_com, worst_inertia, worst_body)
