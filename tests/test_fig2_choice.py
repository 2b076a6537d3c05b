"""Fig. 2's joint chosen by motion range, and the replay's clip lookup for the human skeleton."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from bench.cli import main
from bench.commands.replay import clip_of
from bench.figures import choose_joint

NAMES = ("torso_1_joint", "arm_left_4_joint", "arm_right_4_joint")


def _q_c(left: float, right: float, torso: float = 0.1) -> np.ndarray:
    t = np.linspace(0.0, 1.0, 50)[:, None]
    return np.sin(np.pi * t) * np.array([torso, left, right])


def test_the_right_elbow_when_the_clip_moves_it_else_the_elbow_that_moves():
    assert choose_joint(NAMES, _q_c(1.0, 0.9), "talos").joint == "arm_right_4_joint"
    left = choose_joint(NAMES, _q_c(2.0, 0.01), "talos")  # a punch thrown with the left hand
    assert left.joint == "arm_left_4_joint" and left.range_rad == pytest.approx(2.0, rel=1e-3)
    assert "left elbow" in left.why
    assert choose_joint(NAMES, _q_c(2.0, 0.01), "talos", prefer="torso_1_joint").joint == "torso_1_joint"
    with pytest.raises(ValueError, match="no joint"):
        choose_joint(NAMES, _q_c(1, 1), "talos", prefer="knee")
    # no elbow at all: the joint with the largest range
    assert choose_joint(("a", "b"), np.array([[0.0, 0.0], [0.1, 0.5]])).joint == "b"


def test_the_clip_to_draw(tmp_path):
    clip = tmp_path / "c.bvh"
    clip.write_text("x")
    stored = SimpleNamespace(meta={"clip_path": str(clip)}, clip="nothing_like_it")
    assert clip_of(stored) == clip
    other = tmp_path / "other.bvh"
    assert clip_of(stored, other) == other  # --clip wins
    gone = SimpleNamespace(meta={"clip_path": str(tmp_path / "moved.bvh")}, clip="")
    assert clip_of(gone) is None


def test_replay_with_a_missing_clip_is_bad_input(tmp_path, capsys):
    from bench.motion import Motion, save_motion
    from bench.robots import load_robot

    robot = load_robot("g1")
    t = np.linspace(0.0, 0.2, 5)
    q = np.tile(robot.upper_rest_q, (len(t), 1))
    path = save_motion(tmp_path / "m.npz", Motion.from_samples(t, q, robot.upper_joint_names, robot="g1"), 0 * q)
    assert main(["replay", str(path), "--clip", str(tmp_path / "nope.bvh"), "--json"]) == 2
    err = capsys.readouterr().err
    assert "nope.bvh" in err and "--clip" in err
