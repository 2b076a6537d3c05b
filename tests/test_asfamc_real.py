"""The ASF/AMC reader on CMU's own files, checked against the BVH conversions of the same trials."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest

from bench.clips import HumanMotion, load_clip
from bench.clips.asfamc import amc_to_raw, read_amc, read_asf
from bench.clips.build import build_human
from bench.clips.conventions import CANONICAL

PAIRS = {"02_05": "cmu_02_05_punch_strike.bvh", "02_07": "cmu_02_07_swordplay.bvh"}
FRAMES = {"02_05": 1854, "02_07": 2251, "135_06": 3261}  # PROVENANCE.md
UPPER = {"neck", "head"} | {f"{s}_{p}" for s in ("left", "right") for p in ("clavicle", "shoulder", "elbow", "wrist")}


@cache
def clip(path: str) -> HumanMotion:
    return load_clip(path)


@cache
def amc_without_thorax(path: str) -> HumanMotion:
    """The AMC read with the ASF thorax bone shortened to zero, as CMU's BVH conversion has it."""
    skeleton = read_asf(Path(path).with_name("02.asf"))
    bones = dict(skeleton.bones)
    bones["thorax"] = bones["thorax"]._replace(length=0.0)
    skeleton = skeleton._replace(bones=bones)
    return build_human(amc_to_raw(skeleton, read_amc(path, skeleton)), path)


@pytest.mark.parametrize("trial", sorted(FRAMES))
def test_frames_units_and_pose(asfamc_dir: Path, trial: str) -> None:
    human = clip(str(asfamc_dir / f"{trial}.amc"))
    assert human.format == "asf/amc"
    assert human.file_frames == human.frames == FRAMES[trial]
    assert human.dropped_frames == ()
    assert human.fps == 120
    assert human.convention == "cmu_asf"
    assert human.units_to_m == pytest.approx(0.0254 / 0.45)  # `:units length 0.45`
    assert human.up_axis == "Y"
    z = {k: human.position(k)[0, 2] for k in ("head", "pelvis", "left_ankle", "right_ankle")}
    assert z["head"] > z["pelvis"] > max(z["left_ankle"], z["right_ankle"])
    assert 0.8 <= z["pelvis"] <= 1.05
    # PROVENANCE: head tip to the lowest foot point at frame 1 is about 1.57 m (02) and 1.58 m (135)
    assert human.end_sites["head"][0, 2] == pytest.approx(1.575, abs=0.03)


@pytest.mark.parametrize("trial", sorted(PAIRS))
def test_amc_matches_bvh(asfamc_dir: Path, clips_dir: Path, trial: str) -> None:
    """AMC frame k = BVH row k (BVH row 0, the added T-pose, is dropped): same rotations; joints
    below the chest within 1 mm; the neck, head and arms are offset by exactly the ASF thorax bone,
    which CMU's BVH conversion leaves out (its Neck and LeftShoulder sit at Spine1's origin)."""
    amc = clip(str(asfamc_dir / f"{trial}.amc"))
    bvh = clip(str(clips_dir / PAIRS[trial]))
    assert amc.frames == bvh.frames
    thorax_m = read_asf(asfamc_dir / "02.asf").bones["thorax"].length * amc.units_to_m
    for key in CANONICAL:
        gap = np.linalg.norm(amc.position(key) - bvh.position(key), axis=1)
        if key in UPPER:
            assert np.allclose(gap, thorax_m, atol=1e-3), key
        else:
            assert gap.max() < 1e-3, key
        rel = np.swapaxes(amc.rotation(key), -1, -2) @ bvh.rotation(key)
        assert np.allclose(rel, np.eye(3), atol=1e-5), key

    fixed = amc_without_thorax(str(asfamc_dir / f"{trial}.amc"))
    for key in CANONICAL:
        assert np.linalg.norm(fixed.position(key) - bvh.position(key), axis=1).max() < 1e-3, key
    bvh_tip = bvh.end_sites["Head"]
    assert np.linalg.norm(fixed.end_sites["head"] - bvh_tip, axis=1).max() < 1e-3
