"""A row file read back from a run folder is checked before it is trusted.

rows/<run_key>.json is one flat JSON object (bench.results). A file that is not one — `null`, a
list, a string where a ratio goes, a run key that is not its file name, a path that leaves the run
folder — would crash every later `run` or silently distort `compare`. `row_problem(row, name)`
says what is wrong (None when the row is sound); the reader moves such a file to
`rows-rejected/` (never deletes it) and says so on stderr.
"""

from __future__ import annotations

import math
from pathlib import PurePosixPath
from typing import Any

from bench.names import is_name

STATUSES = ("ok", "not_converged", "infeasible", "failed")  # CONTRACT run statuses (methods.STATUSES)
TEXT_COLUMNS = ("clip", "robot", "method", "status", "error", "run_key")
NUMBER_SUFFIXES = ("_ratio", "_s", "_m", "_rad", "_fraction", "_mm", "_steps", "_nm", "_hz", "iterations")
BOOL_SUFFIXES = ("_fell", "_success", "_within_limits")
PATH_COLUMNS = ("motion_path", "rrd_path", "series_path")


def row_problem(row: Any, file_name: str) -> str | None:
    """What makes `row` (parsed from rows/`file_name`) untrustworthy, or None."""
    if not isinstance(row, dict):
        return f"holds a JSON {type(row).__name__}, not an object"
    for key in TEXT_COLUMNS:
        if not isinstance(row.get(key), str):
            return f"{key} is missing or not a string"
    if row.get("controller") is not None and not isinstance(row["controller"], str):  # old rows: none
        return "controller is not a string"
    if row["status"] not in STATUSES:
        return f"status {row['status'][:40]!r} is not one of {', '.join(STATUSES)}"
    if not is_name(row["run_key"]) or file_name != f"{row['run_key']}.json":
        return f"run_key {row['run_key'][:40]!r} does not match the file name"
    for key, value in row.items():
        problem = _cell_problem(str(key), value)
        if problem:
            return problem
    return None


def _cell_problem(key: str, value: Any) -> str | None:
    if value is None:
        return None
    if not isinstance(value, (bool, int, float, str)):
        return f"{key} holds a {type(value).__name__}, not a plain value"
    if key in PATH_COLUMNS:
        if not isinstance(value, str) or not _relative_inside(value):
            return f"{key} {str(value)[:60]!r} is not a path inside the run folder"
        return None
    if key.endswith(BOOL_SUFFIXES):
        return None if isinstance(value, bool) else f"{key} = {str(value)[:40]!r} is not true or false"
    if key.endswith(NUMBER_SUFFIXES) and key not in TEXT_COLUMNS:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"{key} = {str(value)[:40]!r} is not a number"
        if math.isinf(value):
            return f"{key} is infinite"
    return None


def _relative_inside(text: str) -> bool:
    if text == "":
        return True
    path = PurePosixPath(text)
    return not path.is_absolute() and ".." not in path.parts and "\\" not in text and "\0" not in text
