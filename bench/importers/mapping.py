"""From a file's columns to the robot's upper-body motion: robot choice, joint matching by name.

Formats that carry no joint names (GMR pickle, BeyondMimic/LAFAN CSV, mjlab npz without names)
list the robot's joints in its documented order: `documented_joint_order(robot)`, the actuated
joints of the robot's full model (free-flyer excluded, locked joints removed) in model order. For
G1 that is example-robot-data's g1_29dof_rev_1_0.urdf order, which is GMR's 29-dof order one to one
(left leg, right leg, waist yaw/roll/pitch, left arm, right arm).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from bench.errors import BadInput
from bench.limits import check_rate


class Raw(NamedTuple):
    """What a format reader found in a file, before it is matched to a robot."""

    q: np.ndarray | None  # [T, D] joint samples (rad); None when `motion` is given
    joint_names: tuple[str, ...] | None  # None: the robot's documented order
    fps: float | None
    fps_source: str  # "file", "--fps", "times"
    root_pos: np.ndarray | None = None  # [T, 3]
    root_quat_wxyz: np.ndarray | None = None  # [T, 4]
    robot_hint: str = ""  # robot named by the file
    motion: Any = None  # bench.motion.Motion with its exact spline (our own npz)
    method: str = ""
    clip: str = ""
    meta: dict | None = None


def documented_joint_order(robot: Any) -> tuple[str, ...]:
    """The column order of name-less formats for `robot`: its full model's actuated joints
    (`Robot.joint_names`, full_model order)."""
    names = getattr(robot, "joint_names", None)
    if names:
        return tuple(names)
    model = robot.full_model
    return tuple(model.names[i] for i in range(1, model.njoints) if model.joints[i].nv == 1)


def load_robot_named(name: str) -> Any:
    from bench.robots import load_robot, robot_names

    names = robot_names()
    if name not in names:
        raise BadInput(f"unknown robot {name!r} (robots: {', '.join(names)})")
    return load_robot(name)


def choose_robot(path: Path, robot: str | Any | None, raw: Raw) -> Any:
    """The robot given, else the one the file names, else the only one whose joints fit the file."""
    if robot is not None and not isinstance(robot, str):
        return robot
    name = robot or raw.robot_hint
    if name:
        return load_robot_named(name)
    from bench.robots import load_robot, robot_names

    fits = []
    for candidate in robot_names():
        r = load_robot(candidate)
        if raw.joint_names is not None:
            if _match(raw.joint_names, r.upper_joint_names):
                fits.append(candidate)
        elif raw.q is not None and raw.q.shape[1] == len(documented_joint_order(r)):
            fits.append(candidate)
    if len(fits) != 1:
        width = "" if raw.q is None else f" ({raw.q.shape[1]} joint columns)"
        which = f"several robots fit ({', '.join(fits)})" if fits else "no robot fits it"
        raise BadInput(f"the file names no robot and {which}{width}: give --robot", path)
    return load_robot(fits[0])


def _key(name: str) -> str:
    return name.removesuffix("_joint")


def _match(file_names: tuple[str, ...], robot_names: tuple[str, ...]) -> dict[str, int]:
    """{robot joint: file column} by name (exact, else ignoring a `_joint` suffix)."""
    exact = {n: i for i, n in enumerate(file_names)}
    loose = {_key(n): i for i, n in enumerate(file_names)}
    out = {}
    for name in robot_names:
        if name in exact:
            out[name] = exact[name]
        elif _key(name) in loose:
            out[name] = loose[_key(name)]
    return out


class Mapping(NamedTuple):
    columns: dict[str, int]  # upper joint -> file column
    imported: tuple[str, ...]  # upper joints found in the file, in robot order
    held: tuple[str, ...]  # upper joints absent from the file: held at the rest posture
    ignored: tuple[str, ...]  # file joints the standing protocol does not use (+ "root")


def map_joints(path: Path, robot: Any, raw: Raw, n_cols: int) -> Mapping:
    upper = tuple(robot.upper_joint_names)
    if raw.joint_names is None:
        order = documented_joint_order(robot)
        if n_cols != len(order):
            raise BadInput(
                f"{n_cols} joint columns, but {robot.name} has {len(order)} joints in its documented order "
                f"({order[0]} ... {order[-1]})",
                path,
            )
        names = order
    else:
        names = raw.joint_names
        if len(names) != n_cols:
            raise BadInput(f"{len(names)} joint names for {n_cols} joint columns", path)
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise BadInput(f"joint names repeat: {', '.join(dup)}", path)
    columns = _match(names, upper)
    if not columns:
        raise BadInput(
            f"no joint of the file matches {robot.name}'s upper body ({', '.join(upper[:3])}, ...); "
            f"the file has {', '.join(names[:3])}{', ...' if len(names) > 3 else ''}",
            path,
        )
    used = set(columns.values())
    ignored = tuple(n for i, n in enumerate(names) if i not in used)
    if raw.root_pos is not None or raw.root_quat_wxyz is not None:
        ignored = ("root", *ignored)
    return Mapping(
        columns=columns,
        imported=tuple(n for n in upper if n in columns),
        held=tuple(n for n in upper if n not in columns),
        ignored=ignored,
    )


def check_finite(path: Path, what: str, values: np.ndarray) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        frame = int(np.argwhere(bad)[0][0])
        raise BadInput(f"{what} holds NaN or infinite values (first at frame {frame})", path)


def check_fps(path: Path, fps: Any, source: str) -> float:
    try:
        value = float(np.asarray(fps, dtype=float).reshape(-1)[0])
    except (TypeError, ValueError, IndexError):
        raise BadInput(f"fps ({source}) is not a number: {fps!r}", path) from None
    if not np.isfinite(value) or value <= 0:
        raise BadInput(f"fps ({source}) must be a positive number, got {value}", path)
    return check_rate(path, value, source)
