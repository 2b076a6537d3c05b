"""`mimicbench methods list`."""

from __future__ import annotations

import dataclasses

import methods
from bench.commands import emit


def methods_list(as_json: bool) -> None:
    rows = []
    for name in methods.names():
        method = methods.get(name)
        settings = {f.name: _default(f) for f in dataclasses.fields(method.Config)}
        rows.append({"name": name, "description": method.description, "tags": list(method.tags), "settings": settings})
    emit({"methods": rows}, as_json, _text)


def _default(f: dataclasses.Field) -> object:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _text(obj: dict) -> str:
    lines = []
    for row in obj["methods"]:
        lines.append(f"{row['name']:<12} {row['description']}")
        settings = ", ".join(f"{k}={v}" for k, v in row["settings"].items())
        lines.append(f"{'':<12} settings: {settings}")
    return "\n".join(lines) if lines else "no methods"
