"""The replay stops soon after a fall (bench.replay.simulate): the rows it keeps are a full run's,
bit for bit, and every figure but those over the whole replay is the same with and without it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.replay import ReplayModel, replay, run_controls, run_policy
from bench.replay.simulate import CHUNK_S, FALL_DROP_M
from bench.results import is_timing
from tests.replay_models import box_layout, box_robot_spec, standing_qpos

# over the whole simulated replay, so they may differ when it stops after a fall (the robot lying on
# the floor is no longer simulated): the simulated length, the deepest pelvis drop, whether a body
# ever touched the floor, the centre of mass at the last sample; `stopped_after_fall` says which
WHOLE_REPLAY = ("sim_time_s", "pelvis_drop_m", "non_foot_floor_contact", "end_com_margin_m", "stopped_after_fall")


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _box(push: float):
    rm = ReplayModel(box_robot_spec(arm_effort=50.0, arm_len=0.25), box_layout())
    T = 3000
    ff = -2.0 * 9.81 * 0.25
    ctrl = rm.controls(np.zeros((T, 1)), np.zeros((T, 1)), np.full((T, 1), ff))
    qvel0 = np.zeros(rm.model.nv)
    qvel0[1] = push  # sideways, m/s
    return rm, rm.initial_state(standing_qpos(0.0), qvel0), ctrl


def _first_fall(tr) -> int:
    drop = tr.qpos[0, 2] - tr.qpos[:, 2]
    bad = (drop > FALL_DROP_M) | (tr.floor_found - tr.foot_found.sum(axis=1) > 0)
    return int(np.argmax(bad)) if bad.any() else -1


def _assert_prefix(short, full) -> None:
    for name in short._fields:
        a, b = getattr(short, name), getattr(full, name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b[: len(a)], err_msg=name)


def test_open_loop_stops_half_a_second_after_the_fall_with_the_full_runs_rows():
    rm, s0, ctrl = _box(push=2.0)
    full = run_controls(rm, s0, ctrl, np.zeros((len(ctrl), 1)))
    short = run_controls(rm, s0, ctrl, np.zeros((len(ctrl), 1)), stop_after_fall_s=0.5)
    fall = _first_fall(full)
    assert 0 < fall < 1000  # the push tips it over within a second
    assert len(short.times) == fall + 1 + 500
    _assert_prefix(short, full)


def test_open_loop_without_a_fall_runs_to_the_end_in_chunks_bit_for_bit():
    rm, s0, ctrl = _box(push=0.0)
    full = run_controls(rm, s0, ctrl, np.zeros((len(ctrl), 1)))
    chunked = run_controls(rm, s0, ctrl, np.zeros((len(ctrl), 1)), stop_after_fall_s=0.5)
    assert _first_fall(full) == -1
    assert len(chunked.times) == len(full.times) > 10 * CHUNK_S / rm.dt
    _assert_prefix(chunked, full)


class _Replaying:
    """A closed-loop policy that plays given controls (what an open-loop run would apply)."""

    period_steps = 1

    def __init__(self, ctrl: np.ndarray):
        self.ctrl, self.calls = ctrl, 0

    def __call__(self, k: int, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        self.calls += 1
        return self.ctrl[k]

    def figures(self) -> dict:
        return {}


def test_a_tail_that_ends_before_the_look_keeps_just_the_tail():
    rm, s0, ctrl = _box(push=2.0)
    q_ref = np.zeros((len(ctrl), 1))
    full = run_controls(rm, s0, ctrl, q_ref)
    fall, chunk = _first_fall(full), int(round(CHUNK_S / rm.dt))
    assert fall % chunk < chunk - 6  # the fall is seen at the look after fall + 1 + 5
    for short in (
        run_controls(rm, s0, ctrl, q_ref, stop_after_fall_s=0.005),
        run_policy(rm, s0, _Replaying(ctrl), q_ref, stop_after_fall_s=0.005),
    ):
        assert len(short.times) == fall + 1 + 5
        _assert_prefix(short, full)


def test_closed_loop_stops_after_the_fall_and_keeps_the_full_runs_rows():
    rm, s0, ctrl = _box(push=2.0)
    q_ref = np.zeros((len(ctrl), 1))
    full = run_policy(rm, s0, _Replaying(ctrl), q_ref)
    _assert_prefix(full, run_controls(rm, s0, ctrl, q_ref))  # stepping from Python is the rollout
    policy = _Replaying(ctrl)
    short = run_policy(rm, s0, policy, q_ref, stop_after_fall_s=0.2)
    fall = _first_fall(full)
    # it looks every chunk, so it may step past fall + tail up to the next look; those rows go
    end = fall + 1 + 200
    chunk = int(round(CHUNK_S / rm.dt))
    assert len(short.times) == end
    assert end <= policy.calls < end + chunk < len(ctrl)
    _assert_prefix(short, full)


@pytest.fixture(scope="module")
def g1():
    from bench.robots import load_robot

    return load_robot("g1")


def _swing(robot, seconds: float):
    from bench.motion import Motion

    times = np.linspace(0.0, seconds, int(seconds * 20) + 1)
    q = np.tile(robot.upper_rest_q, (len(times), 1))
    q[:, :] += 0.2 * np.sin(2 * np.pi * times[:, None] / seconds)[:, :1] * (np.arange(q.shape[1]) % 3 == 0)
    q = np.clip(q, robot.limits.q_min, robot.limits.q_max)
    return Motion.from_samples(times, q, robot.upper_joint_names, robot=robot.name)


@pytest.mark.parametrize("push", [0.0, 0.6, 1.5])  # stands; falls during the motion; while settling
def test_g1_replay_figures_are_the_same_with_and_without_the_early_stop(g1, push):
    """A G1 that stands and one pushed over (a real robot, held legs): every replay figure is the
    same but those over the whole replay, which only the fallen one may change."""
    motion = _swing(g1, 2.0)
    qvel0 = np.zeros(g1.mj_model().nv)
    qvel0[1] = push  # m/s sideways at the start of the settling
    a = replay(g1, motion, qvel0=qvel0).metrics
    b = replay(g1, motion, qvel0=qvel0, stop_after_fall_s=None).metrics
    assert a.keys() == b.keys()
    assert a["fell"] is bool(push)
    differ = sorted(k for k in a if not is_timing(k) and not _same(a[k], b[k]))
    assert set(differ) <= set(WHOLE_REPLAY), differ
    assert a["stopped_after_fall"] is bool(push) and not b["stopped_after_fall"]
    assert a["planned_sim_time_s"] == b["planned_sim_time_s"] == b["sim_time_s"]
    if push:
        assert a["sim_time_s"] < b["sim_time_s"] - 1.0
        assert a["sim_time_s"] == pytest.approx(a["fall_replay_time_s"] + 0.5 + 0.001, abs=1e-9)
        assert a["hold_s"] == b["hold_s"]


def test_the_rerun_log_of_a_stopped_replay_ends_at_the_stop_and_says_so(g1, tmp_path):
    from rerun.chunk import RrdReader

    from bench.rrlog import event_lines

    qvel0 = np.zeros(g1.mj_model().nv)
    qvel0[1] = 0.6  # falls during the motion (see above)
    path = tmp_path / "fall.rrd"
    result = replay(g1, _swing(g1, 2.0), qvel0=qvel0, rrd_path=str(path))
    s, m = result.series, result.metrics
    assert m["stopped_after_fall"] and s.stopped_after_fall
    assert s.times[-1] == pytest.approx(m["sim_time_s"] - 0.001) and len(s.qpos) == len(s.times)
    events = event_lines(s)
    assert [e[2].split(" ")[0] for e in events] == ["motion", "fell", "simulation"]  # it fell before the end
    assert events[1][0] == m["fall_replay_time_s"] and m["fall_reason"] in events[1][2]
    assert events[2][0] == s.times[-1] and "0.50 s after the fall" in events[2][2]
    store = RrdReader(path).store()
    assert "/events" in set(store.schema().entity_paths())
    pelvis = f"/world/robot/{g1.pelvis} "
    line = next(ln for ln in store.summary().splitlines() if ln.startswith(pelvis) and "time" in ln)
    assert f"rows={len(range(0, len(s.times), 20))}" in line  # poses at 50 Hz up to the stop
