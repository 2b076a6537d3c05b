"""Importers: GMR pickles, BeyondMimic/LAFAN CSV, mjlab npz and our npz, matched to the robot by name."""

from __future__ import annotations

import pickle
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import gmr_dir
from scipy.spatial.transform import Rotation

from bench.errors import BadInput
from bench.importers import csvfile, detect_format, documented_joint_order, load_motion_file, match_external, mjlab
from bench.importers.safe_pickle import safe_load
from bench.motion import Motion, save_motion
from bench.robots import load_robot

GMR_DIR = gmr_dir()
GMR_FILES = ("cmu_02_05_punch_strike", "bandai2_wave_right_hand_normal_001")
# GMR README: left leg, right leg, waist yaw/roll/pitch, left arm, right arm
GMR_G1_ORDER = (
    tuple(
        f"{side}_{j}_joint"
        for side in ("left", "right")
        for j in ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
    )
    + ("waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint")
    + tuple(
        f"{side}_{j}_joint"
        for side in ("left", "right")
        for j in ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll", "wrist_pitch", "wrist_yaw")
    )
)


@pytest.fixture(scope="module")
def g1():
    return load_robot("g1")


def gmr_file(stem: str) -> Path:
    path = GMR_DIR / f"{stem}.pkl"
    if not path.is_file():
        pytest.skip(f"no GMR output at {path}")
    return path


def test_g1_documented_order_is_gmr_order(g1) -> None:
    assert documented_joint_order(g1) == GMR_G1_ORDER


@pytest.mark.parametrize("stem", GMR_FILES)
def test_gmr_pickles_import_on_g1(stem: str, g1) -> None:
    path = gmr_file(stem)
    raw = safe_load(path)
    imp = load_motion_file(path)  # robot inferred: G1 is the only robot with 29 joints
    assert imp.format == "gmr" and imp.robot == "g1"
    assert imp.motion.joint_names == g1.upper_joint_names == imp.imported_joints
    assert imp.ignored_joints == ("root", *g1.leg_joint_names)
    assert imp.held_joints == ()
    n = len(raw["dof_pos"])
    assert imp.frames == n and imp.fps == raw["fps"] and imp.fps_source == "file"
    assert imp.motion.duration_s == pytest.approx((n - 1) / raw["fps"])
    # the curve passes through every sample, each joint taken from its GMR column by name
    cols = [GMR_G1_ORDER.index(j) for j in g1.upper_joint_names]
    q = imp.motion.sample(imp.motion.frame_times).q
    np.testing.assert_allclose(q, raw["dof_pos"][:, cols], atol=1e-9)
    np.testing.assert_allclose(imp.root_pos, raw["root_pos"])
    np.testing.assert_allclose(imp.root_quat_wxyz[:, 0], raw["root_rot"][:, 3])
    np.testing.assert_allclose(imp.root_quat_wxyz[:, 1:], raw["root_rot"][:, :3])
    assert "cubic" in imp.interpolation and "C2" in imp.interpolation


def test_gmr_fps_override() -> None:
    path = gmr_file(GMR_FILES[0])
    imp = load_motion_file(path, robot="g1", fps=30)
    assert imp.fps == 30 and imp.fps_source == "--fps"
    assert imp.motion.duration_s == pytest.approx((imp.frames - 1) / 30)


# --- a known motion written in every format -------------------------------------------------


def known_motion(robot, n: int = 40, fps: float = 50.0):
    """A cubic polynomial in time per joint, inside the joint limits, distinct per joint: the
    not-a-knot cubic through its samples is the polynomial itself, so q, qd, qdd are known."""
    lim = robot.full_limits
    mid = 0.5 * (lim.q_min + lim.q_max)
    half = 0.5 * (lim.q_max - lim.q_min)
    duration = (n - 1) / fps
    j = np.arange(len(mid))
    amp = 0.2 * half * (1 + 0.5 * np.sin(j))  # rad, per joint
    phase = 0.3 + 0.4 * (j % 3) / 2

    def f(t: np.ndarray, nu: int = 0) -> np.ndarray:
        s = (np.asarray(t)[:, None] / duration) - phase  # p(s) = s^3 - s, s in [-0.7, 1]
        if nu == 0:
            return mid + amp * (s**3 - s)
        if nu == 1:
            return amp * (3 * s**2 - 1) / duration
        return amp * 6 * s / duration**2

    times = np.arange(n) / fps
    root_pos = np.column_stack([0.01 * times, np.zeros(n), 0.8 + 0.01 * np.sin(times)])
    root_quat_xyzw = Rotation.from_euler("z", 0.2 * times[:, None]).as_quat()
    return times, f, root_pos, root_quat_xyzw


def write_all(tmp_path: Path, robot, n: int = 40, fps: float = 50.0) -> dict[str, Path]:
    times, f, root_pos, root_xyzw = known_motion(robot, n, fps)
    q = f(times)
    names = robot.joint_names
    out = {}
    out["gmr"] = tmp_path / "m.pkl"
    out["gmr"].write_bytes(
        pickle.dumps(
            {"fps": fps, "root_pos": root_pos, "root_rot": root_xyzw, "dof_pos": q, "local_body_pos": None},
            protocol=4,
        )
    )
    out["csv"] = csvfile.write(tmp_path / "m.csv", root_pos, root_xyzw, q)
    body_pos = np.stack([root_pos, root_pos + [0, 0, 0.3]], axis=1)
    body_quat = np.stack([root_xyzw[:, [3, 0, 1, 2]]] * 2, axis=1)
    out["mjlab"] = mjlab.write(tmp_path / "m_mjlab.npz", fps, q, f(times, 1), body_pos, body_quat)
    # ours: upper-body joints in reverse order plus a leg joint, matched by name
    upper = robot.upper_joint_names
    pick = [names.index(j) for j in reversed(upper)] + [0]
    ours = Motion.from_samples(times, q[:, pick], [names[i] for i in pick], robot=robot.name, method="test")
    out["npz"] = save_motion(tmp_path / "m_ours.npz", ours, tau=np.zeros((n, len(pick))))
    return out


@pytest.mark.parametrize("robot_name", ["g1", "talos"])
def test_known_motion_round_trips_every_format(tmp_path: Path, robot_name: str) -> None:
    robot = load_robot(robot_name)
    files = write_all(tmp_path, robot)
    times, f, root_pos, root_xyzw = known_motion(robot)
    grid = np.linspace(0, times[-1], 1001)
    cols = [robot.joint_names.index(j) for j in robot.upper_joint_names]
    for fmt, path in files.items():
        assert detect_format(path) == fmt
        imp = load_motion_file(path, robot=robot_name, fps=50.0 if fmt == "csv" else None)
        assert imp.format == fmt and imp.robot == robot_name
        assert imp.motion.joint_names == robot.upper_joint_names == imp.imported_joints
        s = imp.motion.sample(grid)
        np.testing.assert_allclose(s.q, f(grid)[:, cols], atol=1e-9, err_msg=fmt)
        np.testing.assert_allclose(s.qd, f(grid, 1)[:, cols], atol=1e-7, err_msg=fmt)
        np.testing.assert_allclose(s.qdd, f(grid, 2)[:, cols], atol=1e-5, err_msg=fmt)
        if fmt == "npz":
            assert imp.ignored_joints == (robot.joint_names[0],) and imp.fps_source == "times"
        else:
            assert imp.ignored_joints == ("root", *robot.leg_joint_names)
            np.testing.assert_allclose(imp.root_pos, root_pos, atol=1e-12)
            np.testing.assert_allclose(imp.root_quat_wxyz, root_xyzw[:, [3, 0, 1, 2]], atol=1e-12)
        assert imp.fps == pytest.approx(50.0)


def test_robot_inferred_from_column_count(tmp_path: Path) -> None:
    for name in ("g1", "talos"):
        files = write_all(tmp_path, load_robot(name))
        assert load_motion_file(files["csv"], fps=50).robot == name
        assert load_motion_file(files["mjlab"]).robot == name
        assert load_motion_file(files["npz"]).robot == name  # ours names its robot


def test_mjlab_joint_names_are_matched_by_name(tmp_path: Path, g1) -> None:
    times, f, root_pos, root_xyzw = known_motion(g1)
    q = f(times)
    upper = list(g1.upper_joint_names)
    names = upper[::-1][:10]  # part of the upper body, reversed; the rest is held at rest
    cols = [g1.joint_names.index(j) for j in names]
    path = tmp_path / "named.npz"
    np.savez(path, fps=np.array([50.0]), joint_pos=q[:, cols], joint_vel=q[:, cols], joint_names=np.array(names))
    imp = load_motion_file(path, robot="g1")
    assert set(imp.imported_joints) == set(names)
    assert imp.held_joints == tuple(j for j in upper if j not in names)
    assert imp.ignored_joints == ()
    s = imp.motion.sample(times)
    for k, j in enumerate(imp.motion.joint_names):
        want = q[:, g1.joint_names.index(j)] if j in names else np.full(len(times), g1.upper_rest_q[k])
        np.testing.assert_allclose(s.q[:, k], want, atol=1e-9)


def test_our_npz_keeps_its_exact_spline(tmp_path: Path, g1) -> None:
    times = np.linspace(0, 2, 9)
    rng = np.random.default_rng(0)
    q = g1.upper_rest_q + 0.1 * rng.standard_normal((len(times), len(g1.upper_joint_names)))
    motion = Motion.from_samples(times, q, g1.upper_joint_names, robot="g1", method="alm", clip="c")
    path = save_motion(tmp_path / "ours.npz", motion, tau=np.zeros_like(q))
    imp = load_motion_file(path)
    assert imp.motion.spline.t.tolist() == motion.spline.t.tolist()
    grid = np.linspace(-0.1, 2.1, 301)
    np.testing.assert_array_equal(imp.motion.sample(grid).qdd, motion.sample(grid).qdd)
    assert (imp.motion.method, imp.motion.clip, imp.ignored_joints) == ("alm", "c", ())
    with pytest.raises(BadInput, match="--fps does not apply"):
        load_motion_file(path, fps=30)


# --- bad input: one line, BadInput ----------------------------------------------------------


def _csv(tmp_path: Path, rows: list[list[float]] | str) -> Path:
    path = tmp_path / f"bad{len(list(tmp_path.glob('bad*.csv')))}.csv"
    text = rows if isinstance(rows, str) else "\n".join(",".join(str(v) for v in r) for r in rows)
    path.write_text(text)
    return path


def test_bad_inputs_are_one_line_bad_input(tmp_path: Path, g1) -> None:
    good = [[0, 0, 0.8, 0, 0, 0, 1] + [0.0] * 29 for _ in range(6)]
    cases = {
        "wrong width": (_csv(tmp_path, good[:3] + [good[3][:-1]] + good[4:]), {"fps": 30}, r"bad0\.csv:4: 35 columns"),
        "nan": (_csv(tmp_path, good[:2] + [good[2][:-1] + ["nan"]] + good[3:]), {"fps": 30}, r":3: column 36"),
        "text": (_csv(tmp_path, "x,y,z\n" + "\n".join(",".join(map(str, r)) for r in good)), {"fps": 30}, r":1: .*'x'"),
        "no fps": (_csv(tmp_path, good), {}, "give --fps"),
        "bad fps": (_csv(tmp_path, good), {"fps": -3}, "positive"),
        "too few": (_csv(tmp_path, good[:3]), {"fps": 30}, "3 frames"),
        "no robot fits": (_csv(tmp_path, [r[:20] for r in good]), {"fps": 30}, "no robot fits"),
        "columns vs robot": (_csv(tmp_path, [r[:20] for r in good]), {"fps": 30, "robot": "g1"}, "13 joint columns"),
        "unknown robot": (_csv(tmp_path, good), {"fps": 30, "robot": "asimo"}, "unknown robot 'asimo'"),
        "missing": (tmp_path / "nothing.pkl", {}, "no such file"),
    }
    npz = tmp_path / "names.npz"
    np.savez(npz, fps=30.0, joint_pos=np.zeros((6, 2)), joint_names=np.array(["a_joint", "b_joint"]))
    cases["names match nothing"] = (npz, {"robot": "g1"}, "no joint of the file matches g1")
    nanpkl = tmp_path / "nan.pkl"
    dof = np.zeros((6, 29))
    dof[4, 2] = np.nan
    nanpkl.write_bytes(pickle.dumps({"fps": 30.0, "root_pos": None, "dof_pos": dof}))
    cases["gmr nan"] = (nanpkl, {}, "dof_pos holds NaN .* frame 4")
    listpkl = tmp_path / "list.pkl"
    listpkl.write_bytes(pickle.dumps([1, 2]))
    cases["gmr list"] = (listpkl, {}, "holds a list")
    junk = tmp_path / "junk.pkl"
    junk.write_bytes(b"\x80\x04garbage")
    cases["gmr junk"] = (junk, {}, "not a readable pickle")
    other = tmp_path / "other.npz"
    np.savez(other, foo=np.zeros(3))
    cases["npz keys"] = (other, {}, "neither a mimicbench motion")
    for label, (path, kwargs, pattern) in cases.items():
        try:
            load_motion_file(path, **kwargs)
        except BadInput as exc:
            assert re.search(pattern, str(exc)), (label, str(exc))
            assert "\n" not in str(exc), label
        else:
            pytest.fail(f"{label}: no BadInput")


def test_restricted_unpickler_admits_numpy_of_any_protocol(tmp_path: Path) -> None:
    data = {"fps": np.float64(30.0), "dof_pos": np.arange(12.0).reshape(4, 3), "s": {1, 2}, "b": b"\x00\xff"}
    for protocol in range(2, pickle.HIGHEST_PROTOCOL + 1):
        path = tmp_path / f"p{protocol}.pkl"
        path.write_bytes(pickle.dumps(data, protocol=protocol))
        back = safe_load(path)
        assert back["s"] == {1, 2} and back["b"] == b"\x00\xff" and back["fps"] == 30.0
        np.testing.assert_array_equal(back["dof_pos"], data["dof_pos"])


# --- external folders -----------------------------------------------------------------------


def test_match_external(tmp_path: Path) -> None:
    for name in ("cmu_02_05_punch_strike.pkl", "Bandai_Wave.csv", "02_05.amc.npz", "README.md", "walk.bvh"):
        (tmp_path / name).write_text("x")
    assert match_external(tmp_path, "cmu_02_05_punch_strike") == tmp_path / "cmu_02_05_punch_strike.pkl"
    assert match_external(tmp_path, "/clips/cmu_02_05_punch_strike.bvh") == tmp_path / "cmu_02_05_punch_strike.pkl"
    assert match_external(tmp_path, Path("bandai_wave.bvh")) == tmp_path / "Bandai_Wave.csv"  # case folded
    assert match_external(tmp_path, "02_05.amc") == tmp_path / "02_05.amc.npz"
    assert match_external(tmp_path, "walk") is None  # walk.bvh is a clip, not a motion file
    assert match_external(tmp_path, "cmu_02_05") is None
    (tmp_path / "cmu_02_05_punch_strike.csv").write_text("x")
    (tmp_path / "g1").mkdir()
    (tmp_path / "g1" / "walk.npz").write_text("x")
    assert match_external(tmp_path, "walk.bvh", robot="g1") == tmp_path / "g1" / "walk.npz"
    assert match_external(tmp_path, "walk.bvh", robot="talos") is None
    assert match_external(tmp_path, "02_05.amc", robot="g1") == tmp_path / "02_05.amc.npz"  # falls back
    (tmp_path / "cmu_02_05_punch_strike.csv").write_text("x")
    with pytest.raises(BadInput, match="several motion files"):
        match_external(tmp_path, "cmu_02_05_punch_strike")
