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


_SECTIONS = ("version", "name", "units", "documentation", "root", "bonedata", "hierarchy", "skin")


def read_asf(path: str | Path) -> AsfSkeleton:
    path = Path(path)
    lines = read_text(path).splitlines()
    _check_first_line(lines, path)
    parse = _AsfSections(path)
    handlers = {"units": parse.units, "root": parse.root, "bonedata": parse.bone, "hierarchy": parse.hierarchy}
    section = ""
    for n, raw in enumerate(lines, 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        tokens = line.split()
        if tokens[0].startswith(":"):
            section = tokens[0][1:].lower()
            if section not in _SECTIONS:
                raise BadInput(f"unknown ASF section {tokens[0]!r}", path, n)
        elif section in handlers:
            handlers[section](tokens[0], tokens, n)
    parse.check_complete(len(lines))
    order, parents = _joint_tree(parse.bones, parse.edges, path, len(lines))
    return AsfSkeleton(
        path, parse.length_unit, parse.degrees, parse.root_order, parse.root_axis_order, parse.root_position,
        parse.root_orientation, parse.bones, tuple(order), tuple(parents),
    )  # fmt: skip


def _check_first_line(lines: list[str], path: Path) -> None:
    first = next(((n, ln.strip()) for n, ln in enumerate(lines, 1) if ln.strip() and not ln.startswith("#")), None)
    if first is None or not first[1].startswith(":"):
        n = first[0] if first else 1
        raise BadInput("not an ASF skeleton file (expected ':version', ':units', ':root', ...)", path, n)


class _AsfSections:
    """What read_asf collects from the sections that carry data, one method a section; each takes
    a line's first token (`key`), all its tokens and its line number."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.length_unit: float | None = None
        self.degrees = True
        self.root_order: tuple[str, ...] = ("TX", "TY", "TZ", "RX", "RY", "RZ")
        self.root_axis_order = "XYZ"
        self.root_position = np.zeros(3)
        self.root_orientation = np.zeros(3)
        self.bones: dict[str, AsfBone] = {}
        self.edges: list[tuple[str, list[str], int]] = []  # :hierarchy lines: parent, children, line
        self.current: dict | None = None  # the open begin/end bone block
        self.in_limits = False

    def units(self, key: str, tokens: list[str], n: int) -> None:
        if key == "length":
            self.length_unit = float(_floats(tokens[1:], 1, "units length", self.path, n)[0])
            if self.length_unit <= 0:
                raise BadInput("units length must be positive", self.path, n)
        elif key == "angle":
            self.degrees = tokens[1:2] != ["rad"]

    def root(self, key: str, tokens: list[str], n: int) -> None:
        if key == "order":
            self.root_order = tuple(t.upper() for t in tokens[1:])
            if sorted(self.root_order) != ["RX", "RY", "RZ", "TX", "TY", "TZ"]:
                raise BadInput(f"root order must list TX TY TZ RX RY RZ, got {' '.join(tokens[1:])}", self.path, n)
        elif key == "axis":
            self.root_axis_order = tokens[1].upper() if len(tokens) > 1 else "XYZ"
        elif key == "position":
            self.root_position = _floats(tokens[1:], 3, "root position", self.path, n)
        elif key == "orientation":
            self.root_orientation = _floats(tokens[1:], 3, "root orientation", self.path, n)

    def bone(self, key: str, tokens: list[str], n: int) -> None:
        if key == "begin":
            self.current = {"line": n, "dof": ()}
            self.in_limits = False
        elif key == "end":
            self._end_bone(n)
        elif self.current is None:
            raise BadInput(f"{key!r} outside a begin/end bone block", self.path, n)
        else:
            self._bone_field(self.current, key, tokens, n)

    def _end_bone(self, n: int) -> None:
        if self.current is None:
            raise BadInput("'end' without 'begin'", self.path, n)
        bone = _finish_bone(self.current, self.path)
        if bone.name in self.bones or bone.name == "root":
            raise BadInput(f"duplicate bone name {bone.name!r}", self.path, self.current["line"])
        self.bones[bone.name] = bone
        self.current = None

    def _bone_field(self, current: dict, key: str, tokens: list[str], n: int) -> None:
        path = self.path
        if key in ("id", "name"):
            self.in_limits = False
            if key == "name":
                current["name"] = tokens[1] if len(tokens) > 1 else ""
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
            self.in_limits = True
        elif not (self.in_limits and key.startswith("(") or key in ("bodymass", "cofmass")):
            raise BadInput(f"unexpected {key[:40]!r} in a bone block", path, n)

    def hierarchy(self, key: str, tokens: list[str], n: int) -> None:
        if key not in ("begin", "end"):
            self.edges.append((key, tokens[1:], n))

    def check_complete(self, n_lines: int) -> None:
        if self.current is not None:
            raise BadInput("bone block without 'end' (truncated file?)", self.path, self.current["line"])
        if not self.bones:
            raise BadInput("no :bonedata bones", self.path, n_lines)
        if not self.edges:
            raise BadInput("no :hierarchy", self.path, n_lines)


def _joint_tree(
    bones: dict[str, AsfBone], edges: list[tuple[str, list[str], int]], path: Path, n_lines: int
) -> tuple[list[str], list[int]]:
    """ "root" then every bone breadth-first from it, and each one's parent index."""
    children: dict[str, list[str]] = {}
    for parent, kids, n in edges:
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
                raise BadInput(f"bone {kid!r} appears twice in the hierarchy", path, n_lines)
            seen.add(kid)
            order.append(kid)
            parents.append(index)
            stack.append((kid, len(order) - 1))
    orphans = [b for b in bones if b not in seen]
    if orphans:
        where = bones[orphans[0]].line
        raise BadInput(f"bones not reached from root in the :hierarchy: {', '.join(orphans)}", path, where)
    return order, parents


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
        if len(tokens) == 1 and tokens[0].isdigit():
            close()
            number = int(tokens[0])
            if numbers and number != numbers[-1] + 1:
                raise BadInput(f"frame {number} follows frame {numbers[-1]}", path, n)
            numbers.append(number)
            frame_lines.append(n)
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


# ----------------------------------------------------------------------------- the clip format (bench.clips.formats)

FORMAT = "asf/amc"
SUFFIXES = (".amc",)
SIDECAR = "asf"
SIDECAR_SUFFIXES = (".asf",)


def asf_for(amc: Path) -> Path | None:
    """The ASF skeleton of an AMC file in the same folder: `SS_TT.amc` -> `SS.asf`, else `SS_TT.asf`."""
    folders = [amc.parent]
    if amc.is_symlink():  # a clip set of links: the skeleton may sit beside the link's target
        folders.append(amc.resolve().parent)
    for folder in folders:
        for stem in (amc.stem.split("_")[0], amc.stem):
            for suffix in (".asf", ".ASF"):
                path = folder / (stem + suffix)
                if path.is_file():
                    return path
    return None


def sidecars(amc: Path) -> tuple[Path, ...]:
    asf = asf_for(amc)
    return (asf,) if asf is not None else ()


def missing_sidecar(amc: Path) -> str:
    return f"no ASF skeleton for this AMC (looked for {amc.stem.split('_')[0]}.asf beside it); give --asf FILE"


def sidecar_given(asf: Path) -> str:
    amcs = sorted(p.name for p in asf.parent.glob(f"{asf.stem}_*.amc")) if asf.parent.is_dir() else []
    hint = f" (beside it: {', '.join(amcs[:3])})" if amcs else " and there is no AMC beside it"
    return f"an ASF file is a skeleton without motion: give its AMC file{hint}"


def read_clip(path: Path, sidecar: Path | None = None) -> RawClip:
    """The AMC at `path` on the skeleton `sidecar` (its .asf; bench.clips.load_clip finds it)."""
    skeleton = read_asf(sidecar)
    return amc_to_raw(skeleton, read_amc(path, skeleton))
