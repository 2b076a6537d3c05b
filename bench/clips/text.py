"""Reading a mocap text file: missing files, binary junk and odd encodings become BadInput."""

from __future__ import annotations

import re
from pathlib import Path

from bench.errors import BadInput
from bench.limits import read_bytes

_CONTROL = re.compile(rb"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f]")


def read_text(path: Path) -> str:
    """The file's text (UTF-8, else Latin-1); BadInput for a missing, empty or binary file."""
    raw = read_bytes(path, "clip file")  # a regular file within MAX_FILE_BYTES (bench.limits)
    if not raw.strip():
        raise BadInput("the file is empty", path, 1)
    match = _CONTROL.search(raw)
    if match is not None:
        bad = match.start()
        line = raw[:bad].count(b"\n") + 1
        raise BadInput(f"binary data (byte 0x{raw[bad]:02x} at offset {bad}), not a text mocap file", path, line)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("latin-1")
