"""Robots: one TOML in robots/ each, built into Pinocchio and MuJoCo models from the same URDF.

    robot = load_robot("talos")      # cached per process
    robot.upper_model, robot.limits, robot.upper_rest_q, robot.keypoint_frames
    model = robot.mj_model()         # a fresh mujoco.MjModel; robot.mj has its addresses

See `Robot` for every attribute and robots/README.md for the TOML fields.
"""

from bench.robots.robot import Robot, load_robot, robot_names, robots_dir
from bench.robots.spec import RobotSpec, load_spec

__all__ = ["Robot", "RobotSpec", "load_robot", "load_spec", "robot_names", "robots_dir"]
