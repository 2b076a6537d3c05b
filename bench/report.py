"""A run directory's report: `summary.md` with the comparison tables and PNG plots in `plots/`.

Plots (matplotlib, Agg): the torque-ratio distribution per method (one panel per robot), the ZMP
margin over time for one clip with every method on it, and the seed's Fig. 2 for the boxing-like
clip cmu_02_05 on talos (via bench.figures, when that clip was run). Each plot is optional: one
that cannot be drawn is listed in the summary with the reason, and the rest go on.
"""

from __future__ import annotations

import functools
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bench.compare import compare_table, format_table
from bench.metrics import NO_SUPPORT_MARGIN_M
from bench.results import write_atomic

FIG2_CLIP = "cmu_02_05"
FIG2_ROBOT = "talos"
REPORT_KEYS = ("fig2_clip", "fig2_robot", "fig2_joint")


def report_settings(meta: dict[str, Any]) -> dict[str, str]:
    """The suite's `[report]` table (fig2_clip, fig2_robot, fig2_joint), as strings."""
    raw = ((meta or {}).get("suite") or {}).get("report") or {}
    return {k: str(raw[k]) for k in REPORT_KEYS if isinstance(raw, dict) and raw.get(k)}


def write_report(out_dir: Path, table: pd.DataFrame, meta: dict[str, Any] | None = None) -> Path:
    out_dir = Path(out_dir)
    meta = meta or {}
    plots_dir = out_dir / "plots"
    plots_dir.mkdir(parents=True, exist_ok=True)
    made: list[tuple[str, str]] = []  # (title, relative path)
    missing: list[str] = []
    settings = report_settings(meta)
    for title, fn in (
        ("Torque ratio per method (plan check)", plot_torque_ratio),
        ("ZMP margin over time", plot_zmp_margin),
        ("Seed Fig. 2", functools.partial(plot_fig2, settings=settings)),
        ("Fig. 2's joint, every method", functools.partial(plot_elbow_methods, settings=settings)),
        ("Seed Fig. 3: replay snapshots", plot_snapshots),
    ):
        try:
            path = fn(out_dir, table, plots_dir)
        except Exception as exc:  # noqa: BLE001 - a plot must not cost the report
            missing.append(f"{title}: {type(exc).__name__}: {exc}")
            continue
        if isinstance(path, tuple):  # (path, caption from the data)
            path, title = path
        if isinstance(path, str) and path.startswith("skip:"):
            missing.append(f"{title}: {path[5:].strip()}")
        elif path:
            made.append((title, Path(path).relative_to(out_dir).as_posix()))
    text = summary_markdown(table, meta, made, missing)
    write_atomic(out_dir / "summary.md", text.encode())
    return out_dir / "summary.md"


def summary_markdown(
    table: pd.DataFrame, meta: dict[str, Any], plots: list[tuple[str, str]], missing: list[str]
) -> str:
    suite = meta.get("suite", {}) or {}
    machine = meta.get("machine", {}) or {}
    git = meta.get("git", {}) or {}
    lines = [f"# mimicbench results: suite `{suite.get('name', '?')}`", ""]
    lines.append(f"- generated: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    if machine:
        lines.append(
            f"- machine: {machine.get('cpu', '?')}, {machine.get('cores', '?')} cores, "
            f"{machine.get('memory_gb', '?')} GB, {machine.get('system', '')}, Python {machine.get('python', '')}"
        )
    if meta.get("code_version"):
        dirty = " (uncommitted changes)" if git.get("dirty") else ""
        lines.append(f"- code: {meta['code_version']}, git {git.get('commit') or 'unknown'}{dirty}")
    lock = meta.get("lock") or {}
    if lock.get("differences"):
        lines.append("- versions differ from the tested lock (constraints.txt): " + ", ".join(lock["differences"]))
    elif lock.get("matches_lock"):
        lines.append("- versions: the tested lock (constraints.txt)")
    if meta.get("backend"):
        lines.append(
            f"- backend: {meta['backend']}, {meta.get('workers')} workers; "
            f"this invocation: {meta.get('runs', len(table))} runs, {meta.get('already_done', 0)} already done, "
            f"{meta.get('elapsed_s', '?')} s"
        )
    counts = table["status"].value_counts().to_dict() if len(table) else {}
    lines.append(
        f"- {len(table)} runs: "
        + ", ".join(f"{counts.get(s, 0)} {s}" for s in ("ok", "not_converged", "infeasible", "failed"))
    )
    lines += [
        "",
        "Ratios are max |value| / limit over joints and time (plan check: 1 kHz pinocchio RNEA of the "
        "planned trajectory; > 1 breaks a limit; *within limits* is the share of plans inside them at the "
        "stated tolerance, beside the solver's status). Imitation: the field's metrics (SMPLSim mpjpe_g/l/pa, "
        "vel_dist, accel_dist; normalised jerk) of the plan against the scaled human keypoints. Replay: "
        "scored up to a fall; ZMP margins over the samples with support only (the share without is its own "
        "column). Each table has its legend under it. Each cell: median / worst over the runs.",
        "",
        "## By method",
        "",
        format_table(compare_table(table, "method"), "method", "md"),
        "",
    ]
    robots = list(dict.fromkeys(str(r) for r in table["robot"])) if len(table) else []
    if len(robots) > 1:
        for robot in robots:
            part = table[table["robot"].astype(str) == robot]
            lines += [f"## By method, {robot}", "", format_table(compare_table(part, "method"), "method", "md"), ""]
    lines += ["## By robot", "", format_table(compare_table(table, "robot"), "robot", "md"), ""]
    lines += ["## By clip", "", format_table(compare_table(table, "clip"), "clip", "md"), ""]
    if plots:
        lines += ["## Plots", ""]
        for title, rel in plots:
            lines += [f"### {title}", "", f"![{title}]({rel})", ""]
    if missing:
        lines += ["Plots not drawn:", ""] + [f"- {m}" for m in missing] + [""]
    bad = table[table["status"].astype(str) != "ok"] if len(table) else table
    if len(bad):
        lines += ["## Runs not ok", "", "| clip | robot | method | status | error |", "|---|---|---|---|---|"]
        for _, r in bad.iterrows():
            error = str(r.get("error", "") or "").replace("|", "\\|")
            lines.append(f"| {r['clip']} | {r['robot']} | {r['method']} | {r['status']} | {error} |")
        lines.append("")
    lines += [
        "Files: `runs.parquet` / `runs.csv` (one row per run), `motions/` (motion .npz), `rrd/` "
        "(rerun logs: `mimicbench view DIR`), `meta.json`.",
        "",
    ]
    return "\n".join(lines)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _numeric(series: pd.Series) -> np.ndarray:
    return pd.to_numeric(series, errors="coerce").to_numpy(dtype=float)


def plot_torque_ratio(out_dir: Path, table: pd.DataFrame, plots_dir: Path) -> Path | str:
    if "plan_max_torque_ratio" not in table.columns or table["plan_max_torque_ratio"].notna().sum() == 0:
        return "skip: no run has a plan torque ratio"
    plt = _pyplot()
    robots = list(dict.fromkeys(str(r) for r in table["robot"]))
    methods = list(dict.fromkeys(str(m) for m in table["method"]))
    fig, axes = plt.subplots(1, len(robots), figsize=(4.5 * len(robots), 3.6), squeeze=False, sharey=True)
    rng = np.random.default_rng(0)
    for ax, robot in zip(axes[0], robots, strict=True):
        part = table[table["robot"].astype(str) == robot]
        data = [_numeric(part[part["method"].astype(str) == m]["plan_max_torque_ratio"]) for m in methods]
        data = [d[np.isfinite(d)] for d in data]
        positions = np.arange(1, len(methods) + 1)
        nonempty = [i for i, d in enumerate(data) if len(d)]
        if nonempty:
            ax.boxplot([data[i] for i in nonempty], positions=positions[nonempty], widths=0.5, showfliers=False)
        for i, d in enumerate(data):
            ax.scatter(positions[i] + rng.uniform(-0.12, 0.12, len(d)), d, s=12, alpha=0.7, zorder=3)
        ax.axhline(1.0, color="tab:red", lw=1, ls="--", label="torque limit")
        ax.set_xticks(positions, methods, rotation=20)
        ax.set_title(robot)
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    axes[0][0].set_ylabel("max |tau| / tau_max (plan check)")
    axes[0][0].legend(loc="best", fontsize=8)
    fig.tight_layout()
    path = plots_dir / "torque_ratio_by_method.png"
    _save(fig, path)
    plt.close(fig)
    return path


def _pick_clip(table: pd.DataFrame) -> tuple[str, str] | None:
    """The clip x robot for the ZMP plot: cmu_02_05 on talos if run, else the one with most series."""
    if "series_path" not in table.columns:
        return None
    have = table[table["series_path"].notna() & (table["series_path"].astype(str) != "")]
    if not len(have):
        return None
    boxing = _boxing_clip(have, need="series_path")
    if boxing is not None:
        return boxing
    counts = have.groupby(["clip", "robot"]).size().sort_values(ascending=False, kind="stable")
    clip, robot = counts.index[0]
    return str(clip), str(robot)


def plot_zmp_margin(out_dir: Path, table: pd.DataFrame, plots_dir: Path) -> Path | str:
    """The measured ZMP margin of every method on one clip, from the start of the motion (the
    settling is negative time) to the end or the fall (a cross: the samples after it are not
    scored); samples without support are gaps, marked under the curves."""
    pick = _pick_clip(table)
    if pick is None:
        return "skip: no run saved replay time series"
    clip, robot = pick
    plt = _pyplot()
    part = table[(table["clip"].astype(str) == clip) & (table["robot"].astype(str) == robot)]
    fig, ax = plt.subplots(figsize=(8, 3.8))
    drawn, marks = 0, []
    for _, r in part.iterrows():
        rel = r.get("series_path")
        if not isinstance(rel, str) or not rel or not (out_dir / rel).is_file():
            continue
        with np.load(out_dir / rel) as f:
            t, margin = f["times"], np.asarray(f["zmp_margin_m"], dtype=float)
            settle = float(f["settle_s"]) if "settle_s" in f.files else 0.0
        t = t - settle
        margin = np.where(margin == NO_SUPPORT_MARGIN_M, np.nan, margin)  # older series: the sentinel
        fall = r.get("sim_fall_time_s")
        scored = t <= fall if _finite(fall) else np.ones(len(t), bool)  # scored up to the fall, as the tables
        (line,) = ax.plot(t[scored], 1000 * margin[scored], lw=1, label=str(r["method"]))
        gaps = scored & (t >= 0.0) & ~np.isfinite(margin)
        marks.append((t[gaps], line.get_color()))
        if _finite(fall):
            ax.plot([fall], [_at(t, 1000 * margin, fall)], "x", color=line.get_color(), ms=9, mew=2)
        drawn += 1
    if not drawn:
        plt.close(fig)
        return "skip: the time series files are missing"
    lo = ax.get_ylim()[0]
    for k, (tg, color) in enumerate(marks):
        if len(tg):
            ax.plot(tg, np.full(len(tg), lo - 3 * (k + 1)), "|", color=color, ms=6)
    if any(len(tg) for tg, _ in marks):
        ax.plot([], [], "|", color="k", label="no support (no ZMP)")
    ax.plot([], [], "x", color="k", label="fell")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.axvline(0.0, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("time from the start of the motion (s; < 0: settling)")
    ax.set_ylabel("ZMP margin (mm, + inside)")
    ax.set_title(f"Measured ZMP margin, {clip} on {robot} (gaps: no foot pushing on the floor)", fontsize=10)
    ax.legend(fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = plots_dir / f"zmp_margin_{clip}_{robot}.png"
    _save(fig, path)
    plt.close(fig)
    return path


def _finite(value: Any) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def _at(t: np.ndarray, y: np.ndarray, when: float) -> float:
    """y at the last finite sample at or before `when` (where a fall mark sits on its curve)."""
    ok = np.isfinite(y) & (t <= when)
    return float(y[ok][-1]) if ok.any() else 0.0


BOXING_HINTS = ("cmu_02_05", "punch", "jab", "box")


def _boxing_clip(
    table: pd.DataFrame, need: str = "motion_path", settings: dict[str, str] | None = None
) -> tuple[str, str] | None:
    """The clip x robot for Fig. 2: the suite's `[report] fig2_clip` / `fig2_robot` when given,
    else cmu_02_05 on talos, else another boxing-like clip, talos first."""
    settings = settings or {}
    clips = list(dict.fromkeys(str(c) for c in table["clip"]))
    robots = list(dict.fromkeys(str(r) for r in table["robot"]))
    first = settings.get("fig2_robot", FIG2_ROBOT)
    robots = sorted(robots, key=lambda r: r != first)
    hints = ((settings["fig2_clip"],) if settings.get("fig2_clip") else ()) + BOXING_HINTS
    for hint in hints:
        for clip in clips:
            if hint in clip.lower():
                for robot in robots:
                    part = table[(table["clip"].astype(str) == clip) & (table["robot"].astype(str) == robot)]
                    if need in part.columns and part[need].notna().any():
                        return clip, robot
    return None


def plot_elbow_methods(
    out_dir: Path, table: pd.DataFrame, plots_dir: Path, settings: dict[str, str] | None = None
) -> tuple[Path, str] | str:
    """Fig. 2's joint for every method at once (bench.figures.choose_joint: by the motion range of
    the human reference, or the suite's `fig2_joint`): human reference vs each method's plan
    (re-timed where the method re-times), with the limits; the caption from the data."""
    from bench import figures
    from bench.motion import load_motion

    settings = settings or {}
    if "motion_path" not in table.columns:
        return "skip: no motion files"
    pick = _boxing_clip(table, settings=settings)
    if pick is None:
        return f"skip: no boxing-like clip ({FIG2_CLIP}, or a name with punch/jab/box) with a motion in this run"
    clip, robot = pick
    part = table[(table["clip"].astype(str) == clip) & (table["robot"].astype(str) == robot)]
    loaded = []
    for _, r in part.iterrows():
        rel = r.get("motion_path")
        if isinstance(rel, str) and (out_dir / rel).is_file():
            loaded.append((r, *load_motion(out_dir / rel)))
    with_ref = [(r, m, raw) for r, m, raw in loaded if "reference_q" in raw and np.isfinite(raw["reference_q"]).all()]
    if not with_ref:
        return "skip: no motion file with its human reference"
    r0, m0, raw0 = with_ref[0]
    choice = figures.choose_joint(m0.joint_names, raw0["reference_q"], robot, settings.get("fig2_joint"))
    joint, j = choice.joint, list(m0.joint_names).index(choice.joint)
    plt = _pyplot()
    fig, (ax_q, ax_v) = plt.subplots(2, 1, figsize=(8, 5.6), sharex=True)
    ref = raw0["reference_q"][:, j]
    t_ref = np.linspace(0.0, float(r0.get("clip_duration_s") or m0.duration_s), len(ref))
    ax_q.plot(t_ref, ref, color="k", lw=1.2, ls=":", label="human reference (clip timing)")
    ax_v.plot(t_ref, np.gradient(ref, t_ref), color="k", lw=1.0, ls=":")
    for r, motion, _ in loaded:
        if joint not in motion.joint_names:
            continue
        k = list(motion.joint_names).index(joint)
        t = np.linspace(motion.t_start, motion.t_end, 3000)
        sm = motion.sample(t)
        ax_q.plot(t - motion.t_start, sm.q[:, k], lw=1.1, label=str(r["method"]))
        ax_v.plot(t - motion.t_start, sm.qd[:, k], lw=1.0)
    _draw_limits(robot, joint, ax_q, ax_v)
    ax_q.set_ylabel(f"{joint} (rad)")
    ax_v.set_ylabel("velocity (rad/s)")
    ax_v.set_xlabel("time (s)")
    title = f"{joint} ({choice.why}; range {choice.range_rad:.2f} rad), {clip} on {robot}, every method"
    ax_q.set_title(f"{joint} ({choice.why}; range {choice.range_rad:.2f} rad)\n{clip} on {robot} (dashed red: limits)")
    ax_q.legend(fontsize=8, loc="best")
    for ax in (ax_q, ax_v):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = plots_dir / f"elbow_{clip}_{robot}.png"
    _save(fig, path)
    plt.close(fig)
    return path, title


def _draw_limits(robot: str, joint: str, ax_q: Any, ax_v: Any) -> None:
    try:
        from bench.robots import load_robot

        rb = load_robot(robot)
        k = list(rb.upper_joint_names).index(joint)
    except Exception:  # noqa: BLE001 - limits are a bonus on this plot
        return
    for ax, lo, hi in (
        (ax_q, rb.limits.q_min[k], rb.limits.q_max[k]),
        (ax_v, -rb.limits.qd_max[k], rb.limits.qd_max[k]),
    ):
        for v in (lo, hi):
            ax.axhline(float(v), color="tab:red", lw=0.8, ls="--")


def plot_fig2(
    out_dir: Path, table: pd.DataFrame, plots_dir: Path, settings: dict[str, str] | None = None
) -> tuple[Path, str] | str:
    """The seed's Fig. 2 (bench.figures.fig2) for the alm run of the boxing clip (or the suite's
    `[report] fig2_clip`): q_c on the clip's time, re-timed, and the optimised q, with the limits,
    for the joint chosen by motion range (or `fig2_joint`); captioned from the data."""
    from bench import figures

    settings = settings or {}
    alm = table[table["method"].astype(str) == "alm"] if "motion_path" in table.columns else table.iloc[0:0]
    pick = _boxing_clip(alm, settings=settings) if len(alm) else None
    if pick is None:
        return f"skip: no alm run of a boxing-like clip ({FIG2_CLIP}) with a motion"
    clip, robot = pick
    row = alm[(alm["clip"].astype(str) == clip) & (alm["robot"].astype(str) == robot)].iloc[0]
    from bench.clips import load_clip
    from bench.motion import load_motion
    from bench.reference import build_problem
    from bench.robots import load_robot

    motion, _ = load_motion(out_dir / str(row["motion_path"]))
    problem = build_problem(load_clip(Path(str(row["clip_path"]))), load_robot(robot))
    choice = figures.choose_joint(problem.joint_names, problem.q_ref, problem.robot, settings.get("fig2_joint"))
    path = plots_dir / f"fig2_{clip}_{robot}.png"
    figures.fig2(problem, motion, path, joint=settings.get("fig2_joint"))  # chooses as above
    return path, figures.caption(problem, motion, choice)


def plot_snapshots(out_dir: Path, table: pd.DataFrame, plots_dir: Path) -> Path | str:
    """MuJoCo offscreen renders in a child process (a missing or broken GL costs only this plot)."""
    import os
    import subprocess
    import sys

    pick = _pick_clip(table)
    if pick is None:
        return "skip: no run saved replay states"
    clip, robot = pick
    part = table[(table["clip"].astype(str) == clip) & (table["robot"].astype(str) == robot)]
    if not any(_has_snapshots(out_dir, rel) for rel in part["series_path"]):
        return f"skip: the runs of {clip} on {robot} saved no snapshot states"
    path = plots_dir / f"snapshots_{clip}_{robot}.png"
    backends = [os.environ["MUJOCO_GL"]] if os.environ.get("MUJOCO_GL") else ["egl", "osmesa"]
    reasons = []
    for gl in backends:
        cmd = [sys.executable, "-m", "bench.snapshots", str(out_dir), clip, robot, str(path)]
        try:
            res = subprocess.run(cmd, env={**os.environ, "MUJOCO_GL": gl}, capture_output=True, text=True, timeout=300)
        except subprocess.TimeoutExpired:
            reasons.append(f"MUJOCO_GL={gl}: timed out")
            continue
        if res.returncode == 0:
            return path
        last = (res.stderr.strip().splitlines() or ["unknown error"])[-1]
        reasons.append(f"MUJOCO_GL={gl}: {last[:160]}")
    return "skip: not rendered (" + "; ".join(reasons) + ")"


def _has_snapshots(out_dir: Path, rel: Any) -> bool:
    if not isinstance(rel, str) or not rel or not (out_dir / rel).is_file():
        return False
    with np.load(out_dir / rel) as f:
        return "snap_qpos" in f.files


def _save(fig, path: Path) -> None:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    write_atomic(path, buf.getvalue())
