"""A suite's `[replay]` table as a typed config, validated key by key.

    [replay]
    controller = "wbc"              # held (default) | cart-table | wbc   (balance = "cart-table": the old spelling)
    controllers = ["held", "wbc"]   # or several: each plan replayed under each (one row per controller)
    settle_s = 1.0                  # the protocol's durations (bench.replay.replay)
    hold_s = 1.0
    blend_s = 0.6
    blend_speed = 0.5
    stop_s = 0.3
    hand_rate_hz = 100.0
    leg_feedforward = true
    rrd = true                      # write the rerun log
    timeseries = true               # write series/<run>.npz

Only these keys: the replay's internal arguments (a model, a start velocity) are not settings.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from bench.errors import BadInput

MAX_DURATION_S = 60.0
MAX_RATE_HZ = 1000.0
_FLOATS = ("settle_s", "hold_s", "blend_s", "blend_speed", "stop_s", "hand_rate_hz")
_BOOLS = ("leg_feedforward", "rrd", "timeseries")


@dataclass(frozen=True)
class ReplaySettings:
    settle_s: float = 1.0
    hold_s: float = 1.0
    blend_s: float = 0.6
    blend_speed: float = 0.5
    stop_s: float = 0.3
    hand_rate_hz: float = 100.0
    leg_feedforward: bool = True
    controllers: tuple[str, ...] = ("held",)
    rrd: bool = True
    timeseries: bool = True

    def replay_kwargs(self, controller: str) -> dict[str, Any]:
        """The keyword arguments of bench.replay.replay for one controller."""
        kw = {f: getattr(self, f) for f in (*_FLOATS, "leg_feedforward")}
        kw["controller"] = controller
        return kw


KNOWN = (*_FLOATS, *_BOOLS, "controller", "controllers", "balance")


def parse_replay(table: Any, bad: Callable[[str, str | None], BadInput]) -> ReplaySettings:
    """The settings of a `[replay]` table; `bad(message, key)` makes the error (file:line)."""
    from bench.replay import controllers as registry

    if not isinstance(table, dict):
        raise bad("[replay] must be a table of settings", "replay")
    unknown = sorted(set(table) - set(KNOWN))
    if unknown:
        raise bad(f"unknown [replay] setting {unknown[0]!r} (known: {', '.join(sorted(KNOWN))})", unknown[0])
    values: dict[str, Any] = {}
    for key in _FLOATS:
        if key in table:
            v = table[key]
            # durations make the replay's sample count (1 kHz): at most a minute each; rates <= 1 kHz
            high = MAX_RATE_HZ if key.endswith("_hz") else MAX_DURATION_S
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= high:  # NaN fails too
                raise bad(f"[replay] {key} must be a finite number in [0, {high:g}], got {v!r}", key)
            values[key] = float(v)
    if "hand_rate_hz" in values and values["hand_rate_hz"] <= 0:
        raise bad("[replay] hand_rate_hz must be > 0", "hand_rate_hz")
    for key in _BOOLS:
        if key in table:
            if not isinstance(table[key], bool):
                raise bad(f"[replay] {key} must be true or false", key)
            values[key] = table[key]
    names = _controllers(table, bad)
    known = registry.names()
    for n in names:
        if n not in known:
            raise bad(f"[replay] unknown controller {n!r} (known: {', '.join(known)})", n)
    values["controllers"] = tuple(names)
    return ReplaySettings(**values)


def _controllers(table: dict[str, Any], bad: Callable[[str, str | None], BadInput]) -> list[str]:
    given = [k for k in ("controller", "controllers", "balance") if k in table]
    if len(given) > 1:
        raise bad(f"[replay] give one of controller, controllers, balance (not {' and '.join(given)})", given[1])
    if "controllers" in table:
        v = table["controllers"]
        if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
            raise bad("[replay] controllers must be a non-empty list of controller names", "controllers")
        if len(set(v)) != len(v):
            raise bad("[replay] controllers names one twice", "controllers")
        return list(v)
    if "controller" in table:
        if not isinstance(table["controller"], str):
            raise bad("[replay] controller must be a name", "controller")
        return [table["controller"]]
    if "balance" in table:
        if table["balance"] not in ("none", "cart-table"):
            raise bad(f"[replay] balance must be none or cart-table, got {table['balance']!r}", "balance")
        return ["held" if table["balance"] == "none" else "cart-table"]
    return ["held"]


def settings_table(s: ReplaySettings, controller: str) -> dict[str, Any]:
    """The plain table of one controller's run (a Job's `replay`, part of its run key): the
    settings that differ from the defaults, and `controller` unless it is `held`."""
    default = ReplaySettings()
    keys = (*_FLOATS, *_BOOLS)
    out = {k: getattr(s, k) for k in keys if getattr(s, k) != getattr(default, k)}
    if controller != "held":
        out["controller"] = controller
    return out
