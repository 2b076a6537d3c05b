"""Shared fixtures and data locations.

Data come from environment variables, with the sibling `shared/` folder of the checkout as the
fall-back: the real clips from $MIMICBENCH_CLIPS (else ../shared/clips), GMR's outputs for them
from $MIMICBENCH_GMR_DIR (else `peers/gmr` beside the clips folder, else ../shared/peers/gmr).
Tests that need them skip cleanly when they are not there. Every test session gets its own cache
folder ($MIMICBENCH_CACHE: the demo clips and converted meshes it writes stay out of the user's).
"""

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


def gmr_dir() -> Path:
    """GMR's motion files for the shared clips (may not exist: the tests using it skip)."""
    env = os.environ.get("MIMICBENCH_GMR_DIR")
    if env:
        return Path(env)
    clips = shared_clips_dir()
    beside = clips.parent / "peers" / "gmr" if clips is not None else None
    return beside if beside is not None and beside.is_dir() else REPO_ROOT.parent / "shared" / "peers" / "gmr"


@pytest.fixture(scope="session", autouse=True)
def private_cache(tmp_path_factory: pytest.TempPathFactory):
    """$MIMICBENCH_CACHE at a temporary folder for the whole session (worker processes inherit it)."""
    old = os.environ.get("MIMICBENCH_CACHE")
    os.environ["MIMICBENCH_CACHE"] = str(tmp_path_factory.mktemp("mimicbench-cache"))
    yield Path(os.environ["MIMICBENCH_CACHE"])
    if old is None:
        os.environ.pop("MIMICBENCH_CACHE", None)
    else:
        os.environ["MIMICBENCH_CACHE"] = old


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
