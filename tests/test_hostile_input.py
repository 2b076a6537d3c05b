"""Hostile and malformed input through the installed `mimicbench` command (issue 22).

One representative of every class the issue lists: names that would write outside --out, files
that would make us allocate without bound, inputs that used to end in an internal error, bad
settings, a run folder in use, statuses a check would contradict. Each must end with exit code 2,
one line `mimicbench: error: ...` on stderr, nothing on stdout, nothing written outside --out or
in the working folder, within 2 GB of memory and 60 s (peak RSS of the child from
getrusage(RUSAGE_CHILDREN), measured by a small wrapper process around each command).
"""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from test_bad_input import valid_bvh

from bench.robots import load_robot

MIMICBENCH = str(Path(sys.executable).parent / "mimicbench")
MAX_RSS_KB = 2 * 2**20  # 2 GB
# runs the command, then writes its peak RSS (kB, Linux ru_maxrss) to the file in $RSS_OUT
WRAP = (
    "import os, resource, subprocess, sys\n"
    "code = subprocess.call(sys.argv[1:])\n"
    "open(os.environ['RSS_OUT'], 'w').write(str(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss))\n"
    "sys.exit(code)\n"
)


def tree(root: Path, skip: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if skip not in p.parents and p != skip}


def run_cli(tmp: Path, args: list[str], env: dict[str, str] | None = None) -> tuple[subprocess.CompletedProcess, int]:
    cwd = tmp / "cwd"
    cwd.mkdir(exist_ok=True)
    rss = tmp / "rss.txt"
    full_env = {**os.environ, "RSS_OUT": str(rss), **(env or {})}
    res = subprocess.run(
        [sys.executable, "-c", WRAP, MIMICBENCH, *args],
        cwd=cwd,
        env=full_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    return res, int(rss.read_text())


# ----------------------------------------------------------------------------- the cases
# each writes what it needs in tmp and returns (argv, words expected in the error, extra env)


def _suite(tmp: Path, body: str, clip: bool = True) -> Path:
    if clip:
        valid_bvh(tmp / "clip_a.bvh")
    path = tmp / "s.toml"
    path.write_text(('clips = ["clip_a.bvh"]\n' if clip else "") + body)
    return path


def _robot_variant(tmp: Path, old: str, new: str) -> Path:
    folder = tmp / "robots"
    folder.mkdir()
    text = load_robot("g1").spec.path.read_text()
    assert old in text
    (folder / "g1.toml").write_text(text.replace(old, new, 1))
    return folder


def case_label_dotdot(tmp: Path):
    suite = _suite(tmp, 'robots = ["g1"]\n[methods."../../x"]\nmethod = "kinematic"\n')
    return ["run", "--suite", str(suite), "--out", str(tmp / "out")], "not a plain name", {}


def case_robot_dotdot_cli(tmp: Path):
    suite = _suite(tmp, 'robots = ["g1"]\nmethods = ["kinematic"]\n')
    args = ["run", "--suite", str(suite), "--robots", "../../robots/g1", "--out", str(tmp / "out")]
    return args, "not a plain name", {}


def case_external_label(tmp: Path):
    (tmp / "ext").mkdir()
    suite = _suite(tmp, 'robots = ["g1"]\n[[external]]\nlabel = "../gmr"\nfolder = "ext"\n')
    return ["run", "--suite", str(suite), "--out", str(tmp / "out")], "label '../gmr'", {}


def case_clip_stem(tmp: Path):
    valid_bvh(tmp / "two words.bvh")
    suite = _suite(tmp, 'robots = ["g1"]\nmethods = ["kinematic"]\n', clip=False)
    suite.write_text('clips = ["two words.bvh"]\n' + suite.read_text())
    return ["run", "--suite", str(suite), "--out", str(tmp / "out")], "rename the file", {}


def case_out_subfolder_linked_away(tmp: Path):
    suite = _suite(tmp, 'robots = ["g1"]\nmethods = ["kinematic"]\n')
    (tmp / "elsewhere").mkdir()
    (tmp / "out").mkdir()
    (tmp / "out" / "rrd").symlink_to(tmp / "elsewhere")
    return ["run", "--suite", str(suite), "--out", str(tmp / "out")], "outside the run folder", {}


def case_retarget_robot_path(tmp: Path):
    valid_bvh(tmp / "c.bvh")
    return ["retarget", str(tmp / "c.bvh"), "--robot", "../robots/g1", "--method", "kinematic"], "plain name", {}


def case_npz_zip_bomb(tmp: Path):
    path = tmp / "bomb.npz"
    meta = b"{'descr': '<f8', 'fortran_order': False, 'shape': (17500000,), }"
    header = b"\x93NUMPY\x01\x00" + meta.ljust(118) + b"\n"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as z, z.open("joint_pos.npy", "w") as f:
        f.write(header)
        zeros = bytes(1 << 22)
        for _ in range(34):  # 143 MB of zeros, a few hundred kB on disk
            f.write(zeros)
    assert path.stat().st_size < 10 * 2**20
    return ["check", str(path), "--robot", "g1", "--format", "mjlab", "--fps", "30"], "decompresses to", {}


def case_pickle_shared_rows(tmp: Path):
    row = [0.0] * 1000
    path = tmp / "shared.pkl"
    path.write_bytes(pickle.dumps({"fps": 30, "dof_pos": [row] * 30_000}))  # one memo entry, 3e7 values
    assert path.stat().st_size < 10 * 2**20
    return ["check", str(path), "--robot", "g1"], "shared references", {}


def case_gmr_tiny_fps(tmp: Path):
    path = tmp / "slow.pkl"
    path.write_bytes(pickle.dumps({"fps": 1e-6, "dof_pos": np.zeros((10, 29))}))
    return ["check", str(path), "--robot", "g1"], "outside [1, 1000]", {}


def case_fifo_bvh(tmp: Path):
    path = tmp / "x.bvh"
    os.mkfifo(path)
    return ["clips", "info", str(path)], "not a regular file", {}


def case_huge_bvh_file(tmp: Path):
    path = tmp / "huge.bvh"
    with open(path, "wb") as f:  # sparse: 65 MiB on paper, nothing on disk
        f.write(b"HIERARCHY\n")
        f.truncate(65 * 2**20)
    return ["clips", "info", str(path)], "MiB a clip file may be", {}


def case_bvh_declares_hours(tmp: Path):
    lines = valid_bvh(tmp / "base.bvh")
    n = next(i for i, ln in enumerate(lines) if ln.startswith("Frames:"))
    lines[n] = "Frames: 100000000"
    path = tmp / "long.bvh"
    path.write_text("\n".join(lines) + "\n")
    return ["clips", "info", str(path)], "longer than the 300 s limit", {}


def case_deep_hierarchy(tmp: Path):
    depth = 10_000
    body = "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Yrotation Xrotation\n" for i in range(depth))
    text = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Yrotation Xrotation\n" + body + "}\n" * depth
    path = tmp / "deep.bvh"
    path.write_text(text + "}\nMOTION\nFrames: 1\nFrame Time: 0.01\n" + " ".join(["0"] * 3 * (depth + 1)) + "\n")
    return ["clips", "info", str(path)], "nested more than 128 deep", {}


def case_suite_missing_clip(tmp: Path):
    suite = _suite(tmp, 'robots = ["g1"]\nmethods = ["kinematic"]\n', clip=False)
    suite.write_text('clips = ["nowhere/gone.bvh"]\n' + suite.read_text())
    return ["run", "--suite", str(suite), "--out", str(tmp / "out")], "names no file or folder", {}


def case_robot_timestep(tmp: Path):
    folder = _robot_variant(tmp, "[mujoco]", "[mujoco]\ntimestep = 0.0")
    return ["robots", "check", "g1"], "mujoco.timestep: 0.0 is not a finite number", {"MIMICBENCH_ROBOTS": str(folder)}


def case_robot_nan_gain(tmp: Path):
    folder = _robot_variant(tmp, "kp_per_effort = 10.0", "kp_per_effort = nan")
    return ["robots", "check", "g1"], "gains.kp_per_effort: nan", {"MIMICBENCH_ROBOTS": str(folder)}


def case_robots_dir_nowhere(tmp: Path):
    return ["robots", "list"], "robot folder does not exist", {"MIMICBENCH_ROBOTS": str(tmp / "nowhere")}


def case_set_nan(tmp: Path):
    valid_bvh(tmp / "c.bvh")
    args = ["retarget", str(tmp / "c.bvh"), "--robot", "g1", "--method", "kinematic", "--set", "damping=nan"]
    return args, "damping = nan must be a finite number >= 0", {}


def case_check_rate_huge(tmp: Path):
    valid_bvh(tmp / "c.bvh")
    args = ["retarget", str(tmp / "c.bvh"), "--robot", "g1", "--method", "sequential", "--set", "check_rate_hz=1e9"]
    return args, "check_rate_hz must be in [1000, 20000]", {}


def case_kinematic_zero_iterations(tmp: Path):
    valid_bvh(tmp / "c.bvh")
    args = ["retarget", str(tmp / "c.bvh"), "--robot", "g1", "--method", "kinematic", "--set", "max_iterations=0"]
    return args, "max_iterations must be in [1, 1000]", {}


def case_suite_timeout_nan(tmp: Path):
    suite = _suite(tmp, 'robots = ["g1"]\nmethods = ["kinematic"]\ntimeout_s = nan\n')
    return ["run", "--suite", str(suite), "--out", str(tmp / "out")], "timeout_s must be a positive number", {}


def case_suite_setting_rejected_up_front(tmp: Path):
    suite = _suite(tmp, 'robots = ["g1"]\n[methods.alm]\nmargin = 2.0\n')
    return ["run", "--suite", str(suite), "--out", str(tmp / "out")], f"{suite}:3: alm: margin must be in (0, 1]", {}


def case_run_folder_in_use(tmp: Path):
    import fcntl

    suite = _suite(tmp, 'robots = ["g1"]\nmethods = ["kinematic"]\n')
    (tmp / "out").mkdir()
    fd = os.open(tmp / "out" / ".lock", os.O_RDWR | os.O_CREAT)
    os.write(fd, b"pid 1 since then\n")
    fcntl.flock(fd, fcntl.LOCK_EX)  # held by this test process until it ends the case
    tmp.joinpath("held.fd").write_text(str(fd))
    return ["run", "--suite", str(suite), "--out", str(tmp / "out")], "another mimicbench run (pid 1", {}


CASES: dict[str, Callable] = {name[5:]: fn for name, fn in sorted(globals().items()) if name.startswith("case_")}


@pytest.mark.parametrize("kind", sorted(CASES))
def test_hostile_input_is_one_line_exit_2_within_bounds(kind: str, tmp_path: Path) -> None:
    args, words, env = CASES[kind](tmp_path)
    (tmp_path / "cwd").mkdir(exist_ok=True)
    before = tree(tmp_path, tmp_path / "out")
    try:
        res, rss_kb = run_cli(tmp_path, args, env)
    finally:
        held = tmp_path / "held.fd"
        if held.exists():
            os.close(int(held.read_text()))
    assert res.returncode == 2, res.stderr
    assert res.stdout == ""
    assert res.stderr.startswith("mimicbench: error: ") and res.stderr.count("\n") == 1, res.stderr
    assert words in res.stderr, res.stderr
    assert "Traceback" not in res.stderr
    after = tree(tmp_path, tmp_path / "out")
    assert after - before <= {"rss.txt", "held.fd"}, after - before  # nothing outside --out, not in the cwd
    assert rss_kb < MAX_RSS_KB, f"peak RSS {rss_kb / 2**20:.2f} GB"


def test_every_class_of_the_issue_has_cases() -> None:
    classes = {
        "outside --out": {"label_dotdot", "robot_dotdot_cli", "external_label", "clip_stem", "retarget_robot_path"},
        "outside --out, linked": {"out_subfolder_linked_away"},
        "unbounded": {"npz_zip_bomb", "pickle_shared_rows", "gmr_tiny_fps", "fifo_bvh", "huge_bvh_file"},
        "unbounded, derived": {"bvh_declares_hours", "check_rate_huge"},
        "internal errors": {"deep_hierarchy", "suite_missing_clip", "robot_timestep", "robots_dir_nowhere"},
        "bad settings": {"set_nan", "suite_timeout_nan", "robot_nan_gain", "suite_setting_rejected_up_front"},
        "shared folder": {"run_folder_in_use"},
        "statuses": {"kinematic_zero_iterations"},
    }
    for names in classes.values():
        assert names <= set(CASES)


def test_json_stays_one_object_when_mujoco_warns(tmp_path: Path) -> None:
    """MuJoCo's warnings go to stderr: no MUJOCO_LOG.TXT in the cwd, stdout untouched."""
    script = (
        "import mujoco, sys\n"
        "from bench.robots import load_robot\n"
        "m = load_robot('g1').mj_model(); d = mujoco.MjData(m)\n"
        "d.qpos[:] = float('nan'); mujoco.mj_step(m, d)\n"
        "print(json.dumps({'warned': int(d.warning[mujoco.mjtWarning.mjWARN_BADQPOS].number)}))\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", "import json\n" + script], cwd=tmp_path, capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout) == {"warned": 1}
    assert "mimicbench: mujoco warning: Nan, Inf or huge value in QPOS" in res.stderr
    assert list(tmp_path.iterdir()) == []
