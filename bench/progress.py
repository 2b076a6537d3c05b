"""Stage progress of one run: who is listening to "now building the reference", "now solving".

The pipeline and the runner's job call `stage(name)` when a stage begins; whoever runs them
decides where it goes: the `retarget` / `replay` commands print it on stderr, a local worker sends
it to the parent (so that a run killed by its deadline still names the stage it was in and keeps
the figures computed before). With no listener it costs nothing.

Stages, in order: clip, reference, solve, plan_check, fidelity (bench.pipeline), write, replay,
log (bench.runjob; the rerun recording is written inside replay, the series file in log).
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any, TextIO

Listener = Callable[[str, dict[str, Any]], None]

_listeners: list[Listener] = []


def stage(name: str, **info: Any) -> None:
    """Stage `name` begins; `info` are figures known so far (JSON-friendly scalars)."""
    for listener in list(_listeners):
        listener(name, info)


@contextlib.contextmanager
def listening(listener: Listener) -> Iterator[None]:
    _listeners.append(listener)
    try:
        yield
    finally:
        _listeners.remove(listener)


class StderrLines:
    """A listener that prints `mimicbench: <label>: solve (reference took 1.2 s)` as each stage
    begins. The first stage is not announced: a command whose input is bad (a missing clip, an
    unknown robot) fails before the second one, and its stderr stays the one error line."""

    def __init__(self, label: str, stream: TextIO | None = None):
        self.label = label
        self.stream = stream or sys.stderr
        self.current: str | None = None
        self.since = time.monotonic()

    def __call__(self, name: str, info: dict[str, Any]) -> None:
        now = time.monotonic()
        if self.current is not None:
            extra = "".join(f", {k} {v:.4g}" if isinstance(v, float) else f", {k} {v}" for k, v in info.items())
            took = f"{self.current} took {now - self.since:.1f} s"
            self.stream.write(f"mimicbench: {self.label}: {name} ({took}{extra})\n")
            self.stream.flush()
        self.current, self.since = name, now
