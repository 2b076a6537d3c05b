"""The replay's controllers behind one seam, and their registry.

A controller sees the robot, the replay model, the timeline of the plan (the upper-body
reference at every step) and, if it runs closed loop, the simulated state as time goes; it
returns the actuator commands. `prepare(setup)` may precompute whatever it can and returns a
`Command`: either every control in advance (`ctrl` [T, nu], open loop, run in C by
mujoco.rollout) or a `policy` called at every simulation step with the step index and the
simulated state (closed loop; it may recompute its commands only every `period_steps`). It must
not see anything a real controller could not: the state of the past and present, the plan (its
future included: a robot knows its own plan), never a disturbance to come.

Register one with `register(controller)`; `get(name)` looks one up.
"""

from __future__ import annotations

from bench.errors import BadInput
from bench.replay.controllers.base import _REGISTRY, Command, Controller, ControlSetup, Policy, register

__all__ = ["Command", "ControlSetup", "Controller", "Policy", "get", "names", "register"]


def names() -> list[str]:
    _load_builtin()
    return list(_REGISTRY)


def get(name: str) -> Controller:
    _load_builtin()
    if name not in _REGISTRY:
        raise BadInput(f"unknown controller {name!r} (known: {', '.join(_REGISTRY)})")
    return _REGISTRY[name]


def _load_builtin() -> None:
    from bench.replay.controllers import carttable, held, wbc  # noqa: F401 - they register themselves
