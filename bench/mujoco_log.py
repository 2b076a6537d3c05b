"""MuJoCo's warnings go to stderr, never to a MUJOCO_LOG.TXT in the current folder.

MuJoCo's default warning handler appends to MUJOCO_LOG.TXT in the working directory (and prints
to stdout, where it would break `--json`). `route_warnings()` installs a handler that writes one
line `mimicbench: mujoco warning: ...` to stderr instead; it is called wherever a MuJoCo model is
built (bench.robots.Robot) and by the CLI, so every process that simulates has it.
"""

from __future__ import annotations

import functools
import sys


def _to_stderr(message: str) -> None:
    sys.stderr.write(f"mimicbench: mujoco warning: {' '.join(str(message).split())}\n")


@functools.cache
def route_warnings() -> None:
    import mujoco

    mujoco.set_mju_user_warning(_to_stderr)
