"""Physics validation: replay a planned motion on the MuJoCo robot standing on the floor.

Protocol (issue 5): the robot floats freely on the floor at 1 kHz. It starts standing at rest,
moves to the motion's start posture (within half its velocity limits) and settles there
(`settle_s`), plays the motion, comes to rest if it ends moving (`stop_s`), then holds the end
posture `hold_s` (bench.replay.timeline). A controller (bench.replay.controllers) commands the
actuators: `held` (legs held at the standing posture by PD plus the inverse-dynamics feed-forward
that keeps them there, upper body PD plus the plan's RNEA torque; open loop), `cart-table` (the
legs move the pelvis so that the plan's ZMP stays in the soles, the seed's section VII; open
loop) or `wbc` (a whole-body inverse-dynamics QP every control step with balance feedback;
closed loop). The three actuators of a joint add up and MuJoCo clamps the sum at the joint's
effort limit, so saturation is physical. The plan's own rigid-body ZMP (bench.planzmp) is
reported beside the measured one: where it leaves the soles, the command itself tips a robot
whose legs are held. Every figure is scored up to a fall, and the simulation stops 0.5 s after it
(`stop_after_fall_s`, bench.replay.simulate).

Parts: `model` (the MuJoCo model with the replay's sensors), `timeline` (settle / play / stop /
hold), `simulate` (open loop by mujoco.rollout, closed loop by stepping), `scoring` (the
metrics), `controllers/`, `core` (the protocol on a Robot).
"""

from bench.replay.controllers.held import leg_feed_forward
from bench.replay.core import ReplayResult, replay, resolve_controller
from bench.replay.model import RATE_HZ, ReplayModel, SimLayout, replay_model, robot_layout, robot_spec
from bench.replay.scoring import ReplaySeries, floor_wrench, score
from bench.replay.simulate import Trace, run_controls, run_policy, simulate
from bench.replay.timeline import Timeline, _quintic_to_rest, timeline

__all__ = [
    "RATE_HZ",
    "ReplayModel",
    "ReplayResult",
    "ReplaySeries",
    "SimLayout",
    "Timeline",
    "Trace",
    "_quintic_to_rest",
    "floor_wrench",
    "leg_feed_forward",
    "replay",
    "replay_model",
    "resolve_controller",
    "robot_layout",
    "robot_spec",
    "run_controls",
    "run_policy",
    "score",
    "simulate",
    "timeline",
]
