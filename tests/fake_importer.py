"""A test-only importer, one module (registered by test_seams.py with bench.importers.register):
a `.tsv` file of joint angles (rad), the first row the joint names, one row a frame, 50 fps."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.errors import BadInput
from bench.importers.mapping import Raw

FORMAT = "tsv"
SUFFIXES = (".tsv",)
FPS = 50.0


def read(path: Path, fps: float | None) -> Raw:
    lines = path.read_text().splitlines()
    if len(lines) < 2:
        raise BadInput("a .tsv motion needs a header and rows", path)
    names = tuple(lines[0].split("\t"))
    q = np.array([[float(v) for v in line.split("\t")] for line in lines[1:]])
    return Raw(q=q, joint_names=names, fps=fps or FPS, fps_source="--fps" if fps else "file")
