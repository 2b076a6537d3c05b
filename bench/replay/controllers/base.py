"""The controller protocol and the registry's table (bench.replay.controllers explains the seam);
the controllers import these from here, the package adds the look-up."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import numpy as np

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
    # bench.balance.LegMotion at every step: a whole-body plan's pelvis and legs (methods/alm_zmp.py,
    # bench.wholebody.timeline_legs), which the controllers follow; None: an upper-body plan
    legs: Any = None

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
