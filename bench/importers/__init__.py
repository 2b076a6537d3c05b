"""Import motions written by other tools (and our own) as the robot's upper-body Motion.

`load_motion_file(path, format="auto", robot=None, fps=None) -> Imported`. Formats:
- `npz`: mimicbench's own motion file (CONTRACT.md), joints matched by name.
- `gmr`: GMR's pickle (`fps`, `root_pos`, `root_rot` xyzw, `dof_pos`), read by a restricted
  unpickler that refuses any global but numpy's array reconstruction.
- `csv`: BeyondMimic / LAFAN-style headerless rows (root xyz, root quaternion xyzw, joints);
  needs `fps`.
- `mjlab`: mjlab / BeyondMimic npz (`fps`, `joint_pos`, `joint_vel`, `body_pos_w`, `body_quat_w`
  wxyz, ...).
Name-less formats list the joints in the robot's documented order (`documented_joint_order`: the
full model's actuated joints; for G1 that is GMR's 29-dof order). The standing replay protocol
drives the upper body only: leg and root motion in the file is reported in `ignored_joints`;
upper-body joints the file lacks are held at the rest posture (`held_joints`).

The motion is a C2 curve through the samples (a cubic not-a-knot interpolating B-spline, or our
npz's own stored spline); the plan check judges the velocities and accelerations (hence torques)
of that curve, not any velocities the file stores.

An importer is one module registered in `IMPORTERS` (or by `register(module)`), defining
    FORMAT: str                     # its --format name
    SUFFIXES: tuple[str, ...]       # file suffixes that are this format whatever the content
    NPZ: str                        # (archive formats only) what it is, for the "neither" error
    def sniff(path, head: bytes) -> bool    # content test when no suffix decides (optional)
    def read(path: Path, fps: float | None) -> Raw
`detect_format` asks the suffixes first, then each importer's `sniff`, in the table's order.

`match_external(folder, clip_id) -> Path | None` finds the motion file for a clip in a folder of
third-party outputs (suites' `external` entries), by file stem.
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import Any, NamedTuple

import numpy as np
from scipy.interpolate import BSpline

from bench.clips.formats import clip_suffixes
from bench.errors import BadInput
from bench.importers import csvfile, gmr, mjlab, ours
from bench.importers.mapping import Mapping, Raw, choose_robot, documented_joint_order, map_joints
from bench.importers.npzfile import is_archive, read_npz
from bench.limits import check_duration, check_frames, read_bytes, regular_file
from bench.motion import Motion

# the importers, in the order their `sniff` is asked (our own npz before mjlab's)
IMPORTERS: list[ModuleType] = [ours, gmr, csvfile, mjlab]
FORMATS = tuple(m.FORMAT for m in IMPORTERS)  # the built-in ones ("npz", "gmr", "csv", "mjlab")

__all__ = [
    "FORMATS",
    "IMPORTERS",
    "Imported",
    "detect_format",
    "documented_joint_order",
    "formats",
    "load_motion_file",
    "match_external",
    "register",
]


def register(module: ModuleType) -> None:
    """Add an importer (see the module docstring for what it defines); its name must be new."""
    for attr in ("FORMAT", "SUFFIXES", "read"):
        if not hasattr(module, attr):
            raise TypeError(f"{module.__name__} is not an importer: no {attr}")
    if module.FORMAT in formats() or module.FORMAT == "auto":
        raise ValueError(f"{module.__name__}: format {module.FORMAT!r} is already registered")
    IMPORTERS.append(module)


def unregister(module: ModuleType) -> None:
    IMPORTERS[:] = [m for m in IMPORTERS if m is not module]


def formats() -> tuple[str, ...]:
    """Every registered format name, in the table's order."""
    return tuple(m.FORMAT for m in IMPORTERS)


def motion_suffixes() -> tuple[str, ...]:
    """The suffixes of motion files (what a folder of third-party outputs is searched for)."""
    named = [s for m in IMPORTERS for s in m.SUFFIXES]
    return tuple(dict.fromkeys(named + ([".npz"] if any(hasattr(m, "NPZ") for m in IMPORTERS) else [])))


def _importer(fmt: str) -> ModuleType:
    found = next((m for m in IMPORTERS if fmt == m.FORMAT), None)
    if found is None:
        raise BadInput(f"unknown format {fmt!r} (formats: auto, {', '.join(formats())})")
    return found


class Imported(NamedTuple):
    motion: Motion  # joints = the robot's upper_joint_names, in that order
    robot: str
    imported_joints: tuple[str, ...]  # upper-body joints taken from the file
    ignored_joints: tuple[str, ...]  # in the file, unused by the standing protocol ("root" = root pose)
    interpolation: str
    format: str
    fps: float  # the samples' rate (for our npz: frames / duration)
    root_pos: np.ndarray | None = None  # [T, 3] m, the file's world
    root_quat_wxyz: np.ndarray | None = None  # [T, 4]
    held_joints: tuple[str, ...] = ()  # upper-body joints the file lacks: held at rest
    fps_source: str = "file"  # "file", "--fps" or "times"
    frames: int = 0
    path: str = ""

    def describe(self) -> dict[str, Any]:
        """The import, in plain values (for `check` / `replay` output)."""
        return {
            "file": self.path,
            "format": self.format,
            "robot": self.robot,
            "frames": self.frames,
            "fps": self.fps,
            "fps_source": self.fps_source,
            "duration_s": self.motion.duration_s,
            "imported_joints": list(self.imported_joints),
            "ignored_joints": list(self.ignored_joints),
            "held_joints": list(self.held_joints),
            "interpolation": self.interpolation,
        }


def detect_format(path: str | Path) -> str:
    """By suffix (.pkl/.pickle, .csv), else by content (an .npz by its keys, a pickle, numbers)."""
    path = Path(path)
    suffix = path.suffix.lower()
    named = next((m for m in IMPORTERS if suffix in m.SUFFIXES), None)
    if named is not None:
        return named.FORMAT
    head = read_bytes(path, "motion file")[:4]  # a regular file within the size limit (bench.limits)
    for m in IMPORTERS:
        if hasattr(m, "sniff") and m.sniff(path, head):
            return m.FORMAT
    if is_archive(path, head):
        kinds = " nor ".join(m.NPZ for m in IMPORTERS if hasattr(m, "NPZ"))
        keys = ", ".join(sorted(read_npz(path)))
        raise BadInput(f"an .npz that is neither {kinds}; keys: {keys}", path)
    raise BadInput(f"cannot tell the format of this file: give --format ({', '.join(formats())})", path)


def load_motion_file(
    path: str | Path,
    format: str = "auto",
    robot: str | Any | None = None,
    fps: float | None = None,
) -> Imported:
    """Read a motion file as the upper-body Motion of `robot` (a name, a Robot, or None: the robot
    the file names, else the only robot whose joints fit). BadInput for any bad input."""
    path = Path(path)
    regular_file(path, "motion file")
    fmt = detect_format(path) if format == "auto" else format
    raw = _importer(fmt).read(path, fps)
    rob = choose_robot(path, robot, raw)
    n_cols = len(raw.motion.joint_names) if raw.motion is not None else raw.q.shape[1]
    mapping = map_joints(path, rob, raw, n_cols)
    if raw.motion is not None:
        check_frames(path, len(raw.motion.frame_times))
        check_duration(path, raw.motion.duration_s)
        motion = _select_spline(raw.motion, rob, mapping)
        frames = len(motion.frame_times)
        rate = (frames - 1) / motion.duration_s if motion.duration_s > 0 else float("nan")
    else:
        motion = _from_samples(path, rob, raw, mapping, fmt)
        frames, rate = len(raw.q), float(raw.fps)
    return Imported(
        motion=motion,
        robot=rob.name,
        imported_joints=mapping.imported,
        ignored_joints=mapping.ignored,
        interpolation=motion.interpolation,
        format=fmt,
        fps=rate,
        root_pos=raw.root_pos,
        root_quat_wxyz=raw.root_quat_wxyz,
        held_joints=mapping.held,
        fps_source=raw.fps_source,
        frames=frames,
        path=str(path),
    )


def _rest(robot: Any) -> dict[str, float]:
    return dict(zip(robot.upper_joint_names, np.asarray(robot.upper_rest_q, dtype=float), strict=True))


def _from_samples(path: Path, robot: Any, raw: Raw, mapping: Mapping, fmt: str) -> Motion:
    q, n = raw.q, len(raw.q)
    if n < 4:
        raise BadInput(f"{n} frames: a motion needs at least 4 (the interpolation is cubic)", path)
    check_frames(path, n)
    check_duration(path, (n - 1) / raw.fps, f"{n} frames at {raw.fps:g} fps")
    rest = _rest(robot)
    upper = tuple(robot.upper_joint_names)
    cols = [q[:, mapping.columns[j]] if j in mapping.columns else np.full(n, rest[j]) for j in upper]
    times = np.arange(n) / raw.fps
    interpolation = (
        f"cubic interpolating B-spline through the {n} samples at {raw.fps:g} fps (not-a-knot ends, C2); "
        "velocities and accelerations are its derivatives"
    )
    return Motion.from_samples(
        times,
        np.stack(cols, axis=1),
        upper,
        interpolation=interpolation,
        robot=robot.name,
        method=fmt,
        clip=path.stem,
        meta={"source_file": str(path), "format": fmt, "fps_source": raw.fps_source},
    )


def _select_spline(motion: Motion, robot: Any, mapping: Mapping) -> Motion:
    """The same spline, columns picked by name (a constant column for a held joint: B-spline
    coefficients all equal give that constant)."""
    index = {n: i for i, n in enumerate(motion.joint_names)}
    spline, rest = motion.spline, _rest(robot)
    upper = tuple(robot.upper_joint_names)
    coefs = np.asarray(spline.c)
    if coefs.ndim != 2:
        coefs = coefs.reshape(len(coefs), -1)
    names_in_file = motion.joint_names
    cols = [
        coefs[:, index[names_in_file[mapping.columns[j]]]] if j in mapping.columns else np.full(len(coefs), rest[j])
        for j in upper
    ]
    same = tuple(names_in_file) == upper
    new_spline = spline if same else BSpline(spline.t, np.stack(cols, axis=1), spline.k)
    return Motion(
        joint_names=upper,
        spline=new_spline,
        interpolation=motion.interpolation,
        frame_times=motion.frame_times,
        robot=robot.name,
        method=motion.method,
        clip=motion.clip,
        meta=motion.meta,
        extras=_whole_body_extras(motion, robot),
    )


def _whole_body_extras(motion: Motion, robot: Any) -> dict:
    """A whole-body plan's arrays (pelvis spline, legs: methods/alm_zmp.py) when its legs are this
    robot's, so that the check and the replay see the plan's pelvis and legs; else none."""
    legs = motion.extras.get("leg_joint_names")
    if legs is None or tuple(str(n) for n in legs) != tuple(robot.leg_joint_names):
        return {}
    return dict(motion.extras)


def match_external(folder: str | Path, clip_id: str | Path, robot: str | None = None) -> Path | None:
    """The motion file in `folder` for clip `clip_id` (a clip file name, path or stem): a file whose
    name is the clip's stem, or the clip's file name, plus one motion extension (.npz, .pkl,
    .pickle, .csv), e.g. `cmu_02_05_punch_strike.pkl` or `cmu_02_05_punch_strike.bvh.pkl`; case is
    ignored when nothing matches exactly. With `robot`, `folder/<robot>/` is searched first (one
    folder of outputs per robot). None when there is none; BadInput when several fit."""
    folder = Path(folder)
    if robot and (folder / robot).is_dir():
        found = match_external(folder / robot, clip_id)
        if found is not None:
            return found
    name = Path(str(clip_id)).name
    stem = name
    for suffix in clip_suffixes():
        if stem.lower().endswith(suffix):
            stem = stem[: -len(suffix)]
            break
    wanted = {stem, name}
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in motion_suffixes())
    for fold in (False, True):
        key = (lambda s: s.lower()) if fold else (lambda s: s)
        keys = {key(w) for w in wanted}
        hits = [p for p in files if key(p.name[: -len(p.suffix)]) in keys]
        if len(hits) > 1:
            raise BadInput(f"several motion files fit clip {stem!r}: {', '.join(p.name for p in hits)}", folder)
        if hits:
            return hits[0]
    return None
