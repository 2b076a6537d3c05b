"""A run directory's report: `summary.md` with the comparison tables and PNG plots in `plots/`.

Plots (matplotlib, Agg): the torque-ratio distribution per method (one panel per robot), the ZMP
margin over time for one clip with every method on it, and the seed's Fig. 2 for the boxing-like
clip cmu_02_05 on talos (via bench.figures, when that clip was run). Each plot is optional: one
that cannot be drawn is listed in the summary with the reason, and the rest go on.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bench.compare import compare_table, format_table
from bench.results import write_atomic

FIG2_CLIP = "cmu_02_05"
FIG2_ROBOT = "talos"


def write_report(out_dir: Path, table: pd.DataFrame, meta: dict[str, Any] | None = None) -> Path:
    out_dir = Path(out_dir)
    meta = meta or {}
    plots_dir = out_dir / "plots"
    plots_dir.mkdir(parents=True, exist_ok=True)
    made: list[tuple[str, str]] = []  # (title, relative path)
    missing: list[str] = []
    for title, fn in (
        ("Torque ratio per method (plan check)", plot_torque_ratio),
        ("ZMP margin over time", plot_zmp_margin),
        ("Seed Fig. 2: right elbow of the boxing clip (cmu_02_05 on talos), alm", plot_fig2),
        ("Right elbow of the boxing clip, every method", plot_elbow_methods),
        ("Seed Fig. 3: replay snapshots", plot_snapshots),
    ):
        try:
            path = fn(out_dir, table, plots_dir)
        except Exception as exc:  # noqa: BLE001 - a plot must not cost the report
            missing.append(f"{title}: {type(exc).__name__}: {exc}")
            continue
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
        "planned trajectory; > 1 breaks a limit). ZMP margin: signed distance of the simulated ZMP to the "
        "support polygon edge, + inside, worst over the replay. Tracking RMSE: simulated vs planned joints. "
        "Fidelity: planned motion vs the human reference. Each cell: median / worst over the runs.",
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
    pick = _pick_clip(table)
    if pick is None:
        return "skip: no run saved replay time series"
    clip, robot = pick
    plt = _pyplot()
    part = table[(table["clip"].astype(str) == clip) & (table["robot"].astype(str) == robot)]
    fig, ax = plt.subplots(figsize=(8, 3.6))
    drawn = 0
    for _, r in part.iterrows():
        rel = r.get("series_path")
        if not isinstance(rel, str) or not rel or not (out_dir / rel).is_file():
            continue
        with np.load(out_dir / rel) as f:
            t, margin = f["times"], f["zmp_margin_m"]
        ax.plot(t, 1000 * margin, lw=1, label=str(r["method"]))
        drawn += 1
    if not drawn:
        plt.close(fig)
        return "skip: the time series files are missing"
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("replay time (s)")
    ax.set_ylabel("ZMP margin (mm, + inside)")
    ax.set_title(f"ZMP margin, {clip} on {robot}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = plots_dir / f"zmp_margin_{clip}_{robot}.png"
    _save(fig, path)
    plt.close(fig)
    return path


BOXING_HINTS = ("cmu_02_05", "punch", "jab", "box")


def _boxing_clip(table: pd.DataFrame, need: str = "motion_path") -> tuple[str, str] | None:
    """The clip x robot for Fig. 2: cmu_02_05 on talos, else another boxing-like clip, talos first."""
    clips = list(dict.fromkeys(str(c) for c in table["clip"]))
    robots = list(dict.fromkeys(str(r) for r in table["robot"]))
    robots = sorted(robots, key=lambda r: r != FIG2_ROBOT)
    for hint in BOXING_HINTS:
        for clip in clips:
            if hint in clip.lower():
                for robot in robots:
                    part = table[(table["clip"].astype(str) == clip) & (table["robot"].astype(str) == robot)]
                    if need in part.columns and part[need].notna().any():
                        return clip, robot
    return None


def _elbow(joint_names: list[str], robot: str) -> str | None:
    from bench.robots.landmarks import right_elbow

    return right_elbow(joint_names, robot)


def plot_elbow_methods(out_dir: Path, table: pd.DataFrame, plots_dir: Path) -> Path | str:
    """Fig. 2's joint for every method at once: the right elbow of the boxing clip, human
    reference vs each method's plan (re-timed where the method re-times), with the limits."""
    if "motion_path" not in table.columns:
        return "skip: no motion files"
    pick = _boxing_clip(table)
    if pick is None:
        return f"skip: no boxing-like clip ({FIG2_CLIP}, or a name with punch/jab/box) with a motion in this run"
    clip, robot = pick
    part = table[(table["clip"].astype(str) == clip) & (table["robot"].astype(str) == robot)]
    from bench.motion import load_motion

    plt = _pyplot()
    fig, (ax_q, ax_v) = plt.subplots(2, 1, figsize=(8, 5.6), sharex=True)
    drawn_ref = False
    joint = None
    for _, r in part.iterrows():
        rel = r.get("motion_path")
        if not isinstance(rel, str) or not (out_dir / rel).is_file():
            continue
        motion, raw = load_motion(out_dir / rel)
        names = list(motion.joint_names)
        joint = joint or _elbow(names, robot)
        if joint is None or joint not in names:
            continue
        j = names.index(joint)
        if not drawn_ref and "reference_q" in raw and np.isfinite(raw["reference_q"][:, j]).all():
            ref = raw["reference_q"][:, j]
            t_ref = np.linspace(0.0, float(r.get("clip_duration_s") or motion.duration_s), len(ref))
            ax_q.plot(t_ref, ref, color="k", lw=1.2, ls=":", label="human reference (clip timing)")
            ax_v.plot(t_ref, np.gradient(ref, t_ref), color="k", lw=1.0, ls=":")
            drawn_ref = True
        t = np.linspace(motion.t_start, motion.t_end, 3000)
        s = motion.sample(t)
        ax_q.plot(t - motion.t_start, s.q[:, j], lw=1.1, label=str(r["method"]))
        ax_v.plot(t - motion.t_start, s.qd[:, j], lw=1.0)
    if joint is None:
        plt.close(fig)
        return "skip: no right-elbow joint in the motion files"
    try:
        from bench.robots import load_robot

        rb = load_robot(robot)
        k = list(rb.upper_joint_names).index(joint)
        for ax, lo, hi in (
            (ax_q, rb.limits.q_min[k], rb.limits.q_max[k]),
            (ax_v, -rb.limits.qd_max[k], rb.limits.qd_max[k]),
        ):
            for v in (lo, hi):
                ax.axhline(float(v), color="tab:red", lw=0.8, ls="--")
    except Exception:  # noqa: BLE001 - limits are a bonus on this plot
        pass
    ax_q.set_ylabel(f"{joint} (rad)")
    ax_v.set_ylabel("velocity (rad/s)")
    ax_v.set_xlabel("time (s)")
    ax_q.set_title(f"Right elbow, {clip} on {robot} (dashed red: limits)")
    ax_q.legend(fontsize=8, loc="best")
    for ax in (ax_q, ax_v):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = plots_dir / f"elbow_{clip}_{robot}.png"
    _save(fig, path)
    plt.close(fig)
    return path


def plot_fig2(out_dir: Path, table: pd.DataFrame, plots_dir: Path) -> Path | str:
    """The seed's Fig. 2 (bench.figures.fig2) for the alm run of the boxing clip: q_c on the
    clip's time, re-timed, and the optimised q, with the limits."""
    from bench import figures

    alm = table[table["method"].astype(str) == "alm"] if "motion_path" in table.columns else table.iloc[0:0]
    pick = _boxing_clip(alm) if len(alm) else None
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
    path = plots_dir / f"fig2_{clip}_{robot}.png"
    return Path(figures.fig2(problem, motion, path))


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
