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

from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import numpy as np

from bench.errors import BadInput

if TYPE_CHECKING:
    from bench.planzmp import PlanZmp
    from bench.replay.model import ReplayModel
    from bench.replay.timeline import Timeline


class ControlSetup(NamedTuple):
    """What a controller may know before the replay starts."""

    robot: Any  # bench.robots.Robot
    rm: ReplayModel
    timeline: Timeline  # the upper-body reference, tracked-joint order
    tau_ff: np.ndarray  # [T, J] the plan's torque (RNEA of the fixed-base upper-body model)
    coarse: np.ndarray  # step indices every 10 ms (and the last): where the plan's ZMP and the balance are computed

    @property
    def scored(self) -> np.ndarray:
        """The coarse steps of the scored window (from the end of the settling)."""
        return self.coarse[self.coarse >= min(self.timeline.n_settle, self.timeline.steps - 1)]


class Policy(Protocol):
    period_steps: int  # the control period in simulation steps (what it says it runs at)

    def __call__(self, k: int, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """The controls [nu] at step k for the MuJoCo state (qpos, qvel) at that instant."""
        ...

    def figures(self) -> dict[str, Any]:
        """The controller's own figures after the replay (solve times, failures, ...)."""
        ...


class Command(NamedTuple):
    ctrl: np.ndarray | None  # [T, nu] every control in advance (open loop), or None
    policy: Policy | None  # closed loop, or None
    plan_zmp: PlanZmp  # the plan's rigid-body ZMP as this controller commands it
    metrics: dict[str, Any]  # what the controller adds to the replay's metrics


class Controller(Protocol):
    name: str
    description: str

    def prepare(self, setup: ControlSetup) -> Command: ...


_REGISTRY: dict[str, Controller] = {}


def register(controller: Controller) -> Controller:
    _REGISTRY[controller.name] = controller
    return controller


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
