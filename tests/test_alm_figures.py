"""The seed's Fig. 2 plot."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import matplotlib.image as mpimg  # noqa: E402
from test_alm import hold_profile, pendulum_problem  # noqa: E402

from bench.figures import fig2, right_elbow  # noqa: E402
from methods import alm  # noqa: E402


def test_fig2_draws_a_png(tmp_path):
    q_ref = hold_profile(1.5, ramp_s=0.5, hold_s=0.5)
    p = pendulum_problem(q_ref, 100.0, tau_max=100.0, qd_max=2.0)
    r = alm.retarget(p, alm.Config())
    path = fig2(p, r.motion, tmp_path / "fig2.png")
    img = mpimg.imread(path)
    assert img.shape[0] > 500 and img.shape[1] > 500
    assert img[..., :3].std() > 0.05  # not a blank canvas


def test_right_elbow_names():
    assert right_elbow(("a", "arm_right_4_joint"), "talos") == "arm_right_4_joint"
    assert right_elbow(("left_elbow_joint", "right_elbow_joint"), "g1") == "right_elbow_joint"
    assert right_elbow(("x", "r_Right_Elbow"), "other") == "r_Right_Elbow"
    assert right_elbow(("x", "y"), "other") == "x"
