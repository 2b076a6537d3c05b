"""The tested stack: `constraints.txt` at the repository root pins every package a fresh install
gets (the README's install commands and .ci/run pass it to pip with `-c`). A run records the
versions in force (meta.json) and says, in its summary and on stderr, where they differ from the
lock, because a table made on another MuJoCo is not the reference table."""

from __future__ import annotations

import re
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import NamedTuple

from bench.paths import REPO_ROOT

LOCK_FILE = REPO_ROOT / "constraints.txt"
_PIN = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*==\s*([^\s;#]+)")


class Difference(NamedTuple):
    package: str
    locked: str
    installed: str | None  # None: not installed


def read_lock(path: Path = LOCK_FILE) -> dict[str, str]:
    """{normalised name: version} of the `name==version` lines (comments and blanks skipped)."""
    pins = {}
    for line in Path(path).read_text().splitlines():
        match = _PIN.match(line)
        if match:
            pins[normalise(match.group(1))] = match.group(2)
    return pins


def normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def differences(pins: dict[str, str], optional: frozenset[str] = frozenset({"ray"})) -> list[Difference]:
    """Installed versions that differ from the lock. A package of an extra that is not installed
    (Ray, the test tools) is no difference; a missing required one is."""
    found = []
    for name, locked in sorted(pins.items()):
        try:
            have = version(name)
        except PackageNotFoundError:
            have = None
        if have == locked or (have is None and not _required(name, optional)):
            continue
        found.append(Difference(name, locked, have))
    return found


def _required(name: str, optional: frozenset[str]) -> bool:
    """Is `name` one of mimicbench's own (non-optional) requirements?"""
    try:
        from importlib.metadata import requires

        reqs = requires("mimicbench") or []
    except PackageNotFoundError:
        return False
    for req in reqs:
        if "extra ==" in req:
            continue
        match = re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", req)
        if match and normalise(match.group(0)) == name and name not in optional:
            return True
    return False


def lock_report() -> dict:
    """For meta.json: the lock file, whether the installed stack matches it, the differences."""
    if not LOCK_FILE.is_file():
        return {"lock_file": None, "matches_lock": None, "differences": []}
    diffs = differences(read_lock())
    return {
        "lock_file": LOCK_FILE.name,
        "matches_lock": not diffs,
        "differences": [f"{d.package} {d.installed or 'not installed'} (lock {d.locked})" for d in diffs],
    }
