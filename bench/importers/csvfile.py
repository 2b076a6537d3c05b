"""BeyondMimic / LAFAN-style CSV (e.g. the LAFAN1 G1 retargeting data set): headerless rows of
root x, y, z (m), root quaternion x, y, z, w, then joint angles (rad) in the robot's documented
order; one row a frame. The file carries no rate: `--fps` is required.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.errors import BadInput
from bench.importers.mapping import Raw, check_fps

FORMAT = "csv"
SUFFIXES = (".csv",)
ROOT_COLUMNS = 7  # x y z qx qy qz qw


def sniff(path: Path, head: bytes) -> bool:
    """A text file of numbers named .txt or nothing."""
    return path.suffix.lower() in (".txt", "") and bool(head) and head[:1] in b"+-.0123456789"


def read(path: Path, fps: float | None) -> Raw:
    if fps is None:
        raise BadInput("a CSV motion carries no frame rate: give --fps", path)
    rate = check_fps(path, fps, "--fps")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise BadInput(f"cannot read as text ({exc})", path) from None
    rows, width = [], None
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        fields = line.split(",")
        row = []
        for col, field in enumerate(fields, start=1):
            try:
                value = float(field)
            except ValueError:
                raise BadInput(
                    f"column {col}: {field.strip()[:30]!r} is not a number (the CSV is headerless: "
                    "root xyz, root quaternion xyzw, joint angles)",
                    path,
                    lineno,
                ) from None
            if not np.isfinite(value):
                raise BadInput(f"column {col}: {field.strip()} is not a finite number", path, lineno)
            row.append(value)
        if width is None:
            width = len(fields)
            if width <= ROOT_COLUMNS:
                raise BadInput(
                    f"{width} columns: a motion row is root xyz, root quaternion xyzw, then joint angles",
                    path,
                    lineno,
                )
        elif len(fields) != width:
            raise BadInput(f"{len(fields)} columns, the first row has {width}", path, lineno)
        rows.append(row)
    if not rows:
        raise BadInput("the CSV holds no rows", path)
    data = np.asarray(rows)
    return Raw(
        q=data[:, ROOT_COLUMNS:],
        joint_names=None,
        fps=rate,
        fps_source="--fps",
        root_pos=data[:, :3],
        root_quat_wxyz=data[:, [6, 3, 4, 5]],
    )


def write(path: str | Path, root_pos: np.ndarray, root_quat_xyzw: np.ndarray, q: np.ndarray) -> Path:
    """Write rows in this format (tests, and converting our motions for other tools)."""
    path = Path(path)
    data = np.concatenate([root_pos, root_quat_xyzw, q], axis=1)
    np.savetxt(path, data, delimiter=",", fmt="%.17g")
    return path
