"""Issue 22 in-process: settings and robot numbers validated, row files checked on read, honest
statuses, names and limits (the command-line side is tests/test_hostile_input.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import methods
from bench import results
from bench.errors import BadInput
from bench.limits import MAX_ELEMENTS, count_elements
from bench.names import check_name, inside, is_name
from bench.plancheck import PlanCheck
from bench.robots import load_robot
from bench.robots.spec import load_spec


@pytest.mark.parametrize(
    ("method", "setting", "words"),
    [
        ("alm", {"check_rate_hz": 1.0}, "check_rate_hz must be in [1000, 20000]"),
        ("alm", {"knot_dt": -0.1}, "knot_dt = -0.1 must be a finite number >= 0"),
        ("alm", {"sigma0": math.inf}, "sigma0 = inf"),
        ("sequential", {"margin": 1.5}, "margin must be < 1"),
        ("sequential", {"tolerance": math.nan}, "tolerance = nan"),
        ("kinematic", {"max_iterations": 0}, "max_iterations must be in [1, 1000]"),
        ("kinematic", {"tol": True}, "expected float"),
        ("kinematic", ["damping=-1e-3"], "damping = -0.001"),
    ],
)
def test_bad_settings_are_refused_by_make_config(method, setting, words) -> None:
    with pytest.raises(BadInput) as err:
        methods.make_config(methods.get(method), setting)
    assert words in str(err.value)


def test_good_settings_pass() -> None:
    cfg = methods.make_config(methods.get("alm"), {"knot_dt": 0.05, "check_rate_hz": 2000})
    assert cfg.knot_dt == 0.05 and cfg.check_rate_hz == 2000.0


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    text = load_robot("g1").spec.path.read_text()
    assert old in text
    path = tmp_path / "g1.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("[limits]", "[limits]\nleft_elbow_joint = { tau_max = -5.0 }", "tau_max"),
        ("[limits]", "[limits]\nleft_elbow_joint = { q_min = 1.0, q_max = 0.5 }", "q_max"),
        ("[limits]", "[limits]\nleft_elbow_joint = { qd_max = nan }", "qd_max"),
        ("left_elbow_joint = 1.07", "left_elbow_joint = inf", "left_elbow_joint"),
        ("kd_per_effort = 0.4", "kd_per_effort = -0.4", "kd_per_effort"),
        ("[mujoco]", "[mujoco]\nfriction = [1.0, -0.1, 0.0]", "friction"),
        ("[mujoco]", "[mujoco]\narmature = nan", "armature"),
        ("[mujoco]", "[mujoco]\nsole_thickness = 0.0", "sole_thickness"),
    ],
)
def test_robot_numbers_are_checked_with_file_and_line(tmp_path, old, new, key) -> None:
    path = _variant(tmp_path, old, new)
    with pytest.raises(BadInput) as err:
        load_spec(path)
    assert err.value.file == str(path) and err.value.line is not None
    assert key in path.read_text().splitlines()[err.value.line - 1], err.value


def test_names_and_inside(tmp_path) -> None:
    assert is_name("cmu_02_05_punch_strike") and is_name("alm_zmp") and is_name("g1")
    for bad in ("../x", "a/b", "", ".hidden", "x" * 65, "a\0b", "a b"):
        assert not is_name(bad)
        with pytest.raises(BadInput, match="not a plain name"):
            check_name("label", bad)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "link").symlink_to(tmp_path)
    assert inside(tmp_path / "out", tmp_path / "out" / "rrd" / "x.rrd")
    with pytest.raises(BadInput, match="outside the run folder"):
        inside(tmp_path / "out", tmp_path / "out" / "link" / "x.rrd")


def test_shared_references_are_counted_each_time() -> None:
    row = [0.0] * 1000
    assert count_elements({"dof_pos": [row] * 100}) == 1 + 1 + 1 + 100 * 1001  # dict, key, list, rows
    x: list = [1.0]
    for _ in range(80):  # 2^80 leaves in 80 objects: stops at the limit, at once
        x = [x, x]
    assert count_elements(x) > MAX_ELEMENTS
    cycle: list = [1]
    cycle.append(cycle)
    assert count_elements(cycle) == 3
    assert count_elements(np.zeros((4, 5))) == 20


# ----------------------------------------------------------------------------- row files


def _row(key: str, **kw):
    return {"clip": "c", "robot": "g1", "method": "alm", "status": "ok", "error": "", "run_key": key, **kw}


@pytest.mark.parametrize(
    ("content", "why"),
    [
        ("null", "holds a JSON NoneType"),
        ("[1, 2]", "holds a JSON list"),
        ('{"clip": "c"', "not JSON"),
        (json.dumps(_row("bad", plan_max_torque_ratio="abc")), "plan_max_torque_ratio = 'abc' is not a number"),
        (json.dumps(_row("bad", sim_fell="yes")), "sim_fell = 'yes' is not true or false"),
        (json.dumps(_row("bad", status="great")), "status 'great'"),
        (json.dumps(_row("other")), "does not match the file name"),
        (json.dumps(_row("bad", rrd_path="../../etc/passwd")), "not a path inside the run folder"),
        (json.dumps(_row("bad", config={"a": 1})), "config holds a dict"),
    ],
)
def test_a_bad_row_file_is_set_aside_named_and_not_trusted(tmp_path, capsys, content, why) -> None:
    results.write_row(tmp_path, _row("good", plan_max_torque_ratio=1.96, sim_fell=True))
    (tmp_path / "rows" / "bad.json").write_text(content)
    rows = results.read_rows(tmp_path)
    assert [r["run_key"] for r in rows] == ["good"]
    err = capsys.readouterr().err
    assert f"{tmp_path / 'rows' / 'bad.json'}: bad row file" in err and why in err, err
    assert (tmp_path / "rows-rejected" / "bad.json").read_text() == content  # moved, not deleted
    assert not (tmp_path / "rows" / "bad.json").exists()
    df = results.write_tables(tmp_path)
    assert df["plan_max_torque_ratio"].tolist() == [1.96]


def test_a_fifo_among_the_rows_is_set_aside_without_blocking(tmp_path, capsys) -> None:
    import os

    results.write_row(tmp_path, _row("good"))
    os.mkfifo(tmp_path / "rows" / "pipe.json")
    assert [r["run_key"] for r in results.read_rows(tmp_path)] == ["good"]
    assert "not a regular file" in capsys.readouterr().err
    assert (tmp_path / "rows-rejected" / "pipe.json").exists()


# ----------------------------------------------------------------------------- statuses


def _plan(torque=0.5, velocity=0.5, position=0.0) -> PlanCheck:
    return PlanCheck(torque, velocity, position, "tj", 0.1, "vj", 0.2, "pj", 0.3, 1000, 1000.0)


def test_an_ok_the_plan_check_contradicts_is_not_converged() -> None:
    from bench.pipeline import overruled

    ok = methods.MethodResult("ok", None, 3, 0.1)
    all_limits = methods.LIMITS
    assert overruled(ok, _plan(), all_limits).status == "ok"
    assert overruled(ok, _plan(velocity=1.004), all_limits).status == "ok"  # within the check's 0.5 %
    res = overruled(ok, _plan(velocity=1.019), all_limits)
    assert res.status == "not_converged" and "velocity of vj x1.019" in res.message
    res = overruled(ok, _plan(torque=2.0, position=0.01), all_limits)
    assert "position of pj" in res.message and "torque of tj x2.000" in res.message
    # kinematic claims position limits only: its torque overruns are not a contradiction
    assert overruled(ok, _plan(torque=2.0), methods.enforced_limits(methods.get("kinematic"))).status == "ok"
    bad = methods.MethodResult("infeasible", None, 0, 0.0, "x")
    assert overruled(bad, _plan(torque=9.0), all_limits) is bad


def test_alm_on_a_robot_too_weak_to_hold_its_rest_posture_is_infeasible(tmp_path, monkeypatch) -> None:
    """Static torque no timing can meet: `infeasible`, naming the joint and why (not `failed`)."""
    from test_bad_input import valid_bvh

    from bench.pipeline import retarget_clip

    text = load_robot("g1").spec.path.read_text()
    weak = "[limits]\nleft_shoulder_roll_joint = { tau_max = 0.001 }\n"
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "g1.toml").write_text(text.replace("[limits]", weak, 1))
    monkeypatch.setenv("MIMICBENCH_ROBOTS", str(tmp_path / "robots"))
    valid_bvh(tmp_path / "c.bvh")
    run = retarget_clip(tmp_path / "c.bvh", "g1", "alm")
    assert run.record["status"] == "infeasible", run.record
    assert "left_shoulder_roll_joint" in run.record["error"] and "torque limit" in run.record["error"]
    assert run.result.motion is None and math.isnan(run.record["plan"]["max_torque_ratio"])


# ----------------------------------------------------------------------------- odd files, in-process


def test_a_motion_file_with_an_unusable_spline_is_bad_input(tmp_path) -> None:
    from bench.motion import load_motion

    t = np.linspace(0, 1, 5)
    base = dict(times=t, joint_names=np.array(["j"]), q=np.zeros((5, 1)), spline_coefs=np.zeros((4, 1)))
    for knots, degree in ((np.array([0.0, 1.0, np.nan, 2.0, 3.0, 4.0, 5.0, 6.0]), 3), (np.zeros(8), 1000)):
        np.savez(tmp_path / "m.npz", **base, spline_knots=knots, spline_degree=np.int64(degree))
        with pytest.raises(BadInput, match="stored spline is not usable"):
            load_motion(tmp_path / "m.npz")
    np.savez(tmp_path / "m.npz", **base, meta=np.str_("{not json"))
    with pytest.raises(BadInput, match="meta is not JSON"):
        load_motion(tmp_path / "m.npz")


def test_numbers_too_long_to_be_counts_and_nesting_too_deep(tmp_path) -> None:
    from test_bad_input import valid_bvh

    from bench.clips import load_clip
    from bench.suite import load_suite

    lines = valid_bvh(tmp_path / "base.bvh")
    n = next(i for i, ln in enumerate(lines) if ln.startswith("Frames:"))
    lines[n] = "Frames: " + "9" * 5000  # int() of this many digits raises ValueError in Python
    (tmp_path / "c.bvh").write_text("\n".join(lines) + "\n")
    with pytest.raises(BadInput, match="is not a frame count"):
        load_clip(tmp_path / "c.bvh")
    (tmp_path / "s.toml").write_text("clips = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(BadInput, match="nested too deep|not valid TOML"):
        load_suite(tmp_path / "s.toml")
