"""Robot joints that plots and reports name (the right elbow of the seed's Fig. 2), read from the
robot's TOML rather than listed per robot: the joint that moves the link its `[retarget]`
correspondence binds to a human bone (e.g. `right_elbow = "arm_right_4_link"`: arm_right_4_joint)."""

from __future__ import annotations

from collections.abc import Sequence

from bench.robots.robot import load_robot, robot_names


def bound_joint(robot: str, bone: str) -> str | None:
    """The upper-body joint whose link the robot's TOML binds to the human `bone`, None when the
    robot is not in the robots folder or binds no link to that bone."""
    if robot not in robot_names():
        return None
    rob = load_robot(robot)
    frames = {b: f for chain in rob.spec.retarget.get("chain", []) for b, f in dict(chain.get("bones", {})).items()}
    model = rob.upper_model
    frame = frames.get(bone)
    if frame is None or not model.existFrame(frame):
        return None
    joint = model.frames[model.getFrameId(frame)].parentJoint
    return str(model.names[joint]) if joint > 0 else None


def right_elbow(joint_names: Sequence[str], robot: str = "") -> str | None:
    """The robot's right-elbow joint among `joint_names`: the one its TOML binds to the human's
    right elbow, else a name with right + elbow in it, else None."""
    names = list(joint_names)
    joint = bound_joint(robot, "right_elbow")
    if joint in names:
        return joint
    hits = [n for n in names if "right" in n.lower() and "elbow" in n.lower()]
    return hits[0] if hits else None
