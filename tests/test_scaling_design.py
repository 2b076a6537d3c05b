"""benchmarks/scaling.py's constant-content windows: every period the same frames, no jumps at the joins."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from tests.test_reference import clip, toy  # noqa: F401 (fixtures)


def _scaling():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "scaling.py"
    spec = importlib.util.spec_from_file_location("scaling_bench", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_constant_content_repeats_a_palindrome_of_the_piece(clip):  # noqa: F811
    human = clip[1]
    scaling = _scaling()
    dt = float(np.median(np.diff(human.times)))
    a, b = float(human.times[2]), float(human.times[12])  # a piece of 11 frames
    cut = scaling.constant_content(human, a, b, 50 * dt)
    assert cut.frames == 51 and np.allclose(np.diff(cut.times), dt)
    period = 20  # 11 frames forward, 9 back (the turn frames not repeated)
    P = cut.positions
    assert np.array_equal(P[:period], P[period : 2 * period])
    assert np.array_equal(P[0], human.positions[2]) and np.array_equal(P[10], human.positions[12])
    assert np.array_equal(P[11], human.positions[11]) and np.array_equal(P[19], human.positions[3])
    # consecutive frames of the cut are consecutive frames of the clip: no jump at any join
    step = np.abs(np.diff(P, axis=0)).max()
    assert step <= np.abs(np.diff(human.positions, axis=0)).max() + 1e-12
