"""A restricted unpickler: plain containers, numbers, strings, None and numpy arrays, nothing else.

Pickle runs code on load (any global a file names is imported and may be called). This unpickler
resolves only the globals numpy needs to rebuild arrays and scalars, from a fixed table, and
refuses every other global before it is imported. What GMR's files ask for (pickletools.dis):
`numpy._core.multiarray._reconstruct`, `numpy.ndarray`, `numpy.dtype`; numpy < 2 writes
`numpy.core.multiarray` instead, numpy scalars add `...multiarray.scalar`, protocol 5 arrays
`numpy._core.numeric._frombuffer`, protocol 2 bytes `_codecs.encode(..., "latin1")`.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import numpy._core.multiarray as _multiarray
import numpy._core.numeric as _numeric

from bench.errors import BadInput
from bench.limits import MAX_ELEMENTS, count_elements, read_bytes

_ALLOWED: dict[tuple[str, str], Any] = {
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("builtins", "complex"): complex,
    ("builtins", "bytearray"): bytearray,
}
for _core in ("numpy._core", "numpy.core"):
    _ALLOWED[(f"{_core}.multiarray", "_reconstruct")] = _multiarray._reconstruct
    _ALLOWED[(f"{_core}.multiarray", "scalar")] = _multiarray.scalar
    _ALLOWED[(f"{_core}.numeric", "_frombuffer")] = _numeric._frombuffer  # protocol 5 arrays
for _builtins in ("builtins", "__builtin__"):  # protocol 2 (and Python 2) name sets by global
    _ALLOWED[(_builtins, "set")] = set
    _ALLOWED[(_builtins, "frozenset")] = frozenset


def _latin1_encode(text: str, encoding: str = "latin1") -> bytes:
    """Protocol 2 writes bytes as _codecs.encode(text, "latin1"); admit that codec only."""
    if encoding.replace("-", "").replace("_", "").lower() not in ("latin1", "iso88591"):
        raise pickle.UnpicklingError(f"pickle wants _codecs.encode with codec {encoding!r}")
    return text.encode("latin1")


_ALLOWED[("_codecs", "encode")] = _latin1_encode


class RefusedGlobal(pickle.UnpicklingError):
    def __init__(self, module: str, name: str):
        self.qualname = f"{module}.{name}"
        super().__init__(f"pickle wants {self.qualname}")


class SafeUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        try:
            return _ALLOWED[(module, name)]
        except KeyError:
            raise RefusedGlobal(module, name) from None

    def persistent_load(self, pid: Any) -> Any:
        raise pickle.UnpicklingError("pickle wants a persistent object")


def safe_load(path: str | Path) -> Any:
    """Unpickle `path` admitting only plain values and numpy arrays; BadInput otherwise."""
    path = Path(path)
    data = read_bytes(path, "pickle")
    try:
        obj = SafeUnpickler(io.BytesIO(data)).load()
    except RefusedGlobal as exc:
        raise BadInput(
            f"refusing to load {path}: pickle wants {exc.qualname} (only plain values and numpy arrays are admitted)",
        ) from None
    except Exception as exc:  # noqa: BLE001 - truncated or corrupt pickles raise many kinds
        raise BadInput(f"not a readable pickle ({type(exc).__name__}: {exc})", path) from None
    # references to one memo entry cost nothing here, but every later np.asarray copies them all
    if count_elements(obj) > MAX_ELEMENTS:
        raise BadInput(f"the pickle holds more than {MAX_ELEMENTS:g} values (shared references count each time)", path)
    return obj
