"""Open-loop and closed-loop simulation of the replay model, recorded for the metrics.

Open loop (`simulate`, `run_controls`): every control is known in advance and `mujoco.rollout`
runs them in C. Closed loop (`run_policy`): a controller's policy reads the simulated state
at every step and MuJoCo is stepped from Python. Both record the same `Trace`.
MuJoCo computes sensors inside `mj_step` before it integrates, so the sensor row of step k
belongs to the state *before* step k; the recorded states are shifted by one so that row k of
every array is one instant.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, NamedTuple

import mujoco
import numpy as np
from mujoco import rollout

from bench.replay.model import STATE, ReplayModel

if TYPE_CHECKING:
    from bench.replay.controllers import Policy


class Trace(NamedTuple):
    """Row k of every array is the instant t_k = k dt, before step k (sensors and state agree)."""

    times: np.ndarray  # [T]
    qpos: np.ndarray  # [T, nq]
    qvel: np.ndarray  # [T, nv]
    ctrl: np.ndarray  # [T, nu]
    q_ref: np.ndarray  # [T, J]
    tau_demand: np.ndarray  # [T, J] PD + feed-forward, before any clamp (ReplayModel.demanded_torque)
    tau_applied: np.ndarray  # [T, J] after the clamp at the effort limit
    tau_held_demand: np.ndarray  # [T, L] legs
    floor_found: np.ndarray  # [T] robot-floor contacts
    floor_force: np.ndarray  # [T, 3] net robot-floor contact force (world)
    floor_torque: np.ndarray  # [T, 3] about floor_point
    floor_point: np.ndarray  # [T, 3]
    foot_found: np.ndarray  # [T, F]
    all_found: np.ndarray  # [T] every contact
    corners: np.ndarray  # [T, F, C, 3] sole corners in the world
    wall_time_s: float  # the rollout alone
    self_found: np.ndarray | None = None  # [T] robot-robot contacts
    self_dist: np.ndarray | None = None  # [T] signed distance of the deepest one (0 if none)


def simulate(
    rm: ReplayModel,
    qpos0: np.ndarray,
    q_ref: np.ndarray,
    qd_ref: np.ndarray,
    tau_ff: np.ndarray,
    qvel0: np.ndarray | None = None,
    held_ff: np.ndarray | None = None,
    held_ref: tuple[np.ndarray, np.ndarray] | None = None,
) -> Trace:
    """Run the open-loop controls from `qpos0` (at rest unless `qvel0`), one step per row."""
    ctrl = rm.controls(q_ref, qd_ref, tau_ff, held_ff, held_ref)
    return run_controls(rm, rm.initial_state(qpos0, qvel0), ctrl, q_ref)


def run_controls(rm: ReplayModel, s0: np.ndarray, ctrl: np.ndarray, q_ref: np.ndarray) -> Trace:
    """Open loop: the controls [T, nu] from the full-physics state s0, in C (mujoco.rollout)."""
    t0 = time.perf_counter()
    state, sensordata = rollout.rollout(rm.model, rm.data, s0[None], ctrl[None], skip_checks=False)
    wall = time.perf_counter() - t0
    states = np.concatenate([s0[None], state[0, :-1]], axis=0)
    return record(rm, states, sensordata[0], ctrl, q_ref, wall)


def run_policy(rm: ReplayModel, s0: np.ndarray, policy: Policy, q_ref: np.ndarray) -> Trace:
    """Closed loop: the controls of `policy(k, qpos, qvel)` at every step k (the policy decides
    how often it recomputes them), len(q_ref) steps from the full-physics state s0."""
    m, d = rm.model, rm.data
    T = len(q_ref)
    mujoco.mj_setState(m, d, s0, STATE)
    mujoco.mj_forward(m, d)
    states = np.empty((T, rm.state_size))
    sd = np.empty((T, m.nsensordata))
    ctrl = np.empty((T, m.nu))
    t0 = time.perf_counter()
    for k in range(T):
        mujoco.mj_getState(m, d, states[k], STATE)
        d.ctrl[:] = ctrl[k] = policy(k, d.qpos.copy(), d.qvel.copy())
        mujoco.mj_step(m, d)
        sd[k] = d.sensordata
    wall = time.perf_counter() - t0
    return record(rm, states, sd, ctrl, q_ref, wall)


def record(
    rm: ReplayModel, states: np.ndarray, sd: np.ndarray, ctrl: np.ndarray, q_ref: np.ndarray, wall: float
) -> Trace:
    """The Trace of states [T, state] (row k before step k), sensor rows [T, ns] and controls."""
    s = rm.sensors
    qpos, qvel = states[:, rm.qpos_in_state], states[:, rm.qvel_in_state]
    tau_demand = sum(rm.demanded_torque(a, ctrl, qpos, qvel) for a in (rm.act_pos, rm.act_vel, rm.act_ff))
    held_acts = (rm.held_pos, rm.held_vel) + ((rm.held_ff,) if len(rm.held_ff) else ())
    held = sum(rm.demanded_torque(a, ctrl, qpos, qvel) for a in held_acts)
    w = sd[:, s.floor_wrench]
    F = len(rm.foot_ids)
    C = max(rm.n_corners) if rm.n_corners else 0
    if len(set(rm.n_corners)) > 1:
        raise ValueError("every sole needs the same number of corners")
    return Trace(
        times=np.arange(len(ctrl)) * rm.dt,
        qpos=qpos,
        qvel=qvel,
        ctrl=ctrl,
        q_ref=np.asarray(q_ref, dtype=float),
        tau_demand=tau_demand,
        tau_applied=sd[:, s.joint_frc],
        tau_held_demand=held,
        floor_found=w[:, 0].astype(int),
        floor_force=w[:, 1:4],
        floor_torque=w[:, 4:7],
        floor_point=w[:, 7:10],
        foot_found=sd[:, s.foot_found].astype(int),
        all_found=sd[:, s.all_found].astype(int),
        corners=sd[:, s.corners].reshape(len(sd), F, C, 3),
        wall_time_s=wall,
        self_found=sd[:, s.self_contact.start].astype(int),
        self_dist=sd[:, s.self_contact.start + 1].copy(),
    )
