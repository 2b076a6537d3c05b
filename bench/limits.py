"""What an input file may make mimicbench allocate, and reading files within those bounds.

A small file can ask for a lot: a zip-bomb npz, a pickle whose rows share one memo entry, a frame
rate of 1e-6 Hz, a 10,000-deep skeleton, a FIFO that never ends. Every reader checks its input
against these bounds before it allocates, and refuses with one BadInput naming the file and the
bound (the table is in README.md, "Input limits"). The bounds sit far above any real clip or
motion (the longest public clip is under a minute, the biggest file a few MB).
"""

from __future__ import annotations

import math
import os
import stat
import zipfile
from pathlib import Path
from typing import Any

from bench.errors import BadInput

MAX_FILE_BYTES = 64 * 2**20  # a clip, motion, suite or robot file on disk
MAX_NPZ_BYTES = 128 * 2**20  # the arrays of one .npz once decompressed, all members together
MAX_ELEMENTS = 20_000_000  # numbers in one unpickled object (shared memo entries counted each time)
MAX_DURATION_S = 300.0  # a clip or a motion (the longest public clip: 38 s)
MAX_FRAMES = 40_000  # frames of a clip or samples of a motion file (5 min at 120 fps)
MIN_FPS, MAX_FPS = 1.0, 1000.0  # frame rates of motion files
MAX_JOINTS = 512  # joints (bones) of a mocap skeleton
MAX_DEPTH = 128  # nesting of a skeleton's hierarchy
MAX_SAMPLES = 2_000_000  # samples one stage derives from a motion (duration x rate)
MIN_CHECK_RATE_HZ, MAX_CHECK_RATE_HZ = 1000.0, 20_000.0  # the plan check's rate


def regular_file(path: str | Path, what: str = "file", max_bytes: int = MAX_FILE_BYTES) -> int:
    """The size of `path` when it is a regular file (symbolic links followed) of at most
    `max_bytes`; BadInput otherwise (missing, a folder, a FIFO or device, too big)."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise BadInput("no such file", path) from None
    except OSError as exc:  # a symlink loop, a name too long, no permission
        raise BadInput(f"cannot read: {exc.strerror or exc}", path) from None
    if stat.S_ISDIR(st.st_mode):
        raise BadInput(f"is a directory, not a {what}", path)
    if not stat.S_ISREG(st.st_mode):
        raise BadInput(f"not a regular file (a FIFO, socket or device), not a {what}", path)
    if st.st_size > max_bytes:
        raise BadInput(f"{st.st_size / 2**20:.1f} MiB: larger than the {max_bytes / 2**20:g} MiB a {what} may be", path)
    return st.st_size


def read_bytes(path: str | Path, what: str = "file", max_bytes: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of a regular file within `max_bytes`. Opened non-blocking and checked again once
    open, so a FIFO put in the file's place between the two checks cannot hang the read."""
    regular_file(path, what, max_bytes)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise BadInput(f"cannot read: {exc.strerror or exc}", path) from None
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
            raise BadInput(f"not a regular file, not a {what}", path)
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise BadInput(f"larger than the {max_bytes / 2**20:g} MiB a {what} may be", path)
    return data


def check_npz(path: str | Path) -> None:
    """A .npz (a zip of .npy members) whose members, decompressed, stay within MAX_NPZ_BYTES."""
    regular_file(path, ".npz file")
    try:
        with zipfile.ZipFile(path) as z:
            total = sum(info.file_size for info in z.infolist())
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise BadInput(f"not a readable .npz ({type(exc).__name__}: {exc})", path) from None
    if total > MAX_NPZ_BYTES:
        raise BadInput(
            f"decompresses to {total / 2**20:.0f} MiB, more than the {MAX_NPZ_BYTES / 2**20:g} MiB an .npz may hold",
            path,
        )


def count_elements(obj: Any, limit: int = MAX_ELEMENTS) -> int:
    """Numbers and strings reachable from `obj`, every reference counted (a list that repeats one
    row a million times counts a million rows), each distinct object visited once (a DAG's counts
    are summed bottom-up), a cycle counted once; stops early once a container passes `limit`."""
    import numpy as np

    counts: dict[int, int] = {}
    open_: set[int] = set()  # containers being counted (on the path): a reference back is a cycle
    stack: list[tuple[Any, bool]] = [(obj, False)]
    while stack:
        item, done = stack.pop()
        key = id(item)
        if key in counts or (key in open_ and not done):
            continue
        kids = _children(item)
        if isinstance(item, np.ndarray) or kids is None:
            counts[key] = max(int(item.size), 1) if isinstance(item, np.ndarray) else 1
        elif not done:
            open_.add(key)
            stack.append((item, True))
            stack.extend((kid, False) for kid in kids if id(kid) not in counts)
        else:
            open_.discard(key)
            counts[key] = 1 + sum(counts.get(id(kid), 1) for kid in kids)
            if counts[key] > limit:
                return counts[key]
    return counts[id(obj)]


def _children(item: Any) -> list[Any] | None:
    if isinstance(item, dict):
        return [*item.keys(), *item.values()]
    if isinstance(item, (list, tuple, set, frozenset)):
        return list(item)
    return None


def check_rate(path: str | Path | None, fps: float, source: str) -> float:
    """A frame rate within [MIN_FPS, MAX_FPS]."""
    if not (math.isfinite(fps) and MIN_FPS <= fps <= MAX_FPS):
        raise BadInput(f"fps ({source}) {fps:g} is outside [{MIN_FPS:g}, {MAX_FPS:g}]", path)
    return fps


def check_duration(path: str | Path | None, seconds: float, what: str = "the motion", line: int | None = None) -> None:
    if not (math.isfinite(seconds) and seconds <= MAX_DURATION_S):
        raise BadInput(f"{what} lasts {seconds:g} s, longer than the {MAX_DURATION_S:g} s limit", path, line)


def check_frames(path: str | Path | None, n: int, what: str = "frames", line: int | None = None) -> None:
    if n > MAX_FRAMES:
        raise BadInput(f"{n} {what}, more than the {MAX_FRAMES} allowed", path, line)


def check_samples(n: float, what: str) -> int:
    """A derived sample count (duration x rate) within MAX_SAMPLES."""
    if not (math.isfinite(n) and n <= MAX_SAMPLES):
        raise BadInput(f"{what} would need {n:.3g} samples, more than the {MAX_SAMPLES:g} allowed")
    return int(n)
