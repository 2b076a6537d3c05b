"""Names that become parts of file paths: robot names, method and external labels, clip ids.

A run's outputs are named `<clip>__<robot>__<label>__<key>` under the run folder, and a robot
name picks `robots/<name>.toml`: a name holding `/`, `..` or a NUL would write (or read) outside
the folder meant. Every such name must match NAME_PATTERN: a letter or digit, then letters,
digits, `_ . + -`, at most 64 characters. `inside(root, path)` is the last check before a write.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from bench.errors import BadInput

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}")
NAME_RULE = "a letter or digit, then letters, digits, '_', '.', '+' or '-', at most 64 characters"


def is_name(value: object) -> bool:
    return isinstance(value, str) and NAME_PATTERN.fullmatch(value) is not None


def check_name(kind: str, value: object, file: str | Path | None = None, line: int | None = None) -> str:
    """`value` when it is a safe name; BadInput naming `kind` (e.g. "robot name") otherwise."""
    if not is_name(value):
        shown = repr(value)[:80]
        raise BadInput(f"{kind} {shown} is not a plain name ({NAME_RULE})", file, line)
    return str(value)


def inside(root: str | Path, path: str | Path) -> Path:
    """`path` when it resolves inside `root` (symbolic links followed); BadInput otherwise."""
    base = Path(os.path.realpath(root))
    target = Path(os.path.realpath(path))
    if target != base and base not in target.parents:
        raise BadInput(f"refusing to write {path}: it is outside the run folder {root}")
    return Path(path)
