"""Bodies of the CLI commands, one module per command group; `bench.cli` only parses arguments.

Each function prints its result (one JSON object with `as_json`, readable text otherwise) and
raises `bench.errors.BadInput` for bad input.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable
from typing import Any

import numpy as np


def to_jsonable(obj: Any) -> Any:
    """Plain JSON types; NaN and infinities become null (JSON has no NaN)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if hasattr(obj, "_asdict"):
        return to_jsonable(obj._asdict())
    if hasattr(obj, "__fspath__"):
        return str(obj)
    return obj


def emit(obj: dict[str, Any], as_json: bool, text: Callable[[dict[str, Any]], str] | None = None) -> None:
    """Print `obj` as exactly one JSON object, or as text."""
    if as_json:
        sys.stdout.write(json.dumps(to_jsonable(obj), indent=None) + "\n")
    elif text is not None:
        sys.stdout.write(text(obj).rstrip("\n") + "\n")
    else:
        for key, value in to_jsonable(obj).items():
            sys.stdout.write(f"{key}: {value}\n")
