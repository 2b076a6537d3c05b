"""CMU ASF (skeleton) + AMC (motion) reader, and conversion to a `RawClip`.

Conventions (Acclaim, as CMU writes them):
- A bone starts at its parent's end. Its `direction` (unit, world axes at rest) and `length`
  place its end; its `axis a b c XYZ` gives the bone frame C = Rz(c) Ry(b) Rx(a) (XYZ: x first).
- AMC values for a bone are in its `dof` order; M is built in that order (rx ry rz: x first).
  The bone's rotation relative to its parent is L = C M C^-1, its world rotation R = R_parent L,
  and its end is start + length * R @ direction.
- The root takes `TX TY TZ` as the translation and `RX RY RZ` (in its `order`) as the rotation
  about the `orientation` frame.

In the RawClip, each bone becomes the joint at its START (as in BVH, where a joint is the origin
of the frame that moves its child bones): joint `lhumerus` is the shoulder, with the rotation R
of the humerus; a leaf bone's end is that joint's End Site. The joint frames are the world axes
at rest (R = I in the rest pose), like a BVH file's. Length unit: `:units length L` means
1/L inch per unit (CMU: 0.45), so units_to_m = 0.0254 / L. The AMC has no frame rate: 120 fps,
CMU's rate. Angles are taken as written (they run past +-360 deg and are not clamped to `limits`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from bench.clips.skeleton import RawClip
from bench.clips.text import read_text
from bench.errors import BadInput
from bench.limits import MAX_JOINTS, check_duration, check_frames

CMU_FPS = 120.0
ABSURD = 1e7
_ROT = {"rx": "x", "ry": "y", "rz": "z"}


class AsfBone(NamedTuple):
    name: str
    direction: np.ndarray  # [3] unit vector, world axes at rest
    length: float
    axis: np.ndarray  # [3] angles of the bone frame
    axis_order: str  # e.g. "XYZ"
    dof: tuple[str, ...]  # e.g. ("rx", "ry", "rz")
    line: int


class AsfSkeleton(NamedTuple):
    path: Path
    length_unit: float | None  # `:units length` (CMU 0.45), None if absent
    degrees: bool  # `:units angle deg`
    root_order: tuple[str, ...]  # e.g. ("TX", "TY", "TZ", "RX", "RY", "RZ")
    root_axis_order: str
    root_position: np.ndarray
    root_orientation: np.ndarray
    bones: dict[str, AsfBone]
    joint_order: tuple[str, ...]  # "root" then every bone, parent first
    parents: tuple[int, ...]  # into joint_order

    def dof_columns(self) -> dict[str, tuple[int, int]]:
        """name -> (first column, count) in an AMC frame vector: root first, then bones in joint order."""
        cols, at = {"root": (0, len(self.root_order))}, len(self.root_order)
        for name in self.joint_order[1:]:
            n = len(self.bones[name].dof)
            if n:
                cols[name] = (at, n)
                at += n
        return cols


class AmcMotion(NamedTuple):
    path: Path
    values: np.ndarray  # [T, D] per frame, columns as AsfSkeleton.dof_columns()
    degrees: bool
    frame_numbers: np.ndarray  # [T] as written


def _floats(tokens: list[str], n: int, what: str, path: Path, line: int) -> np.ndarray:
    if len(tokens) < n:
        raise BadInput(f"{what}: expected {n} numbers, found {len(tokens)}", path, line)
    try:
        values = np.array([float(t) for t in tokens[:n]])
    except ValueError:
        bad = next(t for t in tokens[:n] if not _is_number(t))
        raise BadInput(f"{what}: {bad[:40]!r} is not a number", path, line) from None
    if not np.all(np.isfinite(values)) or np.any(np.abs(values) > ABSURD):
        raise BadInput(f"{what}: unusable value in {' '.join(tokens[:n])[:60]!r}", path, line)
    return values


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def read_asf(path: str | Path) -> AsfSkeleton:
    path = Path(path)
    lines = read_text(path).splitlines()
    first = next(((n, ln.strip()) for n, ln in enumerate(lines, 1) if ln.strip() and not ln.startswith("#")), None)
    if first is None or not first[1].startswith(":"):
        n = first[0] if first else 1
        raise BadInput("not an ASF skeleton file (expected ':version', ':units', ':root', ...)", path, n)
    section = ""
    length_unit: float | None = None
    degrees = True
    root_order: tuple[str, ...] = ("TX", "TY", "TZ", "RX", "RY", "RZ")
    root_axis_order = "XYZ"
    root_position = np.zeros(3)
    root_orientation = np.zeros(3)
    bones: dict[str, AsfBone] = {}
    hierarchy: list[tuple[str, list[str], int]] = []
    current: dict | None = None
    in_limits = False
    for n, raw in enumerate(lines, 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        tokens = line.split()
        key = tokens[0]
        if key.startswith(":"):
            section = key[1:].lower()
            if section not in ("version", "name", "units", "documentation", "root", "bonedata", "hierarchy", "skin"):
                raise BadInput(f"unknown ASF section {key!r}", path, n)
            continue
        if section == "units":
            if key == "length":
                length_unit = float(_floats(tokens[1:], 1, "units length", path, n)[0])
                if length_unit <= 0:
                    raise BadInput("units length must be positive", path, n)
            elif key == "angle":
                degrees = tokens[1:2] != ["rad"]
        elif section == "root":
            if key == "order":
                root_order = tuple(t.upper() for t in tokens[1:])
                if sorted(root_order) != ["RX", "RY", "RZ", "TX", "TY", "TZ"]:
                    raise BadInput(f"root order must list TX TY TZ RX RY RZ, got {' '.join(tokens[1:])}", path, n)
            elif key == "axis":
                root_axis_order = tokens[1].upper() if len(tokens) > 1 else "XYZ"
            elif key == "position":
                root_position = _floats(tokens[1:], 3, "root position", path, n)
            elif key == "orientation":
                root_orientation = _floats(tokens[1:], 3, "root orientation", path, n)
        elif section == "bonedata":
            if key == "begin":
                current = {"line": n, "dof": ()}
                in_limits = False
            elif key == "end":
                if current is None:
                    raise BadInput("'end' without 'begin'", path, n)
                bone = _finish_bone(current, path)
                if bone.name in bones or bone.name == "root":
                    raise BadInput(f"duplicate bone name {bone.name!r}", path, current["line"])
                bones[bone.name] = bone
                current = None
            elif current is None:
                raise BadInput(f"{key!r} outside a begin/end bone block", path, n)
            elif key == "id":
                in_limits = False
            elif key == "name":
                current["name"] = tokens[1] if len(tokens) > 1 else ""
                in_limits = False
            elif key == "direction":
                current["direction"] = _floats(tokens[1:], 3, "direction", path, n)
            elif key == "length":
                current["length"] = float(_floats(tokens[1:], 1, "length", path, n)[0])
            elif key == "axis":
                current["axis"] = _floats(tokens[1:], 3, "axis", path, n)
                current["axis_order"] = tokens[4].upper() if len(tokens) > 4 else "XYZ"
            elif key == "dof":
                dof = tuple(t.lower() for t in tokens[1:])
                unknown = [d for d in dof if d not in _ROT]
                if unknown:
                    raise BadInput(f"unsupported dof {unknown[0]!r} (only rx ry rz on bones)", path, n)
                current["dof"] = dof
            elif key == "limits":
                in_limits = True
            elif in_limits and key.startswith("(") or key in ("bodymass", "cofmass"):
                pass
            else:
                raise BadInput(f"unexpected {key[:40]!r} in a bone block", path, n)
        elif section == "hierarchy":
            if key in ("begin", "end"):
                continue
            hierarchy.append((key, tokens[1:], n))
    if current is not None:
        raise BadInput("bone block without 'end' (truncated file?)", path, current["line"])
    if not bones:
        raise BadInput("no :bonedata bones", path, len(lines))
    if not hierarchy:
        raise BadInput("no :hierarchy", path, len(lines))
    children: dict[str, list[str]] = {}
    for parent, kids, n in hierarchy:
        for name in [parent, *kids]:
            if name != "root" and name not in bones:
                raise BadInput(f"the hierarchy names an unknown bone {name!r}", path, n)
        children.setdefault(parent, []).extend(kids)
    order, parents = ["root"], [-1]
    stack = [("root", 0)]
    seen = {"root"}
    while stack:
        name, index = stack.pop(0)
        for kid in children.get(name, []):
            if kid in seen:
                raise BadInput(f"bone {kid!r} appears twice in the hierarchy", path, len(lines))
            seen.add(kid)
            order.append(kid)
            parents.append(index)
            stack.append((kid, len(order) - 1))
    if len(order) > MAX_JOINTS:
        raise BadInput(f"the hierarchy has more than {MAX_JOINTS} bones (the limit for a skeleton)", path)
    orphans = [b for b in bones if b not in seen]
    if orphans:
        where = bones[orphans[0]].line
        raise BadInput(f"bones not reached from root in the :hierarchy: {', '.join(orphans)}", path, where)
    return AsfSkeleton(
        path, length_unit, degrees, root_order, root_axis_order, root_position, root_orientation,
        bones, tuple(order), tuple(parents),
    )  # fmt: skip


def _finish_bone(block: dict, path: Path) -> AsfBone:
    for key in ("name", "direction", "length"):
        if key not in block:
            raise BadInput(f"bone block without {key!r}", path, block["line"])
    direction = block["direction"]
    norm = float(np.linalg.norm(direction))
    if block["length"] > 0 and norm < 1e-9:
        raise BadInput(f"bone {block['name']!r} has a zero direction", path, block["line"])
    return AsfBone(
        name=block["name"],
        direction=direction / norm if norm > 0 else direction,
        length=float(block["length"]),
        axis=block.get("axis", np.zeros(3)),
        axis_order=block.get("axis_order", "XYZ"),
        dof=block["dof"],
        line=block["line"],
    )


def read_amc(path: str | Path, skeleton: AsfSkeleton) -> AmcMotion:
    """The AMC's frames as [T, D] values; every bone with DoF must appear in every frame."""
    path = Path(path)
    lines = read_text(path).splitlines()
    cols = skeleton.dof_columns()
    order = list(cols)  # column order
    width = sum(n for _, n in cols.values())
    degrees = skeleton.degrees
    flat: list[str] = []
    numbers: list[int] = []
    frame_lines: list[int] = []
    current: dict[str, tuple[list[str], int]] | None = None

    def close() -> None:
        if current is None:
            return
        missing = [b for b in order if b not in current]
        if missing:
            them = "them" if len(missing) > 1 else "it"
            raise BadInput(
                f"frame {numbers[-1]} lacks {', '.join(missing[:5])} (the ASF gives {them} DoF)", path, frame_lines[-1]
            )
        for b in order:
            flat.extend(current[b][0])

    for n, raw in enumerate(lines, 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith(":"):
            if numbers:
                raise BadInput(f"header line {line[:40]!r} among the frames", path, n)
            word = line.upper()
            if word == ":RADIANS":
                degrees = False
            elif word == ":DEGREES":
                degrees = True
            continue
        tokens = line.split()
        if len(tokens) == 1 and tokens[0].isdigit() and len(tokens[0]) <= 12:
            close()
            number = int(tokens[0])
            if numbers and number != numbers[-1] + 1:
                raise BadInput(f"frame {number} follows frame {numbers[-1]}", path, n)
            numbers.append(number)
            frame_lines.append(n)
            if len(numbers) % 1000 == 0:  # early: before the frames' values pile up
                check_duration(path, len(numbers) / CMU_FPS, f"{len(numbers)} frames at {CMU_FPS:g} fps", n)
                check_frames(path, len(numbers), "frames", n)
            current = {}
            continue
        name = tokens[0]
        if current is None:
            if name not in cols:
                raise BadInput(f"not an AMC motion file: unexpected {line[:40]!r}", path, n)
            raise BadInput(f"{name[:40]!r} before the first frame number", path, n)
        if name not in cols:
            where = "has no DoF in" if name in skeleton.bones else "is not a bone of"
            raise BadInput(f"{name[:40]!r} {where} the skeleton {skeleton.path.name}", path, n)
        if name in current:
            raise BadInput(f"bone {name!r} twice in frame {numbers[-1]}", path, n)
        count = cols[name][1]
        if len(tokens) - 1 != count:
            raise BadInput(f"{name}: {len(tokens) - 1} values, the ASF declares {count} DoF", path, n)
        current[name] = (tokens[1:], n)
    close()
    if not numbers:
        raise BadInput("the AMC has no frames", path, max(len(lines), 1))
    try:
        values = np.array(flat, dtype=np.float64).reshape(len(numbers), width)
        bad_at = None
        bad = ~np.isfinite(values) | (np.abs(values) > ABSURD)
        if bad.any():
            bad_at = tuple(np.argwhere(bad)[0])
    except ValueError:
        values = None
        bad_at = None
    if values is None or bad_at is not None:
        _report_bad_value(lines, path)
        raise BadInput("unusable value", path)  # not reached: the scan above finds it
    return AmcMotion(path, values, degrees, np.array(numbers))


def _report_bad_value(lines: list[str], path: Path) -> None:
    """Find the first line with a non-numeric, non-finite or absurd value and raise BadInput there."""
    started = False
    for n, raw in enumerate(lines, 1):
        tokens = raw.split()
        if not tokens or raw.lstrip().startswith((":", "#")):
            continue
        if len(tokens) == 1 and tokens[0].isdigit():
            started = True
            continue
        if started:
            _floats(tokens[1:], len(tokens) - 1, tokens[0], path, n)


def _euler(order: str, angles: np.ndarray, degrees: bool) -> np.ndarray:
    """Rotation matrices for Euler angles applied in `order` (first letter first: extrinsic)."""
    return Rotation.from_euler(order.lower(), angles, degrees=degrees).as_matrix()


def amc_to_raw(skeleton: AsfSkeleton, motion: AmcMotion) -> RawClip:
    names = skeleton.joint_order
    T, J = len(motion.values), len(names)
    cols = skeleton.dof_columns()
    rotations = np.tile(np.eye(3), (T, J, 1, 1))
    translations = np.zeros((T, J, 3))
    offsets = np.zeros((J, 3))
    end_sites: dict[int, np.ndarray] = {}
    has_child = set(skeleton.parents)

    at, _ = cols["root"]
    order = skeleton.root_order
    root_vals = motion.values[:, at : at + len(order)]
    t_idx = [order.index(k) for k in ("TX", "TY", "TZ")]
    r_letters = [k[1] for k in order if k.startswith("R")]
    r_idx = [order.index("R" + a) for a in r_letters]
    translations[:, 0] = root_vals[:, t_idx]
    offsets[0] = skeleton.root_position
    C = _euler(skeleton.root_axis_order, skeleton.root_orientation, skeleton.degrees)
    M = _euler("".join(r_letters), root_vals[:, r_idx], motion.degrees)
    rotations[:, 0] = C @ M @ C.T

    for j in range(1, J):
        bone = skeleton.bones[names[j]]
        parent = skeleton.parents[j]
        if parent > 0:
            pb = skeleton.bones[names[parent]]
            offsets[j] = pb.length * pb.direction
        translations[:, j] = offsets[j]
        if bone.dof:
            at, count = cols[bone.name]
            C = _euler(bone.axis_order, bone.axis, skeleton.degrees)
            M = _euler("".join(_ROT[d] for d in bone.dof), motion.values[:, at : at + count], motion.degrees)
            rotations[:, j] = C @ M @ C.T
        if j not in has_child:
            end_sites[j] = bone.length * bone.direction
    unit = 0.0254 / skeleton.length_unit if skeleton.length_unit else None
    if unit is not None and not math.isfinite(unit):
        unit = None
    return RawClip(
        format="asf/amc",
        names=names,
        parents=skeleton.parents,
        offsets=offsets,
        local_rotations=rotations,
        local_translations=translations,
        end_sites=end_sites,
        fps=CMU_FPS,
        file_frames=len(motion.values),
        dropped_frames=(),
        units_to_m=unit,
    )
