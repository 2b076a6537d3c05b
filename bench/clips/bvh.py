"""BVH (Biovision Hierarchy): reader, writer, and conversion to a `RawClip`.

What real files contain, and this reader handles: any Euler channel order per joint (mixed
within one file), position channels on any joint (used *instead of* the OFFSET), a dummy root,
End Sites (their tips are kept), TAB or space separators, CRLF/LF/CR line ends, numbers like
`.0083333` or `1.87e-05`, and CMU's synthetic T-pose row 0 (detected and dropped; see
`_cmu_tpose_row`). Everything malformed raises `BadInput(message, file, line)`.

BVH semantics: channel order `Zrotation Yrotation Xrotation` means R = Rz(z) @ Ry(y) @ Rx(x)
(intrinsic rotations, first channel outermost), which is scipy's intrinsic "ZYX".
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from bench.clips.skeleton import RawClip
from bench.clips.text import read_text
from bench.errors import BadInput

ROTATION_CHANNELS = {"Xrotation": "X", "Yrotation": "Y", "Zrotation": "Z"}
POSITION_CHANNELS = {"Xposition": 0, "Yposition": 1, "Zposition": 2}
ABSURD = 1e7  # no angle in degrees or length in any unit is this large in a human motion


class BvhJoint(NamedTuple):
    name: str
    parent: int  # -1 for the root
    offset: np.ndarray  # [3]
    channels: tuple[str, ...]
    line: int  # where the joint is declared (for messages)


class BvhFile(NamedTuple):
    path: Path
    joints: tuple[BvhJoint, ...]
    end_sites: dict[int, np.ndarray]  # joint index -> [3] tip offset
    frame_time: float
    data: np.ndarray  # [T, C] every MOTION row as written
    first_row_line: int  # line number of data row 0

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def parents(self) -> tuple[int, ...]:
        return tuple(j.parent for j in self.joints)

    @property
    def offsets(self) -> np.ndarray:
        return np.array([j.offset for j in self.joints]).reshape(-1, 3)

    @property
    def fps(self) -> float:
        """1 / Frame Time, snapped to a whole rate when the file rounds it (`.0083333` is 120)."""
        return snap_fps(1.0 / self.frame_time)

    def columns(self) -> list[tuple[int, str, int]]:
        """(joint index, channel name, data column) for every channel, in file order."""
        out, col = [], 0
        for j, joint in enumerate(self.joints):
            for ch in joint.channels:
                out.append((j, ch, col))
                col += 1
        return out

    def unwrapped(self) -> np.ndarray:
        """The data with every rotation channel unwrapped in time (no jumps above 180 deg).

        Use this, or the rotation matrices, for derivatives: the files wrap at +-180 deg.
        """
        data = self.data.copy()
        rot_cols = [c for _, ch, c in self.columns() if ch in ROTATION_CHANNELS]
        if rot_cols and len(data) > 1:
            data[:, rot_cols] = np.unwrap(data[:, rot_cols], period=360.0, axis=0)
        return data


def snap_fps(rate: float) -> float:
    whole = round(rate)
    return float(whole) if whole > 0 and abs(rate - whole) < 1e-4 * rate else rate


class _Tokens:
    """The header's tokens with their line numbers."""

    def __init__(self, lines: Sequence[str], path: Path, end: int):
        self.items: list[tuple[str, int]] = []
        for n, line in enumerate(lines[:end], start=1):
            self.items.extend((tok, n) for tok in line.split())
        self.i = 0
        self.path = path
        self.last_line = max(end, 1)

    def peek(self) -> str | None:
        return self.items[self.i][0] if self.i < len(self.items) else None

    def line(self) -> int:
        return self.items[self.i][1] if self.i < len(self.items) else self.last_line

    def next(self, what: str) -> tuple[str, int]:
        if self.i >= len(self.items):
            raise BadInput(f"header ends early: expected {what}", self.path, self.last_line)
        tok = self.items[self.i]
        self.i += 1
        return tok

    def expect(self, word: str) -> int:
        tok, line = self.next(repr(word))
        if tok != word:
            raise BadInput(f"expected {word!r}, found {tok!r}", self.path, line)
        return line

    def number(self, what: str) -> float:
        tok, line = self.next(what)
        try:
            value = float(tok)
        except ValueError:
            raise BadInput(f"{what}: {tok!r} is not a number", self.path, line) from None
        if not math.isfinite(value) or abs(value) > ABSURD:
            raise BadInput(f"{what}: {tok!r} is not a usable value", self.path, line)
        return value


def _parse_hierarchy(tokens: _Tokens, path: Path) -> tuple[list[BvhJoint], dict[int, np.ndarray]]:
    joints: list[BvhJoint] = []
    end_sites: dict[int, np.ndarray] = {}
    seen: dict[str, int] = {}
    tok, line = tokens.next("'HIERARCHY'")
    if tok != "HIERARCHY":
        raise BadInput(f"not a BVH file: expected 'HIERARCHY', found {tok[:40]!r}", path, line)
    tok, line = tokens.next("'ROOT'")
    if tok != "ROOT":
        raise BadInput(f"expected 'ROOT', found {tok[:40]!r}", path, line)

    def name_rest(line_no: int) -> str:
        parts = []
        while tokens.peek() is not None and tokens.line() == line_no and tokens.peek() != "{":
            parts.append(tokens.next("a name")[0])
        if not parts:
            raise BadInput("joint without a name", path, line_no)
        return " ".join(parts)

    def joint(parent: int, line_no: int) -> None:
        name = name_rest(line_no)
        if name in seen:
            raise BadInput(f"duplicate joint name {name!r} (first on line {seen[name]})", path, line_no)
        seen[name] = line_no
        tokens.expect("{")
        offset = None
        channels: tuple[str, ...] = ()
        index = len(joints)
        joints.append(BvhJoint(name, parent, np.zeros(3), (), line_no))
        while True:
            tok, tline = tokens.next("'}'")
            if tok == "OFFSET":
                offset = np.array([tokens.number(f"OFFSET of {name}") for _ in range(3)])
            elif tok == "CHANNELS":
                n_tok, n_line = tokens.next("a channel count")
                if not n_tok.isdigit():
                    raise BadInput(f"CHANNELS of {name}: {n_tok!r} is not a count", path, n_line)
                names = []
                for _ in range(int(n_tok)):
                    ch, ch_line = tokens.next("a channel name")
                    if ch not in ROTATION_CHANNELS and ch not in POSITION_CHANNELS:
                        if ch in ("JOINT", "End", "}", "OFFSET", "CHANNELS"):
                            raise BadInput(
                                f"CHANNELS of {name} declares {n_tok} channels but lists {len(names)}", path, n_line
                            )
                        raise BadInput(f"unknown channel {ch!r} for joint {name}", path, ch_line)
                    if ch in names:
                        raise BadInput(f"channel {ch} listed twice for joint {name}", path, ch_line)
                    names.append(ch)
                channels = tuple(names)
            elif tok == "JOINT":
                joint(index, tline)
            elif tok == "End":
                site_line = tline
                if tokens.peek() == "Site":
                    tokens.next("'Site'")
                tokens.expect("{")
                tokens.expect("OFFSET")
                end_sites[index] = np.array([tokens.number(f"End Site OFFSET of {name}") for _ in range(3)])
                tok2, l2 = tokens.next("'}'")
                if tok2 != "}":
                    raise BadInput(f"End Site of {name}: expected '}}', found {tok2!r}", path, l2 or site_line)
            elif tok == "}":
                break
            else:
                raise BadInput(f"unexpected {tok[:40]!r} in joint {name}", path, tline)
        if offset is None:
            raise BadInput(f"joint {name} has no OFFSET", path, line_no)
        joints[index] = BvhJoint(name, parent, offset, channels, line_no)

    joint(-1, line)
    if tokens.peek() == "ROOT":
        raise BadInput("more than one ROOT: only one skeleton per file is supported", path, tokens.line())
    if tokens.peek() is not None:
        raise BadInput(f"unexpected {tokens.peek()[:40]!r} after the hierarchy", path, tokens.line())
    return joints, end_sites


def _header_value(line: str, key: str, path: Path, n: int) -> str:
    if not line.strip().startswith(key):
        raise BadInput(f"expected '{key}', found {line.strip()[:40]!r}", path, n)
    return line.strip()[len(key) :].strip()


def read_bvh(path: str | Path) -> BvhFile:
    """Parse a BVH file; every row of MOTION is kept as written."""
    path = Path(path)
    text = read_text(path)
    lines = text.splitlines()
    motion_at = next((i for i, ln in enumerate(lines) if ln.strip() == "MOTION"), None)
    first = next((ln for ln in lines if ln.strip()), "")
    if not first.strip().startswith("HIERARCHY"):
        n = next((i for i, ln in enumerate(lines, 1) if ln.strip()), 1)
        raise BadInput(f"not a BVH file: it starts with {first.strip()[:40]!r}, not 'HIERARCHY'", path, n)
    if motion_at is None:
        tokens = _Tokens(lines, path, len(lines))
        _parse_hierarchy(tokens, path)  # reports where a truncated hierarchy ends
        raise BadInput("no MOTION section (truncated file?)", path, max(len(lines), 1))
    tokens = _Tokens(lines, path, motion_at)
    joints, end_sites = _parse_hierarchy(tokens, path)

    rest = [(i, ln) for i, ln in enumerate(lines[motion_at + 1 :], start=motion_at + 2) if ln.strip()]
    if len(rest) < 2:
        raise BadInput("MOTION has no 'Frames:' and 'Frame Time:' lines", path, len(lines))
    (n_frames_line, frames_text), (n_time_line, time_text) = rest[0], rest[1]
    value = _header_value(frames_text, "Frames:", path, n_frames_line)
    if not value.isdigit():
        raise BadInput(f"Frames: {value[:40]!r} is not a frame count", path, n_frames_line)
    declared = int(value)
    value = _header_value(time_text, "Frame Time:", path, n_time_line)
    try:
        frame_time = float(value)
    except ValueError:
        raise BadInput(f"Frame Time: {value[:40]!r} is not a number", path, n_time_line) from None
    if not (math.isfinite(frame_time) and 1e-5 <= frame_time <= 10.0):
        raise BadInput(f"Frame Time {value!r} is not a usable frame time (seconds)", path, n_time_line)
    if declared == 0:
        raise BadInput("the file has no frames (Frames: 0)", path, n_frames_line)

    rows = rest[2:]
    width = sum(len(j.channels) for j in joints)
    if width == 0:
        raise BadInput("no joint has CHANNELS", path, joints[0].line)
    if not rows:
        raise BadInput(f"no MOTION rows, 'Frames: {declared}' declared (truncated?)", path, len(lines))
    data = _parse_rows(rows, width, path)
    if len(data) > declared:
        raise BadInput(f"more MOTION rows than 'Frames: {declared}' ({len(data)} rows)", path, rows[declared][0])
    if len(data) < declared:
        raise BadInput(
            f"the file ends after {len(data)} of the {declared} frames it declares (truncated?)", path, rows[-1][0]
        )
    return BvhFile(path, tuple(joints), end_sites, frame_time, data, rows[0][0])


def _parse_rows(rows: list[tuple[int, str]], width: int, path: Path) -> np.ndarray:
    split = [r[1].split() for r in rows]
    for (n, _), toks in zip(rows, split, strict=True):
        if len(toks) != width:
            few = "fewer" if len(toks) < width else "more"
            raise BadInput(f"{len(toks)} values, {few} than the {width} channels declared", path, n)
    flat = [t for toks in split for t in toks]
    try:
        data = np.array(flat, dtype=np.float64).reshape(len(rows), width)
    except ValueError:
        for (n, _), toks in zip(rows, split, strict=True):
            for t in toks:
                try:
                    float(t)
                except ValueError:
                    raise BadInput(f"{t[:40]!r} is not a number", path, n) from None
        raise
    bad = ~np.isfinite(data) | (np.abs(data) > ABSURD)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        what = "not finite" if not np.isfinite(data[r, c]) else "absurdly large"
        raise BadInput(f"value {split[r][c]!r} in column {c + 1} is {what}", path, rows[r][0])
    return data


def _cmu_tpose_row(bvh: BvhFile) -> bool:
    """Whether row 0 is a synthetic T-pose added by a CMU conversion (B. Hahne's cgspeed BVHs).

    Signature: the root's position equals row 1's, and every rotation in row 0 is a whole number
    of degrees while row 1 is not (the added pose is written as `0 0 0 -21 ...`).
    """
    if len(bvh.data) < 2:
        return False
    row0, row1 = bvh.data[0], bvh.data[1]
    cols = bvh.columns()
    rot = [c for _, ch, c in cols if ch in ROTATION_CHANNELS]
    root_pos = [c for j, ch, c in cols if j == 0 and ch in POSITION_CHANNELS]
    if not rot:
        return False
    whole0 = np.all(np.abs(row0[rot] - np.round(row0[rot])) < 1e-9)
    whole1 = np.all(np.abs(row1[rot] - np.round(row1[rot])) < 1e-9)
    same_root = np.allclose(row0[root_pos], row1[root_pos], atol=1e-4) if root_pos else True
    return bool(whole0 and not whole1 and same_root)


def bvh_to_raw(bvh: BvhFile) -> RawClip:
    """Local rotations (matrices) and translations per frame; CMU's T-pose row 0 dropped."""
    dropped = (0,) if _cmu_tpose_row(bvh) else ()
    data = bvh.data[len(dropped) :]
    T, J = len(data), len(bvh.joints)
    rotations = np.tile(np.eye(3), (T, J, 1, 1))
    translations = np.tile(bvh.offsets, (T, 1, 1))
    groups: dict[str, list[tuple[int, list[int]]]] = {}
    col = 0
    for j, joint in enumerate(bvh.joints):
        axes, cols = "", []
        for ch in joint.channels:
            if ch in ROTATION_CHANNELS:
                axes += ROTATION_CHANNELS[ch]
                cols.append(col)
            else:
                translations[:, j, POSITION_CHANNELS[ch]] = data[:, col]
            col += 1
        if axes:
            groups.setdefault(axes, []).append((j, cols))
    for axes, members in groups.items():
        idx = [j for j, _ in members]
        values = data[:, [c for _, cols in members for c in cols]].reshape(T * len(idx), len(axes))
        mats = Rotation.from_euler(axes, values, degrees=True).as_matrix()
        rotations[:, idx] = mats.reshape(T, len(idx), 3, 3)
    return RawClip(
        format="bvh",
        names=bvh.names,
        parents=bvh.parents,
        offsets=bvh.offsets,
        local_rotations=rotations,
        local_translations=translations,
        end_sites=dict(bvh.end_sites),
        fps=bvh.fps,
        file_frames=len(bvh.data),
        dropped_frames=dropped,
        units_to_m=None,
    )


def rotation_channels(rotations: np.ndarray, channels: Sequence[str]) -> np.ndarray:
    """Euler values in degrees [T, k] for the rotation channels of one joint, in file order.

    `rotations` [T, 3, 3]; the values are unwrapped in time so that a written file is continuous.
    """
    axes = "".join(ROTATION_CHANNELS[c] for c in channels if c in ROTATION_CHANNELS)
    if len(axes) != 3:
        raise ValueError(f"need three rotation channels to write a rotation, got {axes!r}")
    values = Rotation.from_matrix(rotations).as_euler(axes, degrees=True)
    return np.unwrap(values, period=360.0, axis=0) if len(values) > 1 else values


def write_bvh(
    path: str | Path,
    names: Sequence[str],
    parents: Sequence[int],
    offsets: np.ndarray,
    channels: Sequence[Sequence[str]],
    data: np.ndarray,
    frame_time: float,
    end_sites: dict[int, np.ndarray] | None = None,
    decimals: int = 10,
) -> Path:
    """Write a BVH file. Joints must be given parent-first; `data` [T, C] holds every channel."""
    path = Path(path)
    end_sites = end_sites or {}
    children: dict[int, list[int]] = {}
    for j, p in enumerate(parents):
        children.setdefault(p, []).append(j)
    out = io.StringIO()
    out.write("HIERARCHY\n")

    def vec(v: np.ndarray) -> str:
        return " ".join(f"{x:.6f}" for x in v)

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        out.write(f"{pad}{'ROOT' if parents[j] < 0 else 'JOINT'} {names[j]}\n{pad}{{\n")
        out.write(f"{pad}\tOFFSET {vec(offsets[j])}\n")
        if channels[j]:
            out.write(f"{pad}\tCHANNELS {len(channels[j])} {' '.join(channels[j])}\n")
        for c in children.get(j, []):
            emit(c, depth + 1)
        if j in end_sites:
            out.write(f"{pad}\tEnd Site\n{pad}\t{{\n{pad}\t\tOFFSET {vec(end_sites[j])}\n{pad}\t}}\n")
        out.write(f"{pad}}}\n")

    emit(children[-1][0], 0)
    out.write(f"MOTION\nFrames: {len(data)}\nFrame Time: {frame_time:.7f}\n")
    np.savetxt(out, np.asarray(data, float), fmt=f"%.{decimals}f", delimiter=" ")
    path.write_text(out.getvalue())
    return path


# ----------------------------------------------------------------------------- the clip format (bench.clips.formats)

FORMAT = "bvh"
SUFFIXES = (".bvh",)


def read_clip(path: Path, sidecar: Path | None = None) -> RawClip:
    return bvh_to_raw(read_bvh(path))
