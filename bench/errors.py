"""Errors the CLI turns into one line on stderr.

`BadInput` is the user's fault (exit code 2): a file that cannot be read, a value out of range,
an unknown name. Anything else that escapes is an internal failure (exit code 1).
"""

from __future__ import annotations

from pathlib import Path


class BadInput(Exception):
    """Bad input: formatted as `FILE:LINE: message` (file and line when known)."""

    def __init__(self, message: str, file: str | Path | None = None, line: int | None = None):
        self.message = message
        self.file = None if file is None else str(file)
        self.line = line
        super().__init__(self.__str__())

    def __str__(self) -> str:
        where = ""
        if self.file is not None:
            where = self.file if self.line is None else f"{self.file}:{self.line}"
            where += ": "
        return f"{where}{self.message}"


def one_line(exc: BaseException) -> str:
    """An exception as a row's `error`: BadInput as its message, anything else with its type; one
    line of at most 400 characters."""
    text = str(exc) if isinstance(exc, BadInput) else f"{type(exc).__name__}: {exc}"
    text = " ".join(text.split())
    return text[:400] if text else type(exc).__name__
