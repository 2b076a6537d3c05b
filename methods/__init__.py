"""Retargeting methods: a small protocol and a registry.

A method is one module in this package exposing `METHOD`, an object with
- `name` (str), `description` (one line), `tags` (tuple of str),
- `Config`: a dataclass whose fields all have defaults (overridable by `--set KEY=VALUE`),
- `retarget(problem: bench.problem.Problem, config) -> MethodResult`,
- optionally `check_config(config)`: raises BadInput for a setting out of its range (called by
  `make_config`, so a bad `--set` or suite setting is refused before any run starts),
- optionally `enforces`: the limits an `ok` of this method claims ("position", "velocity",
  "torque"; default all three). The pipeline turns an `ok` that the independent 1 kHz plan check
  contradicts on one of them into `not_converged` (bench.pipeline).
Every numeric setting given must be finite, and >= 0 unless its default is negative (make_config);
`check_config` narrows the ranges.
A result's `infeasible` names the joint and the reason; it may come without a motion.
Methods share building blocks through `bench/`, never through each other's modules.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
import types
import typing
from typing import Any, NamedTuple, Protocol

from bench.errors import BadInput
from bench.motion import Motion
from bench.problem import Problem

STATUSES = ("ok", "not_converged", "infeasible", "failed")
LIMITS = ("position", "velocity", "torque")
BUILTIN = ("kinematic", "alm", "sequential")


class MethodResult(NamedTuple):
    status: str  # one of STATUSES
    motion: Motion | None  # None only when status is "failed"
    iterations: int
    solve_time_s: float
    message: str = ""  # why, when status is not "ok" (e.g. the joint that cannot meet its limit)
    log: dict[str, Any] = {}  # solver log: JSON-serialisable, kept in the motion file's meta


class Method(Protocol):
    name: str
    description: str
    tags: tuple[str, ...]
    Config: type

    def retarget(self, problem: Problem, config: Any) -> MethodResult: ...


def get(name: str) -> Method:
    """The registered method called `name` (a built-in, or a module `methods.<name>`)."""
    if not name.isidentifier():
        raise BadInput(f"unknown method {name!r} (known: {', '.join(names())})")
    try:
        module = importlib.import_module(f"methods.{name}")
    except ModuleNotFoundError as exc:
        if exc.name != f"methods.{name}":
            raise
        raise BadInput(f"unknown method {name!r} (known: {', '.join(names())})") from None
    method = getattr(module, "METHOD", None)
    if method is None:
        raise BadInput(f"methods.{name} defines no METHOD")
    return method


def names() -> list[str]:
    """Every method in this package: the built-ins first, then any other module with a METHOD."""
    import pkgutil

    found = [m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")]
    return [n for n in BUILTIN if n in found] + sorted(n for n in found if n not in BUILTIN)


def make_config(method: Method, overrides: list[str] | dict[str, Any] | None = None) -> Any:
    """The method's default config with `KEY=VALUE` overrides applied (values parsed by field type)."""
    fields = {f.name: f for f in dataclasses.fields(method.Config)}
    hints = typing.get_type_hints(method.Config)
    pairs: dict[str, Any] = {}
    items = overrides.items() if isinstance(overrides, dict) else (_split(o) for o in overrides or [])
    for key, value in items:
        if key not in fields:
            raise BadInput(f"{method.name} has no setting {key!r} (settings: {', '.join(fields)})")
        pairs[key] = _parse(value, hints[key], key) if isinstance(value, str) else _typed(value, hints[key], key)
    try:
        config = method.Config(**pairs)
    except (TypeError, ValueError) as exc:
        raise BadInput(f"{method.name}: bad settings ({exc})") from None
    check_numbers(method.name, config, set(pairs))
    check = getattr(method, "check_config", None)
    if check is not None:
        check(config)
    return config


def check_numbers(name: str, config: Any, keys: set[str]) -> None:
    """Every number set in `keys` (in tuples and lists too) finite, and >= 0 unless the field's
    default is negative (a setting that may be negative says so by its default)."""
    for f in dataclasses.fields(config):
        if f.name not in keys:
            continue
        default = f.default if f.default is not dataclasses.MISSING else None
        signed = isinstance(default, (int, float)) and not isinstance(default, bool) and default < 0
        value = getattr(config, f.name)
        for v in value if isinstance(value, (tuple, list)) else [value]:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                continue
            if not math.isfinite(v) or (v < 0 and not signed):
                raise BadInput(f"{name}: setting {f.name} = {v!r} must be a finite number >= 0")


def _typed(value: Any, hint: Any, key: str) -> Any:
    """A suite's TOML value (already typed) checked against the field's type."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        if value is None:
            return None
        hint = next(a for a in typing.get_args(hint) if a is not type(None))
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if (hint is float and number) or (hint is int and isinstance(value, int) and not isinstance(value, bool)):
        return hint(value)
    if hint in (int, float, bool) and type(value) is not hint:
        raise BadInput(f"setting {key}: expected {hint.__name__}, got {value!r}")
    if typing.get_origin(hint) is typing.Literal and value not in typing.get_args(hint):
        raise BadInput(f"setting {key}: {value!r} is not one of {', '.join(map(str, typing.get_args(hint)))}")
    return value


def enforced_limits(method: Method) -> tuple[str, ...]:
    """The limits an `ok` of `method` claims to respect (its `enforces`, default all)."""
    return tuple(getattr(method, "enforces", LIMITS))


def config_dict(config: Any) -> dict[str, Any]:
    return dataclasses.asdict(config)


def _split(item: str) -> tuple[str, str]:
    key, sep, value = item.partition("=")
    if not sep or not key.strip():
        raise BadInput(f"--set expects KEY=VALUE, got {item!r}")
    return key.strip(), value.strip()


def _parse(text: str, hint: Any, key: str) -> Any:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if text.lower() in ("none", "null"):
            return None
        hint = args[0]
        origin = typing.get_origin(hint)
    try:
        if hint is bool:
            if text.lower() in ("1", "true", "yes", "on"):
                return True
            if text.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError(text)
        if hint in (int, float, str):
            return hint(text)
        if origin is typing.Literal:
            allowed = typing.get_args(hint)
            if text not in allowed:
                raise ValueError(f"expected one of {', '.join(map(str, allowed))}")
            return text
        if origin in (tuple, list):
            value = json.loads(text)
            return origin(value)
    except (ValueError, json.JSONDecodeError) as exc:
        raise BadInput(f"--set {key}={text}: {exc}") from None
    raise BadInput(f"--set {key}: cannot parse settings of type {hint}")
