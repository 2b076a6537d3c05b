"""Reading an .npz archive for the importers whose files are one (ours, mjlab): the arrays, with
any unreadable archive as bad input, and the test that a file is an archive at all."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.errors import BadInput


def is_archive(path: Path, head: bytes) -> bool:
    """An .npz by name, or a zip by its first bytes."""
    return path.suffix.lower() == ".npz" or head.startswith(b"PK")


def read_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except Exception as exc:  # noqa: BLE001 - any unreadable archive is bad input
        raise BadInput(f"not a readable .npz ({type(exc).__name__}: {exc})", path) from None
