"""Bodies of the CLI commands, one module per command group; `bench.cli` only parses arguments.

Each function prints its result (one JSON object with `as_json`, readable text otherwise) and
raises `bench.errors.BadInput` for bad input.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from typing import Any

from bench.jsonable import to_jsonable

__all__ = ["emit", "to_jsonable"]


def emit(obj: dict[str, Any], as_json: bool, text: Callable[[dict[str, Any]], str] | None = None) -> None:
    """Print `obj` as exactly one JSON object, or as text."""
    if as_json:
        sys.stdout.write(json.dumps(to_jsonable(obj), indent=None) + "\n")
    elif text is not None:
        sys.stdout.write(text(obj).rstrip("\n") + "\n")
    else:
        for key, value in to_jsonable(obj).items():
            sys.stdout.write(f"{key}: {value}\n")
