"""Regenerate results/README.md: the default suite's comparison table on the public clips.

    python benchmarks/reference_results.py [--clips DIR] [--out runs/reference] [--workers N]
    python benchmarks/reference_results.py --suite balanced --readme results/balanced.md --out DIR
    python benchmarks/reference_results.py --from-dir RUN_DIR     # tables of a finished run only

Runs `mimicbench run` (resuming into --out, so an interrupted regeneration goes on where it
stopped; give a fresh --out to redo everything), then writes results/README.md with the machine,
the date, the command and the tables (by method overall and per robot, by robot).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", default=os.environ.get("MIMICBENCH_CLIPS", str(REPO.parent / "shared" / "clips")))
    ap.add_argument("--out", default=str(REPO / "runs" / "reference"))
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--readme", default=str(REPO / "results" / "README.md"))
    ap.add_argument("--suite", default="default", help="the suite to run (default: default)")
    ap.add_argument("--from-dir", default=None, help="write the README from this finished run directory")
    ap.add_argument("--note", action="append", default=[], help="a line to add under the header (repeatable)")
    args = ap.parse_args()
    if args.from_dir:
        args.out = args.from_dir
    cmd = ["mimicbench", "run", "--suite", args.suite, "--clips", args.clips, "--out", args.out]
    if args.workers:
        cmd += ["--workers", str(args.workers)]
    t0 = time.monotonic()
    if not args.from_dir:
        res = subprocess.run(cmd)
        if res.returncode != 0:
            return res.returncode
    wall = time.monotonic() - t0

    from bench.results import read_table

    table = read_table(Path(args.out))
    meta = json.loads((Path(args.out) / "meta.json").read_text())
    lines = [
        f"# Reference results: the {args.suite} suite on the public clips",
        "",
        *run_facts(table, meta, wall),
        *[f"- {note}" for note in args.note],
        "",
        f"Regenerate with `python benchmarks/reference_results.py --suite {args.suite} --out FRESH_DIR` "
        f"(it runs `mimicbench run --suite {args.suite} --clips ../shared/clips --out FRESH_DIR`, then writes this "
        "file). Each grouping has three tables (plans: the 1 kHz plan check and the share of plans within "
        "limits; imitation: the field's metrics of the plan against the human; replay: scored up to a fall, "
        "ZMP margins over samples with support only), each with its legend under it; each cell median / worst.",
        "",
    ]
    lines += comparison_tables(table)
    bad = table[table["status"] == "failed"]
    if len(bad):
        lines += ["## Failed runs", ""]
        lines += [
            f"- {r.clip} / {r.robot} / {r.method} / {getattr(r, 'controller', 'held')}: {r.error}"
            for r in bad.itertuples()
        ]
        lines.append("")
    readme = Path(args.readme)
    readme.parent.mkdir(parents=True, exist_ok=True)
    readme.write_text("\n".join(lines))
    print(f"reference_results: wrote {readme} ({len(table)} runs, {wall:.0f} s)", file=sys.stderr)
    return 0


def run_facts(table, meta: dict, wall: float) -> list[str]:
    """The header's bullet lines: date, machine, code, versions, clips and statuses, wall time."""
    m, v, git = meta["machine"], meta["versions"], meta["git"]
    counts = table["status"].value_counts().to_dict()
    return [
        f"- date: {time.strftime('%Y-%m-%d', time.gmtime())} (UTC)",
        f"- machine: {m['cpu']}, {m['cores']} cores, {m['memory_gb']} GB, {m['system']}, Python {m['python']}",
        f"- code: mimicbench {v.get('mimicbench')} ({meta['code_version']}), git {git.get('commit')}"
        + (" with uncommitted changes" if git.get("dirty") else ""),
        f"- versions: mujoco {v.get('mujoco')}, dm-control {v.get('dm-control')}, pin {v.get('pin')}, "
        f"coal {v.get('coal')}, clarabel {v.get('clarabel')}, "
        f"example-robot-data {v.get('example-robot-data')}, numpy {v.get('numpy')}, scipy {v.get('scipy')}",
        f"- clips ({table['clip'].nunique()}): {', '.join(dict.fromkeys(table['clip']))}; "
        f"robots {', '.join(dict.fromkeys(table['robot']))}; {len(table)} runs: "
        + ", ".join(f"{counts.get(s, 0)} {s}" for s in ("ok", "not_converged", "infeasible", "failed")),
        f"- wall time of the suite run: {meta.get('elapsed_s', wall):.0f} s with {meta['workers']} workers "
        f"({meta.get('already_done', 0)} runs were already done in the run directory)",
    ]


def comparison_tables(table) -> list[str]:
    """By method (all robots, then per robot) under each controller, by controller, by robot."""
    from bench.compare import compare_table, format_table

    lines: list[str] = []
    controllers = list(dict.fromkeys(table["controller"].fillna("held"))) if "controller" in table else ["held"]
    ctl = table["controller"].fillna("held") if "controller" in table else None
    for c in controllers:  # the plan tables repeat under each controller: the plans are the same
        part_c = table if ctl is None else table[ctl == c]
        title = f", controller {c}" if len(controllers) > 1 else ""
        lines += [
            f"## By method, all robots{title}",
            "",
            format_table(compare_table(part_c, "method"), "method", "md"),
            "",
        ]
        for robot in dict.fromkeys(part_c["robot"]):
            part = part_c[part_c["robot"] == robot]
            lines += [
                f"## By method, {robot}{title}",
                "",
                format_table(compare_table(part, "method"), "method", "md"),
                "",
            ]
    if len(controllers) > 1:
        lines += ["## By controller", "", format_table(compare_table(table, "controller"), "controller", "md"), ""]
    lines += ["## By robot", "", format_table(compare_table(table, "robot"), "robot", "md"), ""]
    return lines


if __name__ == "__main__":
    sys.exit(main())
