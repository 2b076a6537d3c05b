"""GMR's native pickle (github.com/YanjieZe/GMR): a dict with `fps`, `root_pos` [T, 3],
`root_rot` [T, 4] (xyzw), `dof_pos` [T, D] in the robot's documented order, and optional
`local_body_pos`, `link_body_list`. Read with the restricted unpickler only.

GMR's stock script writes `fps` 30 whatever the clip's rate, hence the `--fps` override.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.errors import BadInput
from bench.importers.mapping import Raw, check_finite, check_fps
from bench.importers.safe_pickle import safe_load

FORMAT = "gmr"
SUFFIXES = (".pkl", ".pickle")


def sniff(path: Path, head: bytes) -> bool:
    return head[:1] == b"\x80"  # a pickle's PROTO opcode


def read(path: Path, fps: float | None) -> Raw:
    data = safe_load(path)
    if not isinstance(data, dict):
        raise BadInput(f"a GMR pickle holds a dict, this one holds a {type(data).__name__}", path)
    missing = [k for k in ("dof_pos",) if k not in data]
    if missing or (fps is None and "fps" not in data):
        keys = ", ".join(map(str, data))
        raise BadInput(f"not a GMR motion: no {', '.join(missing or ['fps'])} (keys: {keys})", path)
    q = _array(path, data, "dof_pos", 2)
    n = len(q)
    root_pos = _array(path, data, "root_pos", 2, (n, 3)) if data.get("root_pos") is not None else None
    root_rot = _array(path, data, "root_rot", 2, (n, 4)) if data.get("root_rot") is not None else None
    if fps is not None:
        rate, source = check_fps(path, fps, "--fps"), "--fps"
    else:
        rate, source = check_fps(path, data["fps"], "the file's fps"), "file"
    return Raw(
        q=q,
        joint_names=None,
        fps=rate,
        fps_source=source,
        root_pos=root_pos,
        root_quat_wxyz=None if root_rot is None else root_rot[:, [3, 0, 1, 2]],
    )


def _array(path: Path, data: dict, key: str, ndim: int, shape: tuple[int, int] | None = None) -> np.ndarray:
    try:
        value = np.asarray(data[key], dtype=float)
    except (TypeError, ValueError):
        raise BadInput(f"{key} is not a numeric array", path) from None
    if value.ndim != ndim or (shape is not None and value.shape != shape):
        want = f"[{shape[0]}, {shape[1]}]" if shape else f"{ndim}-D"
        raise BadInput(f"{key} has shape {list(value.shape)}, expected {want}", path)
    check_finite(path, key, value)
    return value
