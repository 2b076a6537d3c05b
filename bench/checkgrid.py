"""The plan check's time grid: `rate_hz` samples a second over [t_start, t_end], both ends
included (at least two). bench.plancheck samples a motion on it; the methods that constrain or
measure what the check will see (alm's dense check, sequential's stages) use the same one."""

from __future__ import annotations

import numpy as np


def check_grid(t_start: float, t_end: float, rate_hz: float = 1000.0) -> np.ndarray:
    n = max(2, int(np.ceil((t_end - t_start) * rate_hz)) + 1)
    return np.linspace(t_start, t_end, n)
