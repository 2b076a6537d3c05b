"""Skeleton conventions: which file joint is which canonical joint.

Canonical joints (CANONICAL). A canonical joint is a joint ORIGIN, i.e. the point about which
the named body part turns, and its frame is the frame that moves the bones below it:

- pelvis: the root of the body, between the hip joints (CMU `Hips`, ASF `root`). Not a dummy
  root above it (Bandai's `joint_Root` is skipped).
- spine: the first spine joint above the pelvis with a real offset, at the top of the lumbar
  segment, about 10-16 cm above the pelvis (CMU `Spine`, ASF `upperback`, Bandai/LAFAN1 `Spine`).
- chest: the spine joint from which the neck and both clavicles branch (CMU `Spine1`, ASF
  `thorax`, Bandai `Chest`, LAFAN1/Mixamo `Spine2`, Poser `chest`). Its frame is the torso's.
- neck: the base of the neck (CMU `Neck`, ASF `lowerneck`). In CMU's BVH conversions it sits at
  the chest's origin, because the conversion dropped the thorax bone's length.
- head: the top of the neck, where the skull turns (CMU/Bandai `Head`, ASF `head`). The tip of
  the head is the head joint's End Site, when the file has one (`HumanMotion.end_sites`).
- left_/right_clavicle: the sternoclavicular joint, origin of the collar bone (CMU `LeftShoulder`,
  ASF `lclavicle`, Bandai `Shoulder_L`, 3dsMax `LeftCollar`, Poser `lCollar`).
- left_/right_shoulder: the glenohumeral joint, where the upper arm starts (CMU `LeftArm`, ASF
  `lhumerus`, Bandai `UpperArm_L`, Poser `lShldr`).
- left_/right_elbow: where the forearm starts (CMU `LeftForeArm`, ASF `lradius`, Bandai
  `LowerArm_L`).
- left_/right_wrist: where the hand starts, at the end of the forearm (CMU `LeftHand`, ASF
  `lwrist`, Bandai `Hand_L`). Hand tips beyond it are End Sites or finger joints.
- left_/right_hip: the hip joint, where the thigh starts (CMU `LeftUpLeg`, ASF `lfemur`).
- left_/right_knee: where the shin starts (CMU `LeftLeg`, ASF `ltibia`).
- left_/right_ankle: where the foot starts (CMU `LeftFoot`, ASF `lfoot`).
- left_/right_toe: the ball of the foot, where the toes start (CMU `LeftToeBase`, ASF `ltoes`).
  Optional: some Poser files have no toe joint.

Left and right are the performer's own. For ASF/AMC, a bone's joint is the bone's START (its
parent's end): the `humerus` bone starts at the shoulder, so `lhumerus` is the left shoulder.

A convention is one TOML file (built-ins in bench/clips/conventions/): `name`, `title`,
`signature` (joint names that must all be present; `a|b` means either), optional `prefix` (a
regular expression removed from every joint name before matching) and `prefix_required`, and a
`[joints]` table: canonical name -> file joint name, or a list of names (the first present wins).
Matching ignores case. User conventions: every `*.toml` in the directories of
`$MIMICBENCH_CONVENTIONS` (os.pathsep-separated; files also accepted), else in
`$XDG_CONFIG_HOME/mimicbench/conventions/` (default `~/.config/mimicbench/conventions/`).
User conventions are tried before the built-ins and win ties.
"""

from __future__ import annotations

import os
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import NamedTuple

from bench.errors import BadInput

SIDED = ("clavicle", "shoulder", "elbow", "wrist", "hip", "knee", "ankle", "toe")
CANONICAL: tuple[str, ...] = ("pelvis", "spine", "chest", "neck", "head") + tuple(
    f"{side}_{part}" for side in ("left", "right") for part in SIDED
)
OPTIONAL = frozenset({"left_toe", "right_toe"})
REQUIRED: tuple[str, ...] = tuple(c for c in CANONICAL if c not in OPTIONAL)


@dataclass(frozen=True)
class Convention:
    name: str
    title: str
    joints: dict[str, tuple[str, ...]]  # canonical -> candidate file names
    signature: tuple[tuple[str, ...], ...] = ()  # each entry: alternatives, one must be present
    prefix: str = ""
    prefix_required: bool = False
    source: str = ""  # the TOML file it came from


class Match(NamedTuple):
    convention: Convention
    canonical: dict[str, str]  # canonical -> file joint name (as written in the file)
    missing: tuple[str, ...]  # required canonical joints not found


def parse_convention(data: dict, source: str) -> Convention:
    """A Convention from a TOML table; BadInput naming the file for anything malformed."""
    try:
        name = str(data["name"])
        table = data["joints"]
    except KeyError as exc:
        raise BadInput(f"convention needs `name` and a [joints] table (missing {exc})", source) from None
    joints: dict[str, tuple[str, ...]] = {}
    for key, value in table.items():
        if key not in CANONICAL:
            raise BadInput(f"convention {name!r}: {key!r} is not a canonical joint ({', '.join(CANONICAL)})", source)
        names = (value,) if isinstance(value, str) else tuple(value)
        if not names or not all(isinstance(n, str) for n in names):
            raise BadInput(f"convention {name!r}: joints.{key} must be a name or a list of names", source)
        joints[key] = names
    signature = tuple(tuple(s.split("|")) for s in data.get("signature", []))
    prefix = str(data.get("prefix", ""))
    try:
        re.compile(prefix)
    except re.error as exc:
        raise BadInput(f"convention {name!r}: bad prefix regular expression: {exc}", source) from None
    return Convention(
        name=name,
        title=str(data.get("title", name)),
        joints=joints,
        signature=signature,
        prefix=prefix,
        prefix_required=bool(data.get("prefix_required", False)),
        source=source,
    )


def _load_toml(path: Path) -> Convention:
    from bench.limits import read_bytes

    try:
        data = tomllib.loads(read_bytes(path, "convention file", 1 << 20).decode("utf-8"))
    except UnicodeDecodeError:
        raise BadInput("a convention file is UTF-8 text", path) from None
    except tomllib.TOMLDecodeError as exc:
        line = getattr(exc, "lineno", None)
        raise BadInput(f"not a valid convention TOML: {exc}", path, line) from None
    except OSError as exc:
        raise BadInput(f"cannot read convention: {exc}", path) from None
    return parse_convention(data, str(path))


@lru_cache(maxsize=1)
def builtin_conventions() -> tuple[Convention, ...]:
    folder = resources.files("bench.clips") / "conventions"
    out = []
    for entry in sorted(folder.iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".toml"):
            out.append(parse_convention(tomllib.loads(entry.read_text()), f"bench/clips/conventions/{entry.name}"))
    return tuple(out)


def user_convention_paths() -> list[Path]:
    env = os.environ.get("MIMICBENCH_CONVENTIONS")
    if env:
        places = [Path(p) for p in env.split(os.pathsep) if p]
    else:
        base = os.environ.get("XDG_CONFIG_HOME") or os.path.expanduser("~/.config")
        places = [Path(base) / "mimicbench" / "conventions"]
    files: list[Path] = []
    for place in places:
        if place.is_file():
            files.append(place)
        elif place.is_dir():
            files.extend(sorted(place.glob("*.toml")))
    return files


def all_conventions() -> tuple[Convention, ...]:
    """User conventions first, then the built-ins."""
    return tuple(_load_toml(p) for p in user_convention_paths()) + builtin_conventions()


def match(convention: Convention, names: Sequence[str]) -> Match | None:
    """Map a convention onto joint names; None when its prefix or signature does not fit."""
    strip = re.compile(convention.prefix) if convention.prefix else None
    lookup: dict[str, str] = {}
    prefixed = 0
    for n in names:
        bare = n
        if strip is not None:
            bare, count = strip.subn("", n, count=1)
            prefixed += count
        lookup.setdefault(bare.lower(), n)
    if convention.prefix_required and prefixed * 2 < len(names):
        return None
    if not all(any(alt.lower() in lookup for alt in alts) for alts in convention.signature):
        return None
    canonical: dict[str, str] = {}
    used: set[str] = set()
    for key in CANONICAL:
        for candidate in convention.joints.get(key, ()):
            file_name = lookup.get(candidate.lower())
            if file_name is not None and file_name not in used:
                canonical[key] = file_name
                used.add(file_name)
                break
    missing = tuple(k for k in REQUIRED if k not in canonical)
    return Match(convention, canonical, missing)


def detect(names: Sequence[str], path: str | Path | None = None) -> Match:
    """The convention that maps every required canonical joint; BadInput listing what is missing.

    Among the conventions that map everything, the one with the longest signature wins (the most
    specific), then the first in order (user conventions before built-ins).
    """
    best: Match | None = None
    partial: Match | None = None
    best_key: tuple[int, int] | None = None
    candidates = all_conventions()
    for order, conv in enumerate(candidates):
        m = match(conv, names)
        if m is None:
            m = _loose(conv, names)
            if partial is None or len(m.missing) < len(partial.missing):
                partial = m
            continue
        if m.missing:
            if partial is None or len(m.missing) < len(partial.missing):
                partial = m
            continue
        key = (len(conv.signature), -order)
        if best_key is None or key > best_key:
            best, best_key = m, key
    if best is not None:
        return best
    closest = partial
    missing = closest.missing if closest else REQUIRED
    hint = f" (closest convention: {closest.convention.name})" if closest else ""
    raise BadInput(
        f"unknown skeleton: cannot map the canonical joints {', '.join(missing)}{hint}; "
        "add a convention TOML (see bench/clips/conventions.py)",
        path,
    )


def _loose(conv: Convention, names: Sequence[str]) -> Match:
    """The convention's mapping ignoring signature and prefix rules, for the error message only."""
    relaxed = Convention(conv.name, conv.title, conv.joints, (), conv.prefix, False, conv.source)
    m = match(relaxed, names)
    assert m is not None
    return m
