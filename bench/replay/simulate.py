"""Open-loop and closed-loop simulation of the replay model, recorded for the metrics.

Open loop (`simulate`, `run_controls`): every control is known in advance and `mujoco.rollout`
runs them in C. Closed loop (`run_policy`): a controller's policy reads the simulated state
at every step and MuJoCo is stepped from Python. Both record the same `Trace`.
Both can stop soon after a fall (`stop_after_fall_s`): every figure is scored up to the fall, so
simulating the robot on the floor costs CPU and changes nothing scored. They then look for the fall
rule of `bench.metrics.fall_check` (the pelvis `FALL_DROP_M` below its start height, or a body
other than a foot on the floor) every `CHUNK_S` and stop `stop_after_fall_s` after its first
sample; every row before the stop is bit-identical to a full run's (the open loop runs
mujoco.rollout chunk by chunk, each from the last state and the solver's warm start).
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

from bench.metrics import fall_check
from bench.replay.model import STATE, ReplayModel

FALL_DROP_M = 0.15  # the pelvis drop that is a fall (bench.replay.score's max_drop_m)
CHUNK_S = 0.25  # simulated seconds between two looks for a fall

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


def run_controls(
    rm: ReplayModel,
    s0: np.ndarray,
    ctrl: np.ndarray,
    q_ref: np.ndarray,
    stop_after_fall_s: float | None = None,
) -> Trace:
    """Open loop: the controls [T, nu] from the full-physics state s0, in C (mujoco.rollout);
    with `stop_after_fall_s`, in chunks, stopping that long after a fall (module docstring)."""
    m, d = rm.model, rm.data
    T = len(ctrl)
    t0 = time.perf_counter()
    states = np.empty((T + 1, rm.state_size))  # row k: the state before step k (T: after the last)
    sd = np.empty((T, m.nsensordata))
    states[0] = s0
    watch = FallWatch(rm, s0, np.inf if stop_after_fall_s is None else stop_after_fall_s)
    chunk = T if stop_after_fall_s is None else max(1, int(round(CHUNK_S / rm.dt)))
    k, warm = 0, None
    while k < watch.end(T):
        n = min(chunk, watch.end(T) - k)
        out = {"state": states[None, k + 1 : k + n + 1], "sensordata": sd[None, k : k + n]}  # written in place
        rollout.rollout(m, d, states[k][None], ctrl[None, k : k + n], initial_warmstart=warm, **out)
        warm = d.qacc_warmstart[None].copy()  # what the next step of one long rollout would start from
        if stop_after_fall_s is not None:
            watch.look(k, states[k : k + n, watch.z_col], sd[k : k + n])
        k += n
    wall = time.perf_counter() - t0
    k = min(k, watch.end(T))  # a look that came after the tail's end: its extra rows go
    return record(rm, states[:k], sd[:k], ctrl[:k], q_ref[:k], wall)


def run_policy(
    rm: ReplayModel,
    s0: np.ndarray,
    policy: Policy,
    q_ref: np.ndarray,
    stop_after_fall_s: float | None = None,
) -> Trace:
    """Closed loop: the controls of `policy(k, qpos, qvel)` at every step k (the policy decides
    how often it recomputes them), len(q_ref) steps from the full-physics state s0; with
    `stop_after_fall_s`, stopping that long after a fall (module docstring)."""
    m, d = rm.model, rm.data
    T = len(q_ref)
    mujoco.mj_setState(m, d, s0, STATE)
    d.qacc_warmstart[:] = 0.0  # as mujoco.rollout starts (the full-physics state leaves it out)
    mujoco.mj_forward(m, d)
    states = np.empty((T, rm.state_size))
    sd = np.empty((T, m.nsensordata))
    ctrl = np.empty((T, m.nu))
    watch = FallWatch(rm, s0, np.inf if stop_after_fall_s is None else stop_after_fall_s)
    chunk = max(1, int(round(CHUNK_S / rm.dt)))
    t0 = time.perf_counter()
    k = 0
    while k < watch.end(T):
        mujoco.mj_getState(m, d, states[k], STATE)
        d.ctrl[:] = ctrl[k] = policy(k, d.qpos.copy(), d.qvel.copy())
        mujoco.mj_step(m, d)
        sd[k] = d.sensordata
        k += 1
        if stop_after_fall_s is not None and (k % chunk == 0 or k == T):
            a = (k - 1) // chunk * chunk
            watch.look(a, states[a:k, watch.z_col], sd[a:k])
    wall = time.perf_counter() - t0
    k = min(k, watch.end(T))  # a look that came after the tail's end: its extra rows go
    return record(rm, states[:k], sd[:k], ctrl[:k], q_ref[:k], wall)


class FallWatch:
    """The fall rule of bench.metrics.fall_check on trace rows as they come, and where the
    simulation may stop (`end`: the trace rows to keep, `stop_after_fall_s` past the fall)."""

    def __init__(self, rm: ReplayModel, s0: np.ndarray, stop_after_fall_s: float):
        self.z_col = rm.qpos_in_state.start + rm.root_qadr + 2  # the pelvis height in a state row
        self.z0 = float(s0[self.z_col])
        self.floor = rm.sensors.floor_wrench.start
        self.feet = rm.sensors.foot_found
        self.tail = stop_after_fall_s / rm.dt
        self.fall_row: int | None = None

    def look(self, k: int, pelvis_z: np.ndarray, sd: np.ndarray) -> None:
        """Trace rows k, k + 1, ...: their pelvis heights and sensor rows."""
        if self.fall_row is not None:
            return
        non_foot = sd[:, self.floor] - sd[:, self.feet].sum(axis=1)
        rows = np.arange(k, k + len(pelvis_z))  # as times: the first fall's "time" is its row
        first = fall_check(rows, pelvis_z, non_foot, z0=self.z0, max_drop_m=FALL_DROP_M).first_fall_time_s
        if first is not None:
            self.fall_row = int(first)

    def end(self, T: int) -> int:
        if self.fall_row is None or not np.isfinite(self.tail):
            return T
        return min(T, self.fall_row + 1 + int(round(self.tail)))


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
