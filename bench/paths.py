"""Where things live: the repository's data folders, the clip search path, the cache."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
CATALOG_PATH = REPO_ROOT / "clips" / "catalog.toml"


def robots_dir() -> Path:
    """The robot folder: $MIMICBENCH_ROBOTS (read at each call), else the repository's robots/."""
    env = os.environ.get("MIMICBENCH_ROBOTS")
    return Path(env) if env else REPO_ROOT / "robots"


def cache_dir() -> Path:
    """A per-user cache outside the repository (converted meshes, generated demo clips)."""
    base = os.environ.get("MIMICBENCH_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "mimicbench"
    )
    path = Path(base)
    path.mkdir(parents=True, exist_ok=True)
    return path


def clip_search_path(clips: list[Path] | None = None) -> list[Path]:
    """CONTRACT: every `--clips DIR` given, else `$MIMICBENCH_CLIPS`, else the demo clips.

    An empty list means "use the generated demo clips" (see `bench.clips.demo`).
    """
    if clips:
        return [Path(c) for c in clips]
    env = os.environ.get("MIMICBENCH_CLIPS")
    if env:
        return [Path(p) for p in env.split(os.pathsep) if p]
    return []
