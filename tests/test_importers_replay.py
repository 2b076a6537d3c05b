"""Imported motions replay under the standing protocol: the GMR outputs, and one known motion
written in every format giving the same replay metrics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from contract import REPLAY_KEYS
from test_importers import GMR_DIR, write_all

from bench.importers import load_motion_file
from bench.robots import load_robot


@pytest.fixture(scope="module")
def replay():
    from bench.replay import replay

    return replay


@pytest.mark.parametrize("stem", ["cmu_02_05_punch_strike", "bandai2_wave_right_hand_normal_001"])
def test_gmr_outputs_replay_on_g1(stem: str, replay) -> None:
    path = GMR_DIR / f"{stem}.pkl"
    if not path.is_file():
        pytest.skip(f"no GMR output at {path}")
    imp = load_motion_file(path, robot="g1")
    m = replay(load_robot("g1"), imp.motion).metrics
    for key in REPLAY_KEYS:
        assert key in m, key
        if key == "fall_time_s" and not m["fell"]:
            assert m[key] is None  # no fall, no time
        elif key == "controller":
            assert m[key] == "held"
        elif key not in ("fell", "success"):
            assert np.isfinite(m[key]), key
    assert m["planned_sim_time_s"] == pytest.approx(imp.motion.duration_s + 2.0, abs=0.01)  # settle + hold, 1 s each
    stop = m["fall_replay_time_s"] + 0.501 if m["fell"] else np.inf  # it stops 0.5 s after a fall
    assert m["sim_time_s"] == pytest.approx(min(stop, m["planned_sim_time_s"]))


def test_every_format_replays_to_the_same_metrics(tmp_path: Path, replay) -> None:
    robot = load_robot("g1")
    files = write_all(tmp_path, robot, n=26)
    metrics = {}
    for fmt, path in files.items():
        imp = load_motion_file(path, robot="g1", fps=50.0 if fmt == "csv" else None)
        metrics[fmt] = replay(robot, imp.motion).metrics
    ref = metrics["npz"]
    assert ref["joint_rmse_rad"] > 0 and ref["max_torque_demand_ratio"] > 0  # the robot moved
    for fmt, m in metrics.items():
        for key in REPLAY_KEYS:
            if key == "wall_time_s":
                continue
            if ref[key] is None or isinstance(ref[key], (bool, str)):
                assert m[key] == ref[key], (fmt, key)
                continue
            assert m[key] == pytest.approx(ref[key], rel=1e-6, abs=1e-9), (fmt, key)
