"""methods/sequential.py: every stage meets its own limit on a clip built to exceed both limits.

The limits are checked by the independent plan check (bench.plancheck.check_plan on the very
spline the stage returns), not only by the stage's own report.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pinocchio as pin
import pytest

import methods
from bench.errors import BadInput
from bench.ik import Keypoints
from bench.motion import Motion
from bench.plancheck import check_plan
from bench.problem import Limits, Problem
from methods.sequential import (
    Config,
    Infeasible,
    StageReport,
    kinematic_stage,
    limit_torque,
    limit_velocity,
    objective,
    re_violations,
    target,
)

# Two links swinging about y in the x-z plane, a "hand" frame at the tip (gravity -z).
ARM_URDF = """<robot name="arm">
  <link name="base"/>
  <link name="upper"><inertial><origin xyz="0.15 0 0"/><mass value="2"/>
    <inertia ixx="0.002" iyy="0.015" izz="0.015" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="fore"><inertial><origin xyz="0.15 0 0"/><mass value="1"/>
    <inertia ixx="0.001" iyy="0.008" izz="0.008" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="hand"/>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
    <axis xyz="0 1 0"/><limit lower="-0.5" upper="2.8" effort="12" velocity="4"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="3" velocity="4"/></joint>
  <joint name="tip" type="fixed"><parent link="fore"/><child link="hand"/><origin xyz="0.3 0 0"/></joint>
</robot>"""

REST = np.array([1.2, 0.2])  # hanging forward-down: gravity needs ~40% / ~20% of the limits


def arm_problem(fps: float = 60.0, duration: float = 1.5, rest: np.ndarray = REST) -> Problem:
    model = pin.buildModelFromXML(ARM_URDF)
    limits = Limits(
        q_min=model.lowerPositionLimit.copy(),
        q_max=model.upperPositionLimit.copy(),
        qd_max=model.velocityLimit.copy(),
        tau_max=model.effortLimit.copy(),
    )
    t = np.arange(int(round(duration * fps)) + 1) / fps
    env = np.sin(np.pi * t / duration) ** 2
    q_ref = REST + env[:, None] * np.array([0.8, 0.9]) * np.sin(2 * np.pi * 2.0 * t[:, None] + np.array([0.0, 1.0]))
    frames = ("hand", "hand", "hand")
    P = Keypoints(model, frames).trajectory(q_ref)
    return Problem(
        robot="arm",
        clip="synthetic_swing",
        model=model,
        joint_names=tuple(model.names[1:]),
        limits=limits,
        times=t,
        q_ref=q_ref,
        keypoint_frames=frames,
        keypoints_ref=np.repeat(P, 1, axis=1),
        sigma=1.0,
        q_start=np.asarray(rest, float),
        q_end=np.asarray(rest, float),
    )


def plan(problem: Problem, basis, coefs):
    motion = Motion(problem.joint_names, basis.spline(coefs), "test", problem.times)
    return check_plan(problem.model, problem.limits, motion)


@pytest.fixture(scope="module")
def arm():
    problem = arm_problem()
    config = Config()
    basis, c1, rep1 = kinematic_stage(problem, config)
    c2, rep2 = limit_velocity(problem, basis, c1, config)
    c3, rep3 = limit_torque(problem, basis, c2, config)
    return problem, config, basis, (c1, c2, c3), (rep1, rep2, rep3)


def assert_rest_ends(problem, basis, coefs):
    s = basis.spline(coefs)
    for t, q in ((basis.t_start, problem.q_start), (basis.t_end, problem.q_end)):
        assert np.allclose(s(t), q, atol=1e-8)
        assert np.allclose(s(t, nu=1), 0.0, atol=1e-6)
        assert np.allclose(s(t, nu=2), 0.0, atol=1e-4)


def test_synthetic_clip_exceeds_both_limits_after_stage_one(arm):
    problem, _, basis, (c1, _, _), (rep1, _, _) = arm
    p1 = plan(problem, basis, c1)
    assert rep1.stage == "kinematic" and rep1.converged and rep1.constraint_met
    assert p1.max_position_violation_rad <= 1e-9  # box_spline keeps the limits
    assert p1.max_velocity_ratio > 1.5 and p1.max_torque_ratio > 1.5
    assert rep1.max_velocity_ratio == pytest.approx(p1.max_velocity_ratio, rel=2e-3)


def test_velocity_stage_meets_its_limit_everywhere(arm):
    problem, config, basis, (_, c2, _), (_, rep2, _) = arm
    assert rep2.converged and rep2.constraint_met
    p2 = plan(problem, basis, c2)
    assert p2.max_velocity_ratio <= 1.0
    assert p2.max_velocity_ratio >= 1.0 - 2 * config.margin  # it binds, it is not overdone
    assert rep2.max_velocity_ratio >= p2.max_velocity_ratio - 1e-9  # exact extrema >= 1 kHz samples
    assert_rest_ends(problem, basis, c2)
    # dense check beyond the plan check's grid, 20 kHz: the stage accepts up to (1 - margin / 2)
    x = np.linspace(basis.t_start, basis.t_end, 30001)
    assert np.max(np.abs(basis.spline(c2)(x, nu=1)) / problem.limits.qd_max) <= 1.0 - 0.5 * config.margin


def test_torque_stage_meets_its_limit(arm):
    problem, config, basis, (_, _, c3), (_, _, rep3) = arm
    assert rep3.converged and rep3.constraint_met, rep3.message
    p3 = plan(problem, basis, c3)
    assert p3.max_torque_ratio <= 1.0
    assert p3.max_torque_ratio >= 1.0 - 3 * config.margin
    assert p3.max_torque_ratio - 1e-9 <= rep3.max_torque_ratio <= p3.max_torque_ratio + 1e-2
    assert p3.max_velocity_ratio - 1e-9 <= rep3.max_velocity_ratio <= p3.max_velocity_ratio + 1e-2
    assert_rest_ends(problem, basis, c3)


def test_velocity_stage_beats_a_feasible_scaled_curve():
    """Without rest ends, shrinking the stage-1 curve towards the rest posture until it meets the
    limit is feasible: the QP's optimum must be at least as close to stage 1."""
    problem = arm_problem()
    config = Config(rest_ends=False)
    basis, c1, _ = kinematic_stage(problem, config)
    c2, rep = limit_velocity(problem, basis, c1, config)
    assert rep.constraint_met
    rest = np.tile(problem.q_start, (basis.n_coef, 1))
    alpha = (1.0 - config.margin) / plan(problem, basis, c1).max_velocity_ratio
    c_alt = rest + alpha * (c1 - rest)
    assert plan(problem, basis, c_alt).max_velocity_ratio <= 1.0
    tgt = target(basis, c1, problem.times, config.smooth_weight)
    assert objective(basis, c2, tgt) < 0.5 * objective(basis, c_alt, tgt)


def test_stages_leave_a_curve_within_their_limit_unchanged():
    problem = arm_problem()
    config = Config(rest_ends=False)
    basis, c1, _ = kinematic_stage(problem, config)
    slow = np.tile(problem.q_start, (basis.n_coef, 1)) + 0.05 * (c1 - problem.q_start)
    out_v, rep_v = limit_velocity(problem, basis, slow, config)
    out_t, rep_t = limit_torque(problem, basis, slow, config)
    assert rep_v.converged and rep_t.converged
    assert np.max(np.abs(out_v - slow)) < 1e-6
    assert np.max(np.abs(out_t - slow)) < 1e-6


def test_gravity_above_the_limit_at_rest_is_infeasible():
    problem = arm_problem(rest=np.array([0.0, 0.0]))  # arm horizontal: shoulder needs 7.4 N·m
    weak = dataclasses.replace(problem.limits, tau_max=np.array([5.0, 3.0]))
    problem = dataclasses.replace(problem, limits=weak)
    with pytest.raises(Infeasible, match="shoulder"):
        limit_torque(problem, *kinematic_stage(problem, Config())[:2], Config())
    result = methods.get("sequential").retarget(problem, Config())
    assert result.status == "infeasible" and "shoulder" in result.message
    assert result.motion is not None


@pytest.mark.parametrize("order", ["velocity,torque", "torque,velocity"])
def test_method_result_and_log(order):
    problem = arm_problem()
    method = methods.get("sequential")
    config = methods.make_config(method, [f"order={order}"])
    result = method.retarget(problem, config)
    assert result.status == "ok", result.message
    stages = json.loads(json.dumps(result.log))["stages"]  # the log is plain JSON
    assert [s["stage"] for s in stages] == ["kinematic", *order.split(",")]
    assert all(s["converged"] and s["constraint_met"] for s in stages)
    motion = result.motion
    assert motion.joint_names == problem.joint_names
    assert np.array_equal(motion.frame_times, problem.times)
    final = check_plan(problem.model, problem.limits, motion)
    last = stages[-1]
    # the stages measure on the plan check's grid plus every knot (and velocity exactly): >= it
    for key in ("max_torque_ratio", "max_velocity_ratio"):
        assert last[key] - 1e-2 <= getattr(final, key) <= last[key] + 1e-9
    last_limit = {"velocity": final.max_velocity_ratio, "torque": final.max_torque_ratio}[order.split(",")[-1]]
    assert last_limit <= 1.0
    # the finding the seed paper reports against this approach, in either order: the later stage
    # breaks the earlier one's limit again, and the log says so
    first = order.split(",")[0]
    broken = [r for r in result.log["re_violated"] if r.startswith(first)]
    first_ratio = {"velocity": final.max_velocity_ratio, "torque": final.max_torque_ratio}[first]
    assert first_ratio > 1.0 + 1e-6 and len(broken) == 1, result.log["re_violated"]
    assert f"broken again by the {order.split(',')[1]} stage" in broken[0]


def test_re_violations_names_the_stage_that_broke_a_limit():
    def rep(stage, vel, tau, pos=0.0, met=True):
        return StageReport(stage, True, met, vel, tau, pos, "", "", 1, 0.0, "")

    reports = [rep("kinematic", 2.0, 3.0), rep("velocity", 1.0, 3.5, 0.01), rep("torque", 1.3, 1.0, 0.01)]
    out = re_violations(reports)
    assert out == [
        "position limit broken again by the velocity stage (0.0100 rad)",
        "velocity limit broken again by the torque stage (1.300x)",
    ]
    assert re_violations([rep("kinematic", 2.0, 3.0), rep("velocity", 1.0, 3.0), rep("torque", 0.9, 1.0)]) == []


def test_bad_order_is_bad_input():
    method = methods.get("sequential")
    with pytest.raises(BadInput):
        methods.make_config(method, ["order=torque"])
    with pytest.raises(BadInput):
        method.retarget(arm_problem(), Config(order="torque"))  # type: ignore[arg-type]


def test_keep_position_limits_makes_the_later_stages_keep_them():
    """An elbow limit just below where the velocity stage takes the elbow: by default stage 2
    imposes velocity only (the excursion stays); with keep_position_limits it keeps q inside too."""
    problem = arm_problem()
    basis, c1, _ = kinematic_stage(problem, Config())
    c2_free, _ = limit_velocity(problem, basis, c1, Config())
    peak = float(basis.spline(c2_free)(np.linspace(0, problem.duration_s, 3001))[:, 1].max())
    tight = dataclasses.replace(problem.limits, q_max=np.array([2.8, peak - 0.05]))
    problem = dataclasses.replace(problem, limits=tight)
    for keep in (False, True):
        config = Config(keep_position_limits=keep)
        c2, rep2 = limit_velocity(problem, basis, c1, config)
        c3, rep3 = limit_torque(problem, basis, c2, config)
        assert rep2.constraint_met and rep3.constraint_met and rep3.converged
        pos = [plan(problem, basis, c).max_position_violation_rad for c in (c2, c3)]
        if keep:
            assert max(pos) <= 1e-6
        else:
            assert pos[0] > 0.02


def test_real_clip_on_both_robots(clips_dir):
    """The short Bandai wave (30 fps) through the whole pipeline: every stage converges and meets
    its limit; the CONTRACT plan figures are the last stage's."""
    from bench.pipeline import retarget_clip

    for robot in ("talos", "g1"):
        run = retarget_clip(clips_dir / "bandai2_wave_right_hand_normal_001.bvh", robot, "sequential")
        if run.result.log["re_violated"]:  # a later stage broke an earlier one's limit: the 1 kHz check
            assert run.result.status == "not_converged", run.result.message  # overrules the ok (issue 22)
            assert "plan check contradicts" in run.result.message
        else:
            assert run.result.status == "ok", run.result.message
        stages = run.result.log["stages"]
        assert all(s["converged"] and s["constraint_met"] for s in stages)
        assert run.record["plan"]["max_torque_ratio"] <= 1.0
        assert run.record["plan"]["max_torque_ratio"] <= stages[-1]["max_torque_ratio"] + 1e-9
        if robot == "talos":  # the wave is too fast for Talos' arm: stage 1 breaks the velocity limit
            assert stages[0]["max_velocity_ratio"] > 1.1  # 1.19 since q_c keeps to the limits (issue 21)
            assert stages[1]["max_velocity_ratio"] <= 1.0


def test_torque_windows_merge_only_ranges_that_share_support():
    from bench.trajqp import SplineBasis
    from methods.sequential import torque_windows

    space = SplineBasis.clamped(np.arange(101) / 100.0)  # 103 coefficients, cubic
    k = space.degree
    # t = 0.205 lies in [0.20, 0.21): its coefficients are 20..23
    assert torque_windows(space, np.array([0.205]), pad=2) == [(18, 26)]
    far = torque_windows(space, np.array([0.205, 0.705]), pad=2)
    assert far == [(18, 26), (68, 76)]
    # gap of k coefficients between the ranges: a frame residual would see both, so merged
    near = torque_windows(space, np.array([0.205, 0.205 + (8 + k) / 100.0]), pad=2)
    assert near == [(18, 26 + 8 + k)]
    assert torque_windows(space, np.zeros(0), pad=2) == []


def test_chunks_cover_the_window_with_overlap():
    from bench.trajqp import SplineBasis
    from methods.sequential import chunks

    space = SplineBasis.clamped(np.arange(201) / 100.0)
    out = chunks(space, 10, 190, size=50, overlap=6)
    assert out[0][0] == 10 and out[-1][1] == 190 and out[-1][2] is None
    for (_, hi, end), (lo2, _, _) in zip(out[:-1], out[1:], strict=True):
        assert lo2 == hi - 6  # the next chunk re-frees the last `overlap` coefficients
        assert end == pytest.approx(space.knots[hi])  # and answers for the grid from knot hi on
    assert chunks(space, 10, 60, size=50, overlap=6) == [(10, 60, None)]


def test_linearise_on_a_window_is_the_full_jacobians_columns():
    from methods.sequential import linearise

    problem = arm_problem()
    basis, c1, _ = kinematic_stage(problem, Config())
    times = np.linspace(0.3, 0.6, 40)
    joints = np.arange(len(times)) % 2
    full = linearise(problem.model, basis, c1, basis, times, joints, problem.limits.tau_max)
    a, b = 15, 45
    win = linearise(problem.model, basis, c1, basis, times, joints, problem.limits.tau_max, window=(a, b))
    n = basis.n_coef
    cols = np.concatenate([np.arange(a, b) + j * n for j in range(2)])
    assert np.allclose(win.ratio, full.ratio)
    assert np.allclose(win.G.toarray(), full.G.toarray()[:, cols])


def test_windowed_torque_stage_matches_the_whole_curve_solve(arm):
    """The default windows (here chunks of 0.5 s: three on the 1.5 s clip) against one window over
    the whole curve: both meet the limit, and the swept chunks end as close to stage 2 (within 1 %;
    much shorter chunks than the default cost more: 0.3 s ones are 15 % further on this clip)."""
    problem, config, basis, (_, c2, _), _ = arm
    tgt = target(basis, c2, problem.times, config.smooth_weight)
    out = {}
    for name, cfg in {"whole": Config(torque_window_s=0.0, torque_chunk_s=0.0), "chunks": Config()}.items():
        c3, rep = limit_torque(problem, basis, c2, cfg)
        assert rep.converged and rep.constraint_met, (name, rep.message)
        assert plan(problem, basis, c3).max_torque_ratio <= 1.0
        assert_rest_ends(problem, basis, c3)
        out[name] = (objective(basis, c3, tgt), rep.message)
    assert "converged: 1 window" in out["whole"][1] and "converged: 3 window" in out["chunks"][1]
    assert out["chunks"][0] <= 1.01 * out["whole"][0]
