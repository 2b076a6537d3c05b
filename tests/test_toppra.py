"""methods/toppra.py and bench/clock.py: known time-optimal answers, the clip clock, a real clip.

The 1-dof cases have closed forms: a rotor (no gravity torque) under a speed and a torque bound
is bang-bang (accelerate at the torque limit, cruise at the speed limit, brake at the torque
limit); a pendulum under a torque bound only is bang-bang with one switch, found independently
here by integrating the phase plane. The clock's box window adds its width to the duration
(it averages the rest held before and after into the motion).
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import quad
from scipy.interpolate import make_interp_spline
from scipy.optimize import brentq

from bench.clips import load_clip
from bench.clock import Clock, Profile, retimed_spline, spline_nodes
from bench.motion import load_motion, save_motion
from bench.plancheck import check_plan, fidelity, torques
from bench.problem import Limits, Problem
from bench.reference import build_problem
from bench.robots import load_robot
from methods import get, make_config
from methods.toppra import CERTIFY_TOL, Config, retime

G = 9.81


def one_joint(axis: str, mass: float, lever: float, inertia: float) -> pin.Model:
    """One revolute joint about `axis` carrying a bob of `mass` at `lever` m along x."""
    urdf = f"""<?xml version="1.0"?>
<robot name="one">
  <link name="base"/>
  <link name="bob"><inertial><mass value="{mass}"/><origin xyz="{lever} 0 0"/>
    <inertia ixx="{inertia}" iyy="{inertia}" izz="{inertia}" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j" type="revolute"><parent link="base"/><child link="bob"/><axis xyz="{axis}"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>"""
    model = pin.buildModelFromXML(urdf)
    model.gravity = pin.Motion(np.array([0, 0, -G, 0, 0, 0]))
    return model


def line_problem(model, q0: float, q1: float, clip_s: float, fps: float, qd_max: float, tau_max: float):
    """The path q(s) = q0 + (q1 - q0) s / clip_s (s the clip's time) and its Problem."""
    times = np.linspace(0.0, clip_s, int(round(clip_s * fps)) + 1)
    q = (q0 + (q1 - q0) * times / clip_s)[:, None]
    lim = Limits(np.array([-3.0]), np.array([3.0]), np.array([qd_max]), np.array([tau_max]))
    problem = Problem(
        robot="one", clip="line", model=model, joint_names=("j",), limits=lim, times=times, q_ref=q,
        keypoint_frames=(), keypoints_ref=np.zeros((len(times), 0, 3)), sigma=0.0, q_start=q[0], q_end=q[-1],
    )  # fmt: skip
    return problem, make_interp_spline(times, q, k=3)


def trapezoid_time(distance: float, v: float, a: float) -> float:
    """Rest-to-rest time over `distance` under |qd| <= v, |qdd| <= a (bang-bang, cruise at v)."""
    return distance / v + v / a if distance >= v * v / a else 2.0 * np.sqrt(distance / a)


def test_rotor_is_bang_bang_under_its_speed_and_torque_bounds():
    inertia = 0.1  # kg m^2 about z, no gravity torque (the bob sits on the axis)
    model = one_joint("0 0 1", 1.0, 0.0, inertia)
    qd_max, tau_max = 1.0, 0.5  # so |qdd| <= 5 rad/s^2
    problem, path = line_problem(model, 0.0, 2.0, 1.0, 200.0, qd_max, tau_max)  # the human: 2 rad/s
    cfg = Config()
    out = retime(problem, path, cfg)
    assert out.status == "ok", out.message
    m = cfg.margin  # TOPP-RA aims at this fraction of the limits
    expected = trapezoid_time(2.0, m * qd_max, m * tau_max / inertia)  # 2.22 s
    assert out.motion.duration_s - cfg.window_s == pytest.approx(expected, rel=1e-3)
    chk = check_plan(model, problem.limits, out.motion)
    # bang-bang: the torque limit is reached (accelerating, braking), the speed limit cruised at
    assert 0.985 <= chk.max_torque_ratio <= CERTIFY_TOL and 0.985 <= chk.max_velocity_ratio <= CERTIFY_TOL
    t = np.linspace(0.0, out.motion.duration_s, 2201)
    qd = out.motion.sample(t).qd[:, 0]
    cruise = np.abs(qd - m * qd_max) < 0.005 * qd_max
    assert cruise.mean() == pytest.approx((expected - 2 * qd_max * inertia / tau_max) / expected, abs=0.02)


def test_clip_clock_bounds_a_slow_path_to_the_humans_pace():
    model = one_joint("0 0 1", 1.0, 0.0, 0.1)
    # the human moves 0.5 rad/s, the robot could do 1 rad/s: only the clip clock (sd <= 1) binds
    problem, path = line_problem(model, 0.0, 0.5, 1.0, 200.0, 1.0, 0.5)
    cfg = Config()
    out = retime(problem, path, cfg)
    assert out.status == "ok", out.message
    clock = out.attempts[-1].clock
    k, a = 0.5, 5.0  # path slope (rad per clip second), joint acceleration bound
    expected = trapezoid_time(1.0, 1.0, cfg.margin * a / k)  # in clip seconds: the clock's own trapezoid
    assert out.motion.duration_s - cfg.window_s == pytest.approx(expected, rel=1e-3)
    t = np.linspace(0.0, clock.duration_s, int(np.ceil(clock.duration_s * 1000)) + 1)
    assert clock(t, 1).max() <= 1.0 + 1e-6 and clock(t, 1).max() > 0.999  # cruises at the clip's pace
    assert np.all(np.diff(out.motion.frame_times) >= np.diff(problem.times) * (1 - 1e-6))  # never ahead
    # the motion's speed is the path slope times the clock rate (chain rule), at 1 kHz
    qd = out.motion.sample(t).qd[:, 0]
    assert np.max(np.abs(qd - k * clock(t, 1))) < 1e-3


def pendulum_optimal_time(q0: float, q1: float, inertia: float, mgl: float, tau_max: float) -> float:
    """Rest-to-rest time of a pendulum (tau = I qdd - m g l cos q) from q0 up to q1 under
    |tau| <= tau_max: accelerate at +tau_max, brake at -tau_max, switch where the phase-plane
    curves qd^2(q) meet."""

    def forward(q):  # qd^2 from q0 at rest, qdd = (tau_max + mgl cos q) / I
        return 2.0 / inertia * (tau_max * (q - q0) + mgl * (np.sin(q) - np.sin(q0)))

    def backward(q):  # qd^2 that stops at q1, qdd = (-tau_max + mgl cos q) / I
        return 2.0 / inertia * (tau_max * (q1 - q) - mgl * (np.sin(q1) - np.sin(q)))

    switch = brentq(lambda q: forward(q) - backward(q), q0 + 1e-9, q1 - 1e-9)
    t1 = quad(lambda q: 1.0 / np.sqrt(forward(q)), q0, switch, limit=200)[0]
    t2 = quad(lambda q: 1.0 / np.sqrt(backward(q)), switch, q1, limit=200)[0]
    return t1 + t2


def test_torque_bound_pendulum_matches_the_phase_plane_optimum():
    mass, lever, iyy = 2.0, 0.5, 0.01
    model = one_joint("0 1 0", mass, lever, iyy)
    inertia, mgl, tau_max = mass * lever**2 + iyy, mass * G * lever, 15.0
    q0, q1 = -0.3, 1.2
    # a fast clip (0.2 s) and a loose speed limit: only the torque limit binds
    problem, path = line_problem(model, q0, q1, 0.2, 500.0, 100.0, tau_max)
    cfg = Config()
    out = retime(problem, path, cfg)
    assert out.status == "ok", out.message
    expected = pendulum_optimal_time(q0, q1, inertia, mgl, cfg.margin * tau_max)
    assert out.motion.duration_s - cfg.window_s == pytest.approx(expected, rel=5e-3)  # 100 grid intervals
    chk = check_plan(model, problem.limits, out.motion)
    assert 0.985 <= chk.max_torque_ratio <= CERTIFY_TOL
    # both signs of the limit are used (bang-bang) and the motion ends at rest
    t = np.linspace(0.0, out.motion.duration_s, 1001)
    s = out.motion.sample(t)
    tau = torques(model, s.q, s.qd, s.qdd)[:, 0]
    assert tau.max() > 0.98 * tau_max and tau.min() < -0.98 * tau_max
    end = out.motion.sample(np.array([out.motion.t_end]))
    assert abs(end.qd[0, 0]) < 1e-9 and abs(end.qdd[0, 0]) < 1e-6 and end.q[0, 0] == pytest.approx(q1, abs=1e-9)


def test_pendulum_too_weak_to_hold_the_path_is_infeasible_naming_the_joint():
    model = one_joint("0 1 0", 2.0, 0.5, 0.01)  # m g l = 9.81 N m at q = 0
    problem, path = line_problem(model, -0.3, 1.2, 0.2, 500.0, 100.0, 5.0)
    out = retime(problem, path, Config())
    assert out.status == "infeasible" and out.motion is None
    assert "torque limit of j" in out.message and "clip time" in out.message


def test_clock_is_c2_starts_and_ends_at_rest_and_keeps_its_bounds():
    s = np.linspace(0.0, 1.0, 11)
    x = np.array([0, 0.3, 0.6, 0.9, 1.0, 1.0, 0.7, 0.8, 0.5, 0.2, 0.0])  # squared speeds, sd <= 1
    clock = Clock(Profile(s, x), 0.02)
    t = np.linspace(0.0, clock.duration_s, 20001)
    sd, sdd = clock(t, 1), clock(t, 2)
    assert clock(np.array([0.0]))[0] == 0.0 and clock(np.array([clock.duration_s]))[0] == pytest.approx(1.0)
    assert abs(sd[0]) < 1e-12 and abs(sd[-1]) < 1e-12 and abs(sdd[0]) < 1e-9 and abs(sdd[-1]) < 1e-9
    assert sd.max() <= 1.0 + 1e-12 and sd.min() >= -1e-12
    # sdd is continuous (C2 clock): no jump between neighbouring samples beyond its slope's reach
    assert np.max(np.abs(np.diff(sdd))) < 1e-2
    # derivatives agree with finite differences of s
    h = 1e-6
    mid = t[100:-100:97]
    assert np.allclose((clock(mid + h) - clock(mid - h)) / (2 * h), clock(mid, 1), atol=1e-6)
    assert np.allclose((clock(mid + h, 1) - clock(mid - h, 1)) / (2 * h), clock(mid, 2), atol=1e-4)
    # the inverse: times at which s reaches given values
    targets = np.array([0.0, 0.05, 0.5, 0.97, 1.0])
    assert np.allclose(clock(clock.times_at(targets)), targets, atol=1e-10)


@functools.cache
def window_problem(clips_dir: str):
    """2 s of the CMU punch clip at 30 fps on Talos: short, and faster than its limits allow."""
    human = load_clip(Path(clips_dir) / "cmu_02_05_punch_strike.bvh").window(2.0, 4.0).subsample(4)
    return build_problem(human, load_robot("talos"))


def test_real_clip_keeps_the_kinematic_paths_fidelity_and_passes_the_check(clips_dir, tmp_path):
    problem = window_problem(str(clips_dir))
    kin = get("kinematic").retarget(problem, make_config(get("kinematic")))
    method = get("toppra")
    res = method.retarget(problem, make_config(method))
    assert res.status == "ok", res.message
    chk = check_plan(problem.model, problem.limits, res.motion)
    assert chk.max_torque_ratio <= CERTIFY_TOL and chk.max_velocity_ratio <= CERTIFY_TOL
    assert chk.max_position_violation_rad <= 1e-6
    # the kinematic plan is too fast for Talos' arm here (1.23 x with this round's reference, which
    # already keeps q_c within 0.95 of the limits at the frames): the re-timing has work to do
    assert check_plan(problem.model, problem.limits, kin.motion).max_velocity_ratio > 1.1
    assert res.motion.duration_s > 1.05 * problem.duration_s
    # same path: the frames are played at other times but in the same postures
    f_kin, f_top = fidelity(problem, kin.motion), fidelity(problem, res.motion)
    assert f_top.joint_rmse_rad == pytest.approx(f_kin.joint_rmse_rad, abs=1e-9)
    assert f_top.keypoint_rmse_m == pytest.approx(f_kin.keypoint_rmse_m, abs=1e-9)
    # the motion file reloads to the very same trajectory
    s = res.motion.sample(res.motion.frame_times)
    path = save_motion(tmp_path / "m.npz", res.motion, torques(problem.model, s.q, s.qd, s.qdd), problem.q_ref)
    again, _ = load_motion(path)
    t = np.linspace(0.0, res.motion.duration_s, 777)
    assert np.allclose(again.sample(t).qdd, res.motion.sample(t).qdd, atol=1e-9)


def test_no_timing_within_the_margin_is_infeasible_naming_the_clip_time_and_joint():
    model = one_joint("0 1 0", 2.0, 0.5, 0.01)  # m g l = 9.81 N m, needed at q = 0
    # the path ends at rest at q = 0: holdable at the limit itself (9.81 <= 9.83) but not within
    # TOPP-RA's margin of 0.995, and braking (qdd < 0) only adds to the gravity torque there
    problem, path = line_problem(model, -0.3, 0.0, 0.2, 500.0, 100.0, 9.83)
    out = retime(problem, path, Config())
    assert out.status == "infeasible" and out.motion is None
    assert out.message.startswith("TOPP-RA finds no timing through clip time") and "tightest there: j" in out.message


def test_retimed_spline_matches_the_chain_rule_at_its_nodes_and_between():
    s = np.linspace(0.0, 2.0, 21)
    x = np.minimum(1.0, 4 * s * (2.0 - s))  # rest to sd = 1 and back to rest
    clock = Clock(Profile(s, x), 0.01)
    frames = np.linspace(0.0, 2.0, 41)
    path = make_interp_spline(frames, np.column_stack([np.sin(3 * frames), frames**2 / 4]), k=3)
    nodes = spline_nodes(clock, clock.times_at(frames), 0.02)
    spl = retimed_spline(path, clock, nodes, np.full(2, -10.0), np.full(2, 10.0))
    assert len(spl.t) == 12 + 3 * (len(nodes) - 2)  # C2 form: interior nodes three times
    for t in (nodes, np.linspace(0.0, clock.duration_s, 3001)):
        sv, sd, sdd = clock(t), clock(t, 1), clock(t, 2)
        q, dq, ddq = path(sv), path(sv, nu=1), path(sv, nu=2)
        assert np.allclose(spl(t), q, atol=1e-9)
        assert np.allclose(spl(t, nu=1), dq * sd[:, None], atol=1e-6)
        assert np.allclose(
            spl(t, nu=2), ddq * sd[:, None] ** 2 + dq * sdd[:, None], atol=1e-3 if len(t) > len(nodes) else 1e-5
        )
