"""The generated demo clips: deterministic, read like CMU files, human-looking and human-fast."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.clips import demo, find_clips, load_clip


@pytest.fixture(scope="module")
def demo_dir() -> Path:
    return demo.demo_clips_dir()


def test_written_once_and_deterministic(demo_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    names = sorted(p.name for p in find_clips([]))
    assert names == sorted(f"{c.name}.bvh" for c in demo.DEMOS)
    assert find_clips([]) == find_clips([demo_dir])
    before = {p.name: p.stat().st_mtime_ns for p in demo_dir.glob("*.bvh")}
    assert demo.demo_clips_dir() == demo_dir
    assert {p.name: p.stat().st_mtime_ns for p in demo_dir.glob("*.bvh")} == before  # not rewritten
    monkeypatch.setenv("MIMICBENCH_CACHE", str(tmp_path))
    fresh = demo.demo_clips_dir()
    assert fresh == tmp_path / "demo-clips"
    for p in demo_dir.glob("*.bvh"):
        assert (fresh / p.name).read_bytes() == p.read_bytes()


@pytest.mark.parametrize("clip", demo.DEMOS, ids=lambda c: c.name)
def test_demo_clip_is_a_plausible_human(clip: demo.DemoClip, demo_dir: Path) -> None:
    human = load_clip(demo_dir / f"{clip.name}.bvh")
    assert human.convention == "cmu_mb" and human.up_axis == "Y"
    assert human.units_to_m == pytest.approx(0.0254 / 0.45)
    assert human.dropped_frames == (0,)  # the CMU-style T-pose row
    assert 4.0 <= human.duration_s <= 8.0 and human.fps == 60
    z = {k: human.position(k)[:, 2] for k in ("head", "pelvis", "left_ankle", "right_ankle")}
    assert np.all(z["head"] > z["pelvis"] + 0.4) and np.all(z["pelvis"] > z["left_ankle"] + 0.7)
    assert 0.9 <= z["pelvis"][0] <= 1.0
    for side in ("left", "right"):
        wrist = human.position(f"{side}_wrist")
        speed = np.linalg.norm(np.diff(wrist, axis=0), axis=1) * human.fps
        assert speed.max() < 5.0  # m/s; human punches reach 5-9, the fastest shared clip 7
        assert np.all(wrist[:, 2] > 0.5)
        # elbows bend the human way: the forearm never folds back through the upper arm
        s, e = human.position(f"{side}_shoulder"), human.position(f"{side}_elbow")
        angle = np.degrees(np.arccos(np.clip(np.sum((e - s) * (wrist - e), 1) / 0.28 / 0.25, -1, 1)))
        assert angle.max() < 150
        R = human.local_rotations[:, human.index(f"{side}_shoulder")]
        step = np.arccos(np.clip((np.trace(np.swapaxes(R[:-1], -1, -2) @ R[1:], axis1=1, axis2=2) - 1) / 2, -1, 1))
        assert np.degrees(step).max() < 15  # continuous: no IK flips between frames
    moving = {
        "demo_jab_cross": ("left_wrist", "right_wrist"),
        "demo_wave_two_arms": ("left_wrist", "right_wrist"),
        "demo_slow_reach": ("right_wrist",),
    }[clip.name]
    for key in moving:
        assert np.ptp(human.position(key), axis=0).max() > 0.3  # the hand really travels


def test_jab_cross_punches_forward(demo_dir: Path) -> None:
    human = load_clip(demo_dir / "demo_jab_cross.bvh")
    for side in ("left", "right"):
        reach = human.position(f"{side}_wrist")[:, 0] - human.position("pelvis")[:, 0]
        assert reach.max() > 0.45  # fully out in front (+X: the performer faces +X)
        assert np.sum(np.diff((reach > 0.4).astype(int)) == 1) == 3  # three punches per hand


def test_wave_goes_overhead(demo_dir: Path) -> None:
    human = load_clip(demo_dir / "demo_wave_two_arms.bvh")
    head_top = human.end_sites["Head"][:, 2]
    assert (human.position("left_wrist")[:, 2] > head_top).mean() > 0.3
