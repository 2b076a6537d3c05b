"""A robot motion: a C2 joint trajectory any stage can sample at any rate, and its .npz file.

File format (CONTRACT.md): `robot, method, clip` (str), `times` [T], `joint_names` [J],
`q, qd, qdd, tau, reference_q` [T, J], `meta` (JSON str). mimicbench adds the exact spline
(`spline_knots`, `spline_coefs`, `spline_degree`) and `frame_times`, so a reload samples the
very same trajectory; a file without them is interpolated through its samples.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline

from bench.errors import BadInput

WHOLE_BODY_PREFIXES = ("leg_", "legs_", "pelvis_")  # keys of a whole-body plan's arrays (methods/alm_zmp.py)


class Samples(NamedTuple):
    q: np.ndarray  # [T, J]
    qd: np.ndarray
    qdd: np.ndarray


@dataclass(frozen=True, eq=False)
class Motion:
    """Joint trajectory q(t) as a vector-valued scipy BSpline of degree >= 3 (so q, qd, qdd are
    continuous), over [t_start, t_end]. Outside that interval the motion holds its end posture.

    `frame_times[n]` is when the motion plays reference frame n (the clip's own times when the
    method keeps the timing, the re-timed t_n otherwise): fidelity compares q(t_n) with q_c[n].
    """

    joint_names: tuple[str, ...]
    spline: BSpline
    interpolation: str  # what kind of curve this is, in words
    frame_times: np.ndarray  # [N]
    robot: str = ""
    method: str = ""
    clip: str = ""
    meta: dict[str, Any] = field(default_factory=dict)
    extras: dict[str, np.ndarray] = field(default_factory=dict)  # more arrays for the file (e.g. legs_q)

    @property
    def t_start(self) -> float:
        return float(self.spline.t[self.spline.k])

    @property
    def t_end(self) -> float:
        return float(self.spline.t[-self.spline.k - 1])

    @property
    def duration_s(self) -> float:
        return self.t_end - self.t_start

    def sample(self, times: np.ndarray) -> Samples:
        """q, qd, qdd at `times`; held constant (zero velocity) outside [t_start, t_end]."""
        times = np.asarray(times, dtype=float)
        inside = (times >= self.t_start) & (times <= self.t_end)
        t = np.clip(times, self.t_start, self.t_end)
        q = self.spline(t)
        qd = self.spline(t, nu=1)
        qdd = self.spline(t, nu=2)
        qd[~inside] = 0.0
        qdd[~inside] = 0.0
        return Samples(q, qd, qdd)

    @classmethod
    def from_samples(
        cls,
        times: np.ndarray,
        q: np.ndarray,
        joint_names: tuple[str, ...] | list[str],
        **kwargs: Any,
    ) -> Motion:
        """Cubic interpolating spline through the samples (not-a-knot ends): C2."""
        times = np.asarray(times, dtype=float)
        q = np.asarray(q, dtype=float)
        if len(times) < 4:
            raise BadInput(f"a motion needs at least 4 samples, got {len(times)}")
        if np.any(np.diff(times) <= 0):
            raise BadInput("motion times must increase strictly")
        spline = make_interp_spline(times, q, k=3)
        kwargs.setdefault("frame_times", times)
        kwargs.setdefault("interpolation", "cubic interpolating B-spline through the samples (not-a-knot, C2)")
        return cls(joint_names=tuple(joint_names), spline=spline, **kwargs)


def save_motion(
    path: str | Path,
    motion: Motion,
    tau: np.ndarray,
    reference_q: np.ndarray | None = None,
) -> Path:
    """Write the motion sampled at its `frame_times` (with `tau` [T, J] from RNEA at those
    samples), plus the exact spline. Written to a temporary name, then renamed: never half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    times = np.asarray(motion.frame_times, dtype=float)
    s = motion.sample(times)
    if reference_q is None:
        reference_q = np.full_like(s.q, np.nan)
    meta = dict(motion.meta)
    meta.setdefault("interpolation", motion.interpolation)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(
        tmp,
        robot=np.str_(motion.robot),
        method=np.str_(motion.method),
        clip=np.str_(motion.clip),
        times=times,
        frame_times=times,
        joint_names=np.array(motion.joint_names, dtype=np.str_),
        q=s.q,
        qd=s.qd,
        qdd=s.qdd,
        tau=np.asarray(tau, dtype=float),
        reference_q=np.asarray(reference_q, dtype=float),
        meta=np.str_(json.dumps(meta, default=_json_default)),
        spline_knots=motion.spline.t,
        spline_coefs=motion.spline.c,
        spline_degree=np.int64(motion.spline.k),
        **{k: np.asarray(v) for k, v in motion.extras.items()},
    )
    tmp.replace(path)
    return path


def load_motion(path: str | Path) -> tuple[Motion, dict[str, np.ndarray]]:
    """Read a motion .npz (ours, CONTRACT.md). Returns the motion and the raw arrays."""
    path = Path(path)
    from bench.limits import check_frames, check_npz

    check_npz(path)  # within MAX_NPZ_BYTES once decompressed
    try:
        with np.load(path, allow_pickle=False) as f:
            raw = {k: f[k] for k in f.files}
    except Exception as exc:  # noqa: BLE001 - any unreadable file is bad input
        raise BadInput(f"not a readable .npz motion file ({exc})", path) from None
    missing = [k for k in ("times", "joint_names", "q") if k not in raw]
    if missing:
        raise BadInput(f"motion file lacks {', '.join(missing)}", path)
    check_frames(path, len(np.asarray(raw["times"]).reshape(-1)), "samples")
    names = tuple(str(n) for n in np.asarray(raw["joint_names"]).reshape(-1))
    try:
        meta = json.loads(str(raw["meta"])) if "meta" in raw else {}
    except (ValueError, RecursionError):
        raise BadInput("meta is not JSON text", path) from None
    if not isinstance(meta, dict):
        raise BadInput("meta is not a JSON object", path)
    common = dict(
        robot=str(raw.get("robot", "")),
        method=str(raw.get("method", "")),
        clip=str(raw.get("clip", "")),
        meta=meta,
        extras={k: v for k, v in raw.items() if k.startswith(WHOLE_BODY_PREFIXES)},
    )
    q = np.asarray(raw["q"], dtype=float)
    if q.ndim != 2 or q.shape != (len(raw["times"]), len(names)):
        raise BadInput(f"q has shape {q.shape}, expected [{len(raw['times'])}, {len(names)}]", path)
    if not np.all(np.isfinite(q)):
        raise BadInput("q holds NaN or infinite values", path)
    if "spline_knots" in raw:
        spline = _stored_spline(raw, len(names), path)
        motion = Motion(
            joint_names=names,
            spline=spline,
            interpolation=meta.get("interpolation", "B-spline stored in the file"),
            frame_times=np.asarray(raw.get("frame_times", raw["times"]), dtype=float),
            **common,
        )
    else:
        motion = Motion.from_samples(raw["times"], q, names, **common)
    return motion, raw


def _stored_spline(raw: dict[str, np.ndarray], n_joints: int, path: Path) -> BSpline:
    """The file's exact spline, checked: degree 3 to 5, finite non-decreasing knots, finite
    coefficients [knots - degree - 1, joints]."""
    try:
        t = np.asarray(raw["spline_knots"], dtype=float)
        c = np.asarray(raw["spline_coefs"], dtype=float)
        k = int(np.asarray(raw["spline_degree"]).reshape(-1)[0])
    except (KeyError, TypeError, ValueError, IndexError):
        raise BadInput("spline_knots, spline_coefs and spline_degree must be numbers", path) from None
    ok = 3 <= k <= 5 and t.ndim == 1 and np.all(np.isfinite(t)) and np.all(np.diff(t) >= 0)
    ok = ok and c.shape == (len(t) - k - 1, n_joints) and np.all(np.isfinite(c)) and len(c) > k
    if not ok:
        raise BadInput(f"the stored spline is not usable (degree {k}, {t.shape} knots, {c.shape} coefficients)", path)
    return BSpline(t, c, k)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON-serialisable: {type(obj).__name__}")
