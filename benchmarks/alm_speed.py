"""Speed of the seed method (methods/alm.py) on a 10 s clip, analytic vs finite-difference gradients.

    python benchmarks/alm_speed.py [--clip cmu_05_04] [--robots talos,g1] [--no-fd]

Prints one table row per robot and gradient mode: status, wall and CPU time of the whole solve
(re-timing, ALM, certification), iterations, final objective, pinocchio call counts, and the lower
bound iterations x constraint samples x one computeRNEADerivatives. BLAS runs on one thread inside
the method; run it on an idle machine for figures you quote. Ends with a markdown table: the solve's
CPU time (the goal: <= 0.5 s on Talos) and the stages around it that are not part of it (the
reference, the 1 kHz plan check, the self-collision plan check and its model build).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.clips import find_clips, load_clip  # noqa: E402
from bench.reference import build_problem  # noqa: E402
from bench.robots import load_robot  # noqa: E402
from methods import alm  # noqa: E402


def per_call_us(fn, n: int = 2000, repeat: int = 3) -> float:
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t) / n * 1e6)
    return best


class GradientTimer:
    """Wall time spent in the solver's gradient evaluations (evaluate with need_grad=True)."""

    def __init__(self):
        self.calls, self.seconds = 0, 0.0
        self._orig = alm._Solver.evaluate
        timer = self

        def timed(solver, x, lam, rho, need_grad):
            if not need_grad:
                return timer._orig(solver, x, lam, rho, need_grad)
            t = time.perf_counter()
            out = timer._orig(solver, x, lam, rho, need_grad)
            timer.seconds += time.perf_counter() - t
            timer.calls += 1
            return out

        alm._Solver.evaluate = timed

    def close(self):
        alm._Solver.evaluate = self._orig


def _bare_solver(problem, cfg):
    from bench import bspline

    t_end = problem.duration_s + 1.0
    knots = bspline.uniform_knots(t_end, cfg.knot_dt)
    lim = problem.limits
    s = alm._Solver(problem, cfg, knots, 0.5 + problem.times, np.linspace(0, t_end, 50), lim.q_min, lim.q_max)
    return s


def other_stages(human, robot, motion) -> dict[str, float]:
    """CPU seconds of the stages around the solve (not in its time): the reference, the 1 kHz plan
    check, and the self-collision plan check (its model built once per process, then the check)."""
    from bench import selfcollision
    from bench.plancheck import check_plan, sample_times

    _, reference = timed(build_problem, human, robot)
    problem = build_problem(human, robot)
    _, plan_check = timed(check_plan, problem.model, problem.limits, motion)
    sc = selfcollision.for_robot(robot)  # cached: alm built it already
    if sc is None:
        return {"reference": reference, "plan_check": plan_check, "selfcol_build": 0.0, "selfcol_check": 0.0}
    _, build = timed(selfcollision._build, robot)  # the build alone, as each fresh process pays it once
    _, check = timed(sc.check, motion.sample(sample_times(motion, 1000.0)).q)
    return {"reference": reference, "plan_check": plan_check, "selfcol_build": build, "selfcol_check": check}


def timed(fn, *args):
    t = time.process_time()
    out = fn(*args)
    return out, time.process_time() - t


def markdown(rows: list[tuple]) -> str:
    head = (
        "| robot | solve CPU s | solve wall s | iterations | status | reference CPU s | plan check CPU s "
        "| self-collision model build s | self-collision check CPU s |\n|---|---:|---:|---:|---|---:|---:|---:|---:|"
    )
    lines = [
        f"| {n} | {cpu:.3f} | {wall:.3f} | {it} | {st} | {o['reference']:.2f} | {o['plan_check']:.3f} "
        f"| {o['selfcol_build']:.2f} | {o['selfcol_check']:.3f} |"
        for n, cpu, wall, it, st, o in rows
    ]
    return "\n".join([head, *lines])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clip", default="cmu_05_04")
    default_clips = str(Path(__file__).resolve().parents[2] / "shared" / "clips")
    ap.add_argument("--clips", default=os.environ.get("MIMICBENCH_CLIPS", default_clips))
    ap.add_argument("--robots", default="talos,g1")
    ap.add_argument("--no-fd", action="store_true")
    ap.add_argument("--repeat", type=int, default=3, help="solves per robot and mode (best is reported)")
    args = ap.parse_args()
    paths = [p for p in find_clips([Path(args.clips)]) if args.clip in p.name]
    if not paths:
        raise SystemExit(f"no clip matching {args.clip} under {args.clips}")
    human = load_clip(paths[0])
    print(f"clip {paths[0].name}: {human.duration_s:.2f} s, {human.frames} frames")
    header = (
        f"{'robot':6} {'grad':8} {'status':13} {'wall_s':>7} {'cpu_s':>7} {'iters':>5} {'outer':>5} "
        f"{'objective':>10} {'samples':>7} {'rnea_d':>7} {'fd_rnea':>8} {'bound_s':>7} {'stretch':>7}"
    )
    print(header)
    summary = []
    for name in args.robots.split(","):
        robot = load_robot(name)
        problem = build_problem(human, robot)
        m, d = problem.model, problem.model.createData()
        q, v, a = problem.q_start, np.full(problem.n_joints, 0.3), np.full(problem.n_joints, 0.5)
        t_deriv = per_call_us(lambda m=m, d=d, q=q, v=v, a=a: pin.computeRNEADerivatives(m, d, q, v, a))
        t_rnea = per_call_us(lambda m=m, d=d, q=q, v=v, a=a: pin.rnea(m, d, q, v, a))
        # one gradient evaluation's pinocchio part, per sample: torque derivatives and keypoint Jacobians
        per_grad = {}
        for mode in ("analytic", "fd"):
            cfg = dataclasses.replace(alm.Config(), gradient=mode)
            solver = _bare_solver(problem, cfg)
            qs = problem.q_ref[:300].copy()
            vs, as_ = np.full_like(qs, 0.3), np.full_like(qs, 0.5)
            t0 = time.perf_counter()
            solver.tau_derivatives(qs, vs, as_)
            t1 = time.perf_counter()
            solver.keypoints(qs, True)
            t2 = time.perf_counter()
            per_grad[mode] = ((t1 - t0) / len(qs) * 1e6, (t2 - t1) / len(qs) * 1e6)
        a_t, a_k = per_grad["analytic"]
        f_t, f_k = per_grad["fd"]
        print(
            f"{name}: per sample, torque derivatives {a_t:.1f} us analytic vs {f_t:.1f} us fd (x{f_t / a_t:.0f}); "
            f"keypoint Jacobians {a_k:.1f} vs {f_k:.1f} us (x{f_k / a_k:.0f})"
        )
        modes = ["analytic"] + ([] if args.no_fd else ["fd"])
        rows = {}
        for mode in modes:
            cfg = dataclasses.replace(alm.Config(), gradient=mode)
            best = None
            for _ in range(args.repeat):
                gt = GradientTimer()
                w0, c0 = time.perf_counter(), time.process_time()
                try:
                    r = alm.retarget(problem, cfg)
                finally:
                    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
                    gt.close()
                if best is None or wall < best[1]:
                    best = (r, wall, cpu, gt.seconds / max(1, gt.calls) * 1e3)
            r, wall, cpu, grad_ms = best
            if mode == "analytic" and r.motion is not None:
                summary.append((name, cpu, wall, r.iterations, r.status, other_stages(human, robot, r.motion)))
            lg = r.log
            calls = lg.get("pinocchio_calls", {})
            samples = lg.get("constraint_samples", 0)
            bound = r.iterations * samples * t_deriv * 1e-6
            rows[mode] = (wall, cpu, grad_ms)
            n_grad = max(1, calls.get("jacobians", 0) // max(1, problem.n_frames))
            n_outer = len(lg.get("outer", []))
            print(
                f"{name:6} {mode:8} {r.status:13} {wall:7.3f} {cpu:7.3f} {r.iterations:5d} {n_outer:5d} "
                f"{lg.get('objective', float('nan')):10.6f} {samples:7d} {calls.get('rnea_derivatives', 0):7d} "
                f"{calls.get('fd_rnea', 0):8d} {bound:7.3f} {lg.get('time_stretch', float('nan')):7.3f}"
            )
            if mode == "analytic":
                act = calls.get("rnea_derivatives", 0) / n_grad
                print(
                    f"{name:6} analytic: {n_grad} gradient evaluations, {act:.0f} of {samples} torque samples active "
                    f"per gradient (torque derivatives only there, in both modes); keypoint Jacobians at all "
                    f"{problem.n_frames} frames"
                )
            print(f"{name:6} {mode}: one gradient evaluation (merit, gradient, GN band) {grad_ms:.2f} ms")
        line = f"{name}: one computeRNEADerivatives {t_deriv:.1f} us, one rnea {t_rnea:.1f} us"
        if "fd" in rows:
            line += f"; whole-solve speed-up analytic vs fd: wall x{rows['fd'][0] / rows['analytic'][0]:.1f}"
            line += f", cpu x{rows['fd'][1] / rows['analytic'][1]:.1f}"
            line += f"; per gradient evaluation x{rows['fd'][2] / rows['analytic'][2]:.1f}"
        print(line)
    print(f"\n10 s clip {paths[0].name}, analytic gradients, best of {args.repeat} solves (CPU time: this process)\n")
    print(markdown(summary))


if __name__ == "__main__":
    main()
