"""Cost of each stage against clip length: windows of 2, 4, 8, 16, 32 (and 64 where a clip is that
long) seconds cut from the start of long corpus clips, each stage timed alone on one core (CPU
time, the least of `--repeats` runs), then a fit per stage of time = a + b * L (slope b: CPU
seconds per motion second) and the exponents below.

    python benchmarks/scaling.py --clips ../shared/corpus/cmu_subjects_01-09/01_06.bvh \\
        --robots talos,g1 --methods kinematic,alm,sequential [--repeats 2] [--json out.json]

Stages: reference (bench.reference.build_problem, once per window: every method solves the same
problem), solve (the method), plan_check (the independent 1 kHz check), replay (MuJoCo, `held`
legs, no log) and log (bench.rrlog.write_replay of that replay's series: the rerun recording
alone). The corpus' longest trial is 42.8 s, so the 64 s window is skipped when no clip is that
long (said in the output). The second half of the longest window is run too (`print_additivity`).

Two exponents per stage. `loglog` is the slope of log time against log L: short windows are
dominated by fixed costs (the replay's 2 s of settling and holding, model set-up), which pull it
below 1 even for a linear stage. `marginal` is k of time = a + b * L^k (least squares, a >= 0):
the growth of the cost beyond its fixed part, the figure the goal (k <= 1.1) is about. Reference and
solve are fitted against the window's length (the clip's seconds); plan check, replay and log
against the motion's duration (alm and sequential re-time the clip slower: the plan is longer).

Two designs of the windows (`--design`):
- `prefix` (the default): [0, L] of each clip. A window's length comes with its content: a clip
  whose later seconds are harder (more motion near a singular posture, a stretch that sets alm's
  iteration count) bends the fit upwards although no stage is superlinear.
- `constant`: a piece of the clip (`--piece A:B` s, default 8:9) played forward then backward,
  repeated up to L (`constant_content`). Every period of 2 (B - A) s has the same frames and the
  joins are continuous (the palindrome turns where the motion reverses), so each second costs the
  same and what is left in the fitted exponent is the stage's own growth with length. The
  windows should be whole periods (2, 4, ... s for a 1 s piece); whole / halves is then
  cost[0, W] / (2 cost[0, W/2]), no second run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

WINDOWS_S = (2.0, 4.0, 8.0, 16.0, 32.0, 64.0)
STAGES = ("reference", "solve", "plan_check", "replay", "log")
CLIP_STAGES = ("reference", "solve")  # fitted against the clip's length, the rest against the motion's


def timed(fn, *args, **kwargs):
    t0 = time.process_time()
    out = fn(*args, **kwargs)
    return out, time.process_time() - t0


def best_of(repeats: int, fn, *args, **kwargs):
    """fn's result and its least CPU time over `repeats` calls (the least disturbed by other load)."""
    out, best = None, np.inf
    for _ in range(max(1, repeats)):
        out, t = timed(fn, *args, **kwargs)
        best = min(best, t)
    return out, best


def constant_content(human, start_s: float, end_s: float, total_s: float):
    """The frames of human between start_s and end_s played forward then backward, again and again,
    for total_s seconds (times from 0 at the clip's frame interval)."""
    import dataclasses

    piece = np.flatnonzero((human.times >= start_s - 1e-9) & (human.times <= end_s + 1e-9))
    if len(piece) < 2:
        raise SystemExit(f"{human.name}: no frames between {start_s:g} and {end_s:g} s")
    period = np.r_[piece, piece[-2:0:-1]]  # forward, then back without repeating the turn frames
    dt = float(np.median(np.diff(human.times)))
    n = int(round(total_s / dt)) + 1
    idx = np.resize(period, n)
    return dataclasses.replace(
        human,
        name=f"{human.name}~{start_s:g}-{end_s:g}",
        times=np.arange(n) * dt,
        local_rotations=human.local_rotations[idx],
        global_rotations=human.global_rotations[idx],
        positions=human.positions[idx],
        end_sites={k: v[idx] for k, v in human.end_sites.items()},
    )


def one_window(human, robot, problem, method_name: str, rrd_dir: Path, repeats: int) -> dict[str, float]:
    """The stages after the reference for one method on one window (each the best of `repeats`).
    The log is the rerun recording of the replay's series alone (bench.rrlog.write_replay, as the
    replay calls it), timed apart from the replay."""
    import methods
    from bench import rrlog
    from bench.plancheck import check_plan
    from bench.replay import replay, replay_model

    method = methods.get(method_name)
    result, t_solve = best_of(repeats, method.retarget, problem, methods.make_config(method, []))
    if result.motion is None:
        return {"status": result.status}
    _, t_check = best_of(repeats, check_plan, problem.model, problem.limits, result.motion)
    rep, t_replay = best_of(repeats, replay, robot, result.motion, human=None, rrd_path=None)
    rrd = rrd_dir / f"{human.name}_{robot.name}_{method_name}.rrd"
    rm = replay_model(robot)
    _, t_log = best_of(repeats, rrlog.write_replay, rrd, robot, rm, rep.series, human=human, motion=result.motion)
    return {
        "status": result.status,
        "motion_s": float(result.motion.duration_s),
        "solve": t_solve,
        "plan_check": t_check,
        "replay": t_replay,
        "log": t_log,
    }


def fit(lengths: np.ndarray, times: np.ndarray) -> dict[str, float]:
    """Slope of time = a + b L (s per motion-s), the log-log exponent and the marginal exponent k
    of time = a + b L^k (a >= 0, b >= 0; see the module docstring)."""
    from scipy.optimize import curve_fit

    b, a = np.polyfit(lengths, times, 1)
    ok = times > 0
    k = np.polyfit(np.log(lengths[ok]), np.log(times[ok]), 1)[0] if ok.sum() >= 2 else float("nan")
    km = float("nan")
    if len(np.unique(lengths)) >= 3 and times.max() > 0:
        scale = float(times.max())  # fit in units of the largest time: well-conditioned

        def model(L, a0, b0, k0):
            return a0 + b0 * (L / lengths.max()) ** k0

        try:
            p, _ = curve_fit(
                model, lengths, times / scale, p0=(0.1, 0.9, 1.0), bounds=([0, 0, 0.2], [np.inf, np.inf, 3.0])
            )
            km = float(p[2])
        except (RuntimeError, ValueError):  # no convergence: reported as nan, never a guess
            pass
    return {"intercept_s": float(a), "slope_s_per_s": float(b), "exponent": float(k), "marginal_exponent": km}


def second_halves(humans, robot, robot_name, method_names, longest_w, tmp: Path, repeats: int) -> list[dict]:
    """The window [W/2, W] of each clip as long as the longest window W (for `print_additivity`)."""
    from bench.reference import build_problem

    out = []
    for human in humans:
        if human.duration_s + 1e-6 < longest_w:
            continue
        cut = human.window(longest_w / 2, longest_w)
        problem, t_ref = best_of(repeats, build_problem, cut, robot)
        for method_name in method_names:
            r = one_window(cut, robot, problem, method_name, tmp, repeats)
            r.update(reference=t_ref, robot=robot_name, method=method_name, clip=human.name, window_s=longest_w / 2)
            r["half"] = True
            out.append(r)
            print(json.dumps(r), flush=True)
    return out


def print_additivity(rows: list[dict], w: float, constant: bool = False) -> None:
    """Content-free linearity: the window [0, W] against its halves [0, W/2] and [W/2, W] of the
    same clip. Prefix windows of one clip mix length with content (its later seconds may be
    harder), which moves a fitted exponent; the halves hold the same seconds as the whole. A
    stage linear in length with a fixed cost gives ratio < 1; cost ~ L^k alone gives 2^(k-1)
    (k = 1.1: 1.07). `constant`: the windows have constant content, so [W/2, W] is [0, W/2] again."""
    second = f"[0, {w / 2:g}] s again" if constant else f"[{w / 2:g}, {w:g}] s"
    print(f"\n| robot | method | stage | [0, {w / 2:g}] s | {second} | [0, {w:g}] s | whole / halves |")
    print("|---|---|---|---:|---:|---:|---:|")
    for whole in (r for r in rows if r["window_s"] == w and not r["half"] and "solve" in r):
        same = [
            r for r in rows if (r["robot"], r["method"], r["clip"]) == (whole["robot"], whole["method"], whole["clip"])
        ]
        first = next((r for r in same if r["window_s"] == w / 2 and not r["half"] and "solve" in r), None)
        second = first if constant else next((r for r in same if r["half"] and "solve" in r), None)
        if first is None or second is None:
            continue
        for stage in STAGES:
            a, b, c = first[stage], second[stage], whole[stage]
            print(
                f"| {whole['robot']} | {whole['method']} | {stage} | {a:.3f} | {b:.3f} | {c:.3f} | "
                f"{c / max(a + b, 1e-12):.2f} |"
            )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", nargs="+", type=Path)
    ap.add_argument("--robots", default="talos,g1")
    ap.add_argument("--methods", default="kinematic,alm,sequential")
    ap.add_argument("--windows", default=",".join(f"{w:g}" for w in WINDOWS_S))
    ap.add_argument("--repeats", type=int, default=2, help="each stage's least CPU time of this many runs")
    ap.add_argument("--design", choices=("prefix", "constant"), default="prefix", help="see the module docstring")
    ap.add_argument("--piece", default="8:9", help="constant design: the piece of each clip repeated (A:B s)")
    ap.add_argument("--json", type=Path, help="write the rows and fits here")
    ap.add_argument("--from-json", type=Path, help="print the tables of an earlier run's --json (no measuring)")
    args = ap.parse_args()
    if args.from_json:
        saved = json.loads(args.from_json.read_text())
        rows = saved["rows"]
        constant = any(r.get("design") == "constant" for r in rows)
    elif not args.clips:
        ap.error("--clips is required (or --from-json)")
    else:
        rows, constant = measure(args)
    robots = list(dict.fromkeys(r["robot"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    fits = report(rows, robots, methods, constant)
    if args.json and not args.from_json:
        args.json.write_text(json.dumps({"rows": rows, "fits": fits}, indent=1))
    return 0


def measure(args) -> tuple[list[dict], bool]:
    """Every window x robot x method of the run (see the module docstring); (rows, constant design)."""
    from bench.clips import load_clip
    from bench.reference import build_problem
    from bench.robots import load_robot

    windows = [float(w) for w in args.windows.split(",")]
    humans = [load_clip(p) for p in args.clips]
    longest = max(h.duration_s for h in humans)
    skipped = [] if args.design == "constant" else [w for w in windows if w > longest + 1e-6]
    if skipped:
        print(f"# windows {skipped} s skipped: the longest clip given is {longest:.1f} s")
    windows = [w for w in windows if w not in skipped]
    constant = args.design == "constant"
    a, b = (float(x) for x in args.piece.split(":"))
    if constant:
        humans = [h for h in humans if h.duration_s + 1e-6 >= b]
        print(f"# constant content: seconds {a:g}-{b:g} of each clip, forward then backward, up to each window")
    rows = []
    method_names = args.methods.split(",")
    with tempfile.TemporaryDirectory() as tmp:
        for robot_name in args.robots.split(","):
            robot = load_robot(robot_name)
            # warm-up, discarded: model compiles, caches and first imports are not per-second costs
            warm = humans[0].window(0.0, min(windows))
            for method_name in method_names:
                one_window(warm, robot, build_problem(warm, robot), method_name, Path(tmp), 1)
            for w in windows:
                for human in humans:
                    if human.duration_s + 1e-6 < w and not constant:
                        continue
                    cut = constant_content(human, a, b, w) if constant else human.window(0.0, w)
                    problem, t_ref = best_of(args.repeats, build_problem, cut, robot)  # one per window: every method's
                    for method_name in method_names:
                        r = one_window(cut, robot, problem, method_name, Path(tmp), args.repeats)
                        r.update(reference=t_ref, robot=robot_name, method=method_name, clip=human.name, window_s=w)
                        r["half"], r["design"] = False, args.design
                        rows.append(r)
                        print(json.dumps(r), flush=True)
            if not constant:
                rows += second_halves(humans, robot, robot_name, method_names, max(windows), Path(tmp), args.repeats)
    return rows, constant


def report(rows: list[dict], robots: list[str], methods: list[str], constant: bool) -> dict:
    """Print the fits, the cost per second of each window and whole / halves; the fits."""
    fits = {}
    print(
        "\n| robot | method | stage | CPU-s per s | fixed s | exponent (log-log) | exponent (marginal) |"
        "\n|---|---|---|---:|---:|---:|---:|"
    )
    for robot_name in robots:
        for method_name in methods:
            part = [
                r
                for r in rows
                if r["robot"] == robot_name and r["method"] == method_name and "solve" in r and not r["half"]
            ]
            if len(part) < 2:
                continue
            clip_s = np.array([r["window_s"] for r in part])
            motion_s = np.array([r["motion_s"] for r in part])
            for stage in STAGES:
                lengths = clip_s if stage in CLIP_STAGES else motion_s
                f = fit(lengths, np.array([r[stage] for r in part]))
                fits[f"{robot_name}/{method_name}/{stage}"] = f
                print(
                    f"| {robot_name} | {method_name} | {stage} | {f['slope_s_per_s']:.3f} | {f['intercept_s']:.3f} "
                    f"| {f['exponent']:.2f} | {f['marginal_exponent']:.2f} |"
                )
    print_per_second(rows)
    print_additivity(rows, max(r["window_s"] for r in rows if not r["half"]), constant)
    return fits


def print_per_second(rows: list[dict]) -> None:
    """CPU-s per second of each stage at each window (clip seconds for reference and solve, motion
    seconds for the rest): a superlinear stage rises along a row; a fixed cost makes it fall."""
    windows = sorted({r["window_s"] for r in rows if not r["half"] and "solve" in r})
    print("\n| robot | method | stage | " + " | ".join(f"{w:g} s" for w in windows) + " |")
    print("|---|---|---|" + "---:|" * len(windows))
    keys = list(dict.fromkeys((r["robot"], r["method"]) for r in rows))
    for robot_name, method_name in keys:
        mine = [r for r in rows if (r["robot"], r["method"]) == (robot_name, method_name)]
        part = {r["window_s"]: r for r in mine if not r["half"] and "solve" in r}
        for stage in STAGES:
            cells = []
            for w in windows:
                r = part.get(w)
                length = None if r is None else (w if stage in CLIP_STAGES else r["motion_s"])
                cells.append("" if r is None else f"{r[stage] / length:.4f}")
            print(f"| {robot_name} | {method_name} | {stage} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    sys.exit(main())
