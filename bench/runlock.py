"""One `run` at a time in a run folder: an exclusive lock on DIR/.lock for the run's whole life.

Two runs on one folder would do the same runs twice, and the second one's start-up cleanup would
delete the first one's half-written files. The lock is `flock` on DIR/.lock (released by the
kernel when the process dies, even by kill -9: a stale lock cannot block a later run). A second
`run` on a locked folder refuses at once with BadInput (exit 2), naming the process that holds it.
The start-up cleanup runs only under the lock, so every partial file it removes was left by a run
that is no longer alive.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import inspect
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from bench.errors import BadInput

LOCK_NAME = ".lock"


@contextlib.contextmanager
def run_folder_lock(out_dir: Path) -> Iterator[Path]:
    """Hold the run folder's lock (BadInput when another live process holds it)."""
    path = Path(out_dir) / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            raise BadInput(
                f"another mimicbench run{holder} is using this run folder: wait for it to end, or give another --out",
                out_dir,
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()} since {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}\n".encode())
        yield path
    finally:
        os.close(fd)  # releases the lock; the file stays (removing it would race a new locker)


def _holder(fd: int) -> str:
    with contextlib.suppress(OSError):
        text = os.pread(fd, 200, 0).decode("utf-8", "replace").strip()
        if text:
            return f" ({text})"
    return ""


def one_run_per_folder(body: Callable[..., Any]) -> Callable[..., Any]:
    """Decorate the `run` command (a function with an `out` argument): the folder is made and
    locked before `body` starts, and unlocked when it ends, however it ends."""
    signature = inspect.signature(body)

    @functools.wraps(body)
    def locked(*args: Any, **kwargs: Any) -> Any:
        bound = signature.bind(*args, **kwargs)
        bound.apply_defaults()
        out = Path(bound.arguments["out"])
        if out.exists() and not out.is_dir():
            raise BadInput("--out exists and is not a directory", out)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BadInput(f"cannot make the run folder: {exc.strerror or exc}", out) from None
        with run_folder_lock(out):
            return body(*args, **kwargs)

    return locked
