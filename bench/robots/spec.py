"""A robot as data: `robots/<name>.toml` read into frozen dataclasses (fields: robots/README.md).

Only parsing and validation that needs no model lives here; names are checked against the URDF
when the robot is built (bench/robots/robot.py).
"""

from __future__ import annotations

import importlib.metadata
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.errors import BadInput
from bench.limits import read_bytes

KEYPOINT_NAMES = ("head", "right_hand", "left_hand")
_LIMIT_FIELDS = ("q_min", "q_max", "qd_max", "tau_max")
MAX_ANGLE = 100.0  # rad (or m for a prismatic joint): any posture or position limit is far inside
MAX_GAIN = 1e4  # gains per N.m of effort


@dataclass(frozen=True)
class ModelSource:
    """Where the URDF (and optional SRDF) is: absolute paths, resolved from the TOML's `[model]`.

    `package_dirs` are the folders `package://NAME/rest` resolves against (`DIR/NAME/rest`).
    `pelvis` is the URDF root link: the free-flyer body and the upper-body model's fixed base.
    """

    urdf: Path
    srdf: Path | None
    package_dirs: tuple[Path, ...]
    pelvis: str


@dataclass(frozen=True)
class Sole:
    """A foot's sole: polygon corners (any order; the support polygon is their convex hull) in the
    frame of URDF link `body`, metres, on the sole plane (the plane that touches the floor)."""

    name: str
    body: str
    corners: tuple[tuple[float, float, float], ...]


@dataclass(frozen=True)
class Gains:
    """PD gains: kp = kp_per_effort x effort (N.m/rad), kd = kd_per_effort x effort (N.m.s/rad),
    unless `kp` / `kd` name the joint."""

    kp_per_effort: float = 10.0
    kd_per_effort: float = 0.4
    kp: dict[str, float] = field(default_factory=dict)
    kd: dict[str, float] = field(default_factory=dict)
    # the rule for the leg joints (those the replay holds at the standing posture); None: as above
    legs_kp_per_effort: float | None = None
    legs_kd_per_effort: float | None = None


@dataclass(frozen=True)
class LimitOverride:
    """Replaces URDF limits of one joint (None keeps the URDF value)."""

    q_min: float | None = None
    q_max: float | None = None
    qd_max: float | None = None
    tau_max: float | None = None


@dataclass(frozen=True)
class MujocoOptions:
    """How the MuJoCo model is built from the URDF (see bench/robots/mjcf.py)."""

    keep_joint_damping: bool = False  # keep URDF <dynamics damping friction> in the replay model
    timestep: float = 0.001
    sole_thickness: float = 0.01  # box soles: thickness (m), bottom face on the sole plane
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)  # sliding, torsional, rolling
    self_collision: bool = True
    balance_inertia: bool = False
    armature: float = 0.0
    # body pairs excluded from contact (robots/README.md): cannot touch within the joint ranges /
    # move only with the legs the replay holds at the standing posture, apart there
    exclude_unreachable: tuple[tuple[str, str], ...] = ()
    exclude_held: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class RobotSpec:
    """One robot: everything the benchmark needs beyond the URDF itself."""

    name: str
    description: str
    path: Path  # the TOML file
    model: ModelSource
    lock: tuple[str, ...]  # joint names (or fnmatch patterns) removed from every model
    locked_q: dict[str, float]  # value each locked joint is frozen at (default 0)
    upper_body: tuple[str, ...]  # joints the methods drive (as written; Robot orders them)
    srdf_state: str | None  # SRDF group_state giving the standing posture (legs)
    standing: dict[str, float]  # standing posture of the other joints (overrides the SRDF)
    rest: dict[str, float]  # upper-body rest posture (overrides the SRDF)
    keypoints: dict[str, str]  # head/right_hand/left_hand -> frame name
    soles: tuple[Sole, ...]
    gains: Gains
    limits: dict[str, LimitOverride]
    mujoco: MujocoOptions
    retarget: dict[str, Any]  # the raw [retarget] table, interpreted by bench/reference.py


def load_spec(path: str | Path) -> RobotSpec:
    """Read and validate `robots/<name>.toml`; raises BadInput (file, line when known)."""
    path = Path(path)
    try:
        text = read_bytes(path, "robot file", 1 << 20).decode("utf-8")
    except UnicodeDecodeError:
        raise BadInput("the robot file is not UTF-8 text", path) from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"at line (\d+)", str(exc))
        raise BadInput(f"invalid TOML: {exc}", path, int(m.group(1)) if m else None) from exc
    except RecursionError:  # arrays nested thousands deep
        raise BadInput("invalid TOML: nested too deep", path) from None
    return _parse(raw, path, text)


class _Reader:
    """Typed access to a TOML table with errors that name the key and its line."""

    def __init__(self, path: Path, text: str):
        self.path = path
        self.lines = text.splitlines()

    def line_of(self, key: str) -> int | None:
        leaf = key.split(".")[-1]
        pattern = re.compile(rf"^\s*(\[+\s*{re.escape(key)}\s*\]+|\"?{re.escape(leaf)}\"?\s*=)")
        for i, line in enumerate(self.lines, 1):
            if pattern.search(line):
                return i
        # an inline table (`joint = { tau_max = 1.0 }`): the line naming both the table and the key
        parts = key.split(".")
        if len(parts) >= 2:
            inline = re.compile(rf"\b{re.escape(parts[-2])}\b.*\b{re.escape(leaf)}\s*=")
            for i, line in enumerate(self.lines, 1):
                if inline.search(line):
                    return i
        return None

    def fail(self, key: str, message: str) -> BadInput:
        return BadInput(f"{key}: {message}", self.path, self.line_of(key))

    def get(self, table: dict, key: str, kind: type | tuple[type, ...], where: str, default: Any = ...) -> Any:
        full = f"{where}.{key}" if where else key
        if key not in table:
            if default is ...:
                raise self.fail(full, "missing")
            return default
        value = table[key]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, kind) or (isinstance(value, bool) and kind in (float, int)):
            raise self.fail(full, f"expected {getattr(kind, '__name__', kind)}, got {type(value).__name__}")
        return value

    def number(self, table: dict, key: str, where: str, default: Any, lo: float, hi: float, open_lo=False) -> Any:
        """A finite float in [lo, hi] ((lo, hi] with `open_lo`), or `default` when absent."""
        value = self.get(table, key, float, where, default)
        if value is not None and value is not default:
            self.in_range(f"{where}.{key}" if where else key, value, lo, hi, open_lo)
        return value

    def in_range(self, full: str, value: float, lo: float, hi: float, open_lo: bool = False) -> None:
        inside = math.isfinite(value) and (lo < value if open_lo else lo <= value) and value <= hi
        if not inside:
            span = f"({lo:g}, {hi:g}]" if open_lo else f"[{lo:g}, {hi:g}]"
            raise self.fail(full, f"{value!r} is not a finite number in {span}")

    def known(self, table: dict, keys: set[str], where: str) -> None:
        for key in table:
            if key not in keys:
                raise self.fail(f"{where}.{key}", f"unknown key (known: {', '.join(sorted(keys))})")

    def names(self, table: dict, key: str, where: str, default: Any = ...) -> tuple[str, ...]:
        value = self.get(table, key, list, where, default)
        if not all(isinstance(v, str) for v in value):
            raise self.fail(f"{where}.{key}", "expected a list of strings")
        return tuple(value)

    def floats(self, table: dict, key: str, where: str, lo: float = -MAX_ANGLE, hi: float = MAX_ANGLE):
        """A table name = number, each finite in [lo, hi]."""
        value = self.get(table, key, dict, where, {})
        out = {}
        for k, v in value.items():
            full = f"{where}.{key}.{k}" if where else f"{key}.{k}"
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise self.fail(full, "expected a number")
            self.in_range(full, float(v), lo, hi)
            out[k] = float(v)
        return out


def _parse(raw: dict, path: Path, text: str) -> RobotSpec:
    r = _Reader(path, text)
    known = {"name", "description", "model", "joints", "standing", "rest", "keypoints", "soles", "gains"}
    known |= {"limits", "mujoco", "retarget"}
    for key in raw:
        if key not in known:
            raise r.fail(key, f"unknown table or key (known: {', '.join(sorted(known))})")
    name = r.get(raw, "name", str, "", path.stem)
    model = _model_source(r, r.get(raw, "model", dict, ""), path)
    joints = r.get(raw, "joints", dict, "")
    r.known(joints, {"upper_body", "lock", "locked_q"}, "joints")
    upper = r.names(joints, "upper_body", "joints")
    if not upper:
        raise r.fail("joints.upper_body", "empty")
    standing_t = r.get(raw, "standing", dict, "", {})
    r.known(standing_t, {"srdf_state", "joints"}, "standing")
    kp_t = r.get(raw, "keypoints", dict, "")
    r.known(kp_t, set(KEYPOINT_NAMES), "keypoints")
    keypoints = {k: r.get(kp_t, k, str, "keypoints") for k in KEYPOINT_NAMES}
    soles = tuple(_sole(r, s, i) for i, s in enumerate(r.get(raw, "soles", list, "")))
    if not soles:
        raise r.fail("soles", "need at least one sole")
    gains_t = r.get(raw, "gains", dict, "", {})
    r.known(gains_t, {"kp_per_effort", "kd_per_effort", "kp", "kd", "legs"}, "gains")
    legs_t = r.get(gains_t, "legs", dict, "gains", {})
    r.known(legs_t, {"kp_per_effort", "kd_per_effort"}, "gains.legs")
    gains = Gains(
        legs_kp_per_effort=r.number(legs_t, "kp_per_effort", "gains.legs", None, 0.0, MAX_GAIN),
        legs_kd_per_effort=r.number(legs_t, "kd_per_effort", "gains.legs", None, 0.0, MAX_GAIN),
        kp_per_effort=r.number(gains_t, "kp_per_effort", "gains", 10.0, 0.0, MAX_GAIN),
        kd_per_effort=r.number(gains_t, "kd_per_effort", "gains", 0.4, 0.0, MAX_GAIN),
        kp=r.floats(gains_t, "kp", "gains", 0.0, 1e6),
        kd=r.floats(gains_t, "kd", "gains", 0.0, 1e6),
    )
    limits = {joint: _limit(r, joint, table) for joint, table in r.get(raw, "limits", dict, "", {}).items()}
    mj_t = r.get(raw, "mujoco", dict, "", {})
    defaults = MujocoOptions()
    r.known(mj_t, set(MujocoOptions.__dataclass_fields__), "mujoco")
    friction = r.get(mj_t, "friction", list, "mujoco", list(defaults.friction))
    if len(friction) != 3 or not all(isinstance(f, (int, float)) and not isinstance(f, bool) for f in friction):
        raise r.fail("mujoco.friction", "expected [sliding, torsional, rolling]")
    for f, lo_open in zip(friction, (True, False, False), strict=True):  # sliding friction > 0: feet grip
        r.in_range("mujoco.friction", float(f), 0.0, 10.0, lo_open)
    mujoco = MujocoOptions(
        keep_joint_damping=r.get(mj_t, "keep_joint_damping", bool, "mujoco", defaults.keep_joint_damping),
        timestep=r.number(mj_t, "timestep", "mujoco", defaults.timestep, 1e-4, 0.01),
        sole_thickness=r.number(mj_t, "sole_thickness", "mujoco", defaults.sole_thickness, 0.0, 0.1, True),
        friction=tuple(float(f) for f in friction),
        self_collision=r.get(mj_t, "self_collision", bool, "mujoco", defaults.self_collision),
        balance_inertia=r.get(mj_t, "balance_inertia", bool, "mujoco", defaults.balance_inertia),
        armature=r.number(mj_t, "armature", "mujoco", defaults.armature, 0.0, 100.0),
        exclude_unreachable=_body_pairs(r, mj_t, "exclude_unreachable"),
        exclude_held=_body_pairs(r, mj_t, "exclude_held"),
    )
    return RobotSpec(
        name=name,
        description=r.get(raw, "description", str, "", ""),
        path=path.resolve(),
        model=model,
        lock=r.names(joints, "lock", "joints", []),
        locked_q=r.floats(joints, "locked_q", "joints"),
        upper_body=upper,
        srdf_state=r.get(standing_t, "srdf_state", str, "standing", None),
        standing=r.floats(standing_t, "joints", "standing"),
        rest=r.floats(raw, "rest", ""),
        keypoints=keypoints,
        soles=soles,
        gains=gains,
        limits=limits,
        mujoco=mujoco,
        retarget=dict(r.get(raw, "retarget", dict, "", {})),
    )


def _limit(r: _Reader, joint: str, table: Any) -> LimitOverride:
    """One joint's [limits] override: finite positions (q_min < q_max), positive speed and effort."""
    if not isinstance(table, dict):
        raise r.fail(f"limits.{joint}", "expected a table {q_min, q_max, qd_max, tau_max}")
    for key in table:
        if key not in _LIMIT_FIELDS:
            raise r.fail(f"limits.{joint}.{key}", f"unknown limit (known: {', '.join(_LIMIT_FIELDS)})")
    where = f"limits.{joint}"
    out = LimitOverride(
        q_min=r.number(table, "q_min", where, None, -MAX_ANGLE, MAX_ANGLE),
        q_max=r.number(table, "q_max", where, None, -MAX_ANGLE, MAX_ANGLE),
        qd_max=r.number(table, "qd_max", where, None, 0.0, 1e3, True),
        tau_max=r.number(table, "tau_max", where, None, 0.0, 1e5, True),
    )
    if out.q_min is not None and out.q_max is not None and out.q_min >= out.q_max:
        raise r.fail(f"{where}.q_max", f"q_max {out.q_max:g} is not above q_min {out.q_min:g}")
    return out


def _body_pairs(r: _Reader, table: dict, key: str) -> tuple[tuple[str, str], ...]:
    pairs = r.get(table, key, list, "mujoco", [])
    for p in pairs:
        if not (isinstance(p, list) and len(p) == 2 and all(isinstance(b, str) for b in p)):
            raise r.fail(f"mujoco.{key}", "expected a list of [body, body] pairs")
    return tuple((a, b) for a, b in pairs)


def _model_source(r: _Reader, table: dict, path: Path) -> ModelSource:
    r.known(table, {"distribution", "package_root", "urdf", "srdf", "package_dirs", "pelvis"}, "model")
    dist_name = r.get(table, "distribution", str, "model", None)
    if dist_name is not None:
        try:
            dist = importlib.metadata.distribution(dist_name)
        except importlib.metadata.PackageNotFoundError as exc:
            raise r.fail("model.distribution", f"python package {dist_name!r} is not installed") from exc
        root = Path(str(dist.locate_file(r.get(table, "package_root", str, "model", ""))))
    else:
        root = path.resolve().parent
    urdf = root / r.get(table, "urdf", str, "model")
    if not urdf.is_file():
        raise r.fail("model.urdf", f"no such file: {urdf}")
    srdf_name = r.get(table, "srdf", str, "model", None)
    srdf = None if srdf_name is None else root / srdf_name
    if srdf is not None and not srdf.is_file():
        raise r.fail("model.srdf", f"no such file: {srdf}")
    extra = [root / p for p in r.names(table, "package_dirs", "model", [])]
    return ModelSource(
        urdf=urdf, srdf=srdf, package_dirs=tuple([root, *extra]), pelvis=r.get(table, "pelvis", str, "model")
    )


def _sole(r: _Reader, table: Any, i: int) -> Sole:
    where = f"soles[{i}]"
    if not isinstance(table, dict):
        raise r.fail("soles", f"{where}: expected a table")
    r.known(table, {"name", "body", "corners"}, "soles")
    corners = r.get(table, "corners", list, "soles")
    ok = len(corners) >= 3 and all(
        isinstance(c, list)
        and len(c) == 3
        and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and abs(x) <= 1 for x in c)
        for c in corners
    )
    if not ok:
        raise r.fail("soles", f"{where}.corners: expected at least 3 points [x, y, z] (finite, within 1 m)")
    return Sole(
        name=r.get(table, "name", str, "soles"),
        body=r.get(table, "body", str, "soles"),
        corners=tuple(tuple(float(x) for x in c) for c in corners),
    )
