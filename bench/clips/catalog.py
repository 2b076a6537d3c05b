"""The clip catalog (clips/catalog.toml): what each known file is, where it came from, its licence.

A found file is `verified` when its sha256 equals the catalog's, `modified` when its name is in
the catalog but its bytes differ, `unknown` otherwise, and `demo` when it is one of the
project's own generated clips.
"""

from __future__ import annotations

import hashlib
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

from bench.errors import BadInput
from bench.paths import CATALOG_PATH


@dataclass(frozen=True)
class CatalogEntry:
    id: str
    file: str
    format: str  # "bvh" | "asf/amc" | "asf"
    sha256: str
    bytes: int
    database: str
    trial: str
    description: str
    licence: str
    citation: str
    source: str = ""
    git_blob_sha1: str = ""
    fps: float | None = None
    frames: int | None = None


class Identified(NamedTuple):
    status: str  # verified | modified | unknown | demo
    entry: CatalogEntry | None
    sha256: str


@lru_cache(maxsize=4)
def load_catalog(path: Path = CATALOG_PATH) -> tuple[CatalogEntry, ...]:
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        return ()
    except tomllib.TOMLDecodeError as exc:
        raise BadInput(f"bad catalog: {exc}", path, getattr(exc, "lineno", None)) from None
    fields = set(CatalogEntry.__dataclass_fields__)
    entries = []
    for n, item in enumerate(data.get("clip", []), 1):
        try:
            entries.append(CatalogEntry(**{k: v for k, v in item.items() if k in fields}))
        except TypeError as exc:
            raise BadInput(f"bad catalog entry {n}: {exc}", path) from None
    return tuple(entries)


@lru_cache(maxsize=256)
def _sha256(path: str, size: int, mtime_ns: int) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def sha256_file(path: str | Path) -> str:
    st = Path(path).stat()
    return _sha256(str(Path(path).resolve()), st.st_size, st.st_mtime_ns)


def identify(path: str | Path, catalog: tuple[CatalogEntry, ...] | None = None) -> Identified:
    path = Path(path)
    catalog = load_catalog() if catalog is None else catalog
    digest = sha256_file(path)
    for entry in catalog:
        if entry.sha256 == digest:
            return Identified("verified", entry, digest)
    for entry in catalog:
        if entry.file == path.name:
            return Identified("modified", entry, digest)
    from bench.clips.demo import is_demo_clip

    if is_demo_clip(path):
        return Identified("demo", None, digest)
    return Identified("unknown", None, digest)
