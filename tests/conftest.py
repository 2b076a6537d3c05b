"""Shared fixtures: the real clips (../shared/clips or $MIMICBENCH_CLIPS) and the robots."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from bench.paths import REPO_ROOT


def shared_clips_dir() -> Path | None:
    env = os.environ.get("MIMICBENCH_CLIPS")
    candidates = [Path(p) for p in env.split(os.pathsep) if p] if env else []
    candidates.append(REPO_ROOT.parent / "shared" / "clips")
    for path in candidates:
        if path.is_dir() and any(path.glob("*.bvh")):
            return path.resolve()
    return None


@pytest.fixture(scope="session")
def clips_dir() -> Path:
    path = shared_clips_dir()
    if path is None:
        pytest.skip("the shared clips are not here (set MIMICBENCH_CLIPS)")
    return path


@pytest.fixture(scope="session")
def asfamc_dir(clips_dir: Path) -> Path:
    path = clips_dir / "asfamc"
    if not path.is_dir():
        pytest.skip("no asfamc/ folder beside the shared clips")
    return path
