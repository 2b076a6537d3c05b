"""`mimicbench check FILE`: the independent 1 kHz plan check of a motion file, any format.

Prints the import (robot, format, imported / ignored / held joints, the interpolation) and the
`plan` block (bench.plancheck.check_plan on the robot's upper-body model and limits). The
velocities and torques judged are those of the interpolating curve, sampled at 1 kHz.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from bench.commands import emit, to_jsonable
from bench.importers import load_motion_file
from bench.pipeline import PLAN_KEYS  # the plan block's fields, one list

JUDGED = "qd and qdd are the interpolation's derivatives, tau = RNEA(q, qd, qdd) on the fixed-base upper body"


def check(file: Path, robot: str | None, format: str, fps: float | None, as_json: bool) -> None:
    emit(check_file(file, robot, format, fps), as_json, _text)


def check_file(file: Path, robot: str | None = None, format: str = "auto", fps: float | None = None) -> dict[str, Any]:
    imported = load_motion_file(file, format=format, robot=robot, fps=fps)
    from bench.plancheck import check_plan
    from bench.robots import load_robot
    from bench.selfcollision import for_robot

    rob = load_robot(imported.robot)
    plan = check_plan(rob.upper_model, rob.limits, imported.motion, collision=for_robot(rob))
    out = imported.describe()
    out["judged"] = JUDGED
    out["plan"] = plan_block(plan)
    return out


def plan_block(plan: Any) -> dict[str, Any]:
    """The CONTRACT plan figures first, then the check's other scalar fields (the worst joints)."""
    fields = plan._asdict() if hasattr(plan, "_asdict") else dict(plan)
    block = {k: fields[k] for k in PLAN_KEYS if k in fields}
    for key, value in fields.items():
        if key in block:
            continue
        value = to_jsonable(value)
        flat_dict = isinstance(value, dict) and not any(isinstance(v, (list, dict)) for v in value.values())
        if isinstance(value, (str, int, float, bool)) or value is None or flat_dict:
            block[key] = value
    return block


def _text(obj: dict[str, Any]) -> str:
    plan = obj["plan"]
    lines = [
        f"file: {obj['file']}",
        f"format: {obj['format']}   robot: {obj['robot']}",
        f"frames: {obj['frames']} at {_num(obj['fps'])} fps ({obj['fps_source']}), "
        f"duration {_num(obj['duration_s'])} s",
        f"imported joints ({len(obj['imported_joints'])}): {', '.join(obj['imported_joints'])}",
        f"ignored ({len(obj['ignored_joints'])}): {', '.join(obj['ignored_joints']) or '-'}",
    ]
    if obj["held_joints"]:
        lines.append(f"held at rest ({len(obj['held_joints'])}): {', '.join(obj['held_joints'])}")
    lines += [f"interpolation: {obj['interpolation']}", f"judged: {obj['judged']}", "plan:"]
    lines += [f"  {k}: {_num(v)}" for k, v in plan.items()]
    return "\n".join(lines)


def _num(value: Any) -> str:
    if value is None or value == "":
        return "-"
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.4g}"
    return str(value)
