"""Write results/corpus.md from a finished corpus run: the tables, the wall time, the cost of each
stage in CPU-seconds per motion-second per robot and method, memory per worker, and a projection
to whole datasets (CMU, AMASS).

    mimicbench run --suite corpus --clips ../shared/corpus/cmu_subjects_01-09 --out DIR
    python benchmarks/corpus_results.py DIR [--out results/corpus.md] [--note "..."]

Costs come from the rows' `cpu_<stage>_s` (bench.runjob: this process's CPU time per stage, so they
hold whatever else shares the machine). The reference of a clip x robot is computed once and
shared by its methods (the worker's cache), so it is charged once per clip x robot (its largest
`cpu_reference_s`), and in the per-method projection to every method, as a run of that method
alone would pay it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pandas as pd
from reference_results import comparison_tables, run_facts

REPO = Path(__file__).resolve().parent.parent
STAGES = ("reference", "solve", "plan_check", "fidelity", "write", "replay", "log")
OTHER = ("start", "clip")  # the job's setup and the clip read (cached per worker)
# Dataset sizes in motion time, as the issue states them: CMU ~2,600 trials and ~9 h; AMASS ~40 h.
DATASETS = {"CMU (~9 h)": 9 * 3600.0, "AMASS (~40 h)": 40 * 3600.0}


def cost_table(table: pd.DataFrame) -> pd.DataFrame:
    """CPU-s per motion-s for each stage, per robot x method (reference: per clip x robot, once)."""
    rows = []
    ref = table.groupby(["clip", "robot"]).agg(ref=("cpu_reference_s", "max"), dur=("clip_duration_s", "first"))
    for (robot, method), part in table.groupby(["robot", "method"], sort=False):
        motion_s = part["clip_duration_s"].sum()
        row = {"robot": robot, "method": method, "runs": len(part), "motion_s": motion_s}
        row["reference"] = ref.loc[(slice(None), robot), "ref"].sum() / ref.loc[(slice(None), robot), "dur"].sum()
        for stage in STAGES[1:]:
            row[stage] = part.get(f"cpu_{stage}_s", pd.Series(0.0)).fillna(0.0).sum() / motion_s
        row["other"] = sum(part.get(f"cpu_{s}_s", pd.Series(0.0)).fillna(0.0).sum() for s in OTHER) / motion_s
        row["total"] = sum(row[s] for s in (*STAGES, "other"))
        row["wall_per_run_s"] = part["wall_time_s"].median()
        rows.append(row)
    return pd.DataFrame(rows)


def cost_lines(costs: pd.DataFrame) -> list[str]:
    head = "| robot | method | runs | motion s | " + " | ".join(STAGES) + " | other | total | median wall per run s |"
    lines = [head, "|" + " --- |" * 2 + " ---: |" * (len(STAGES) + 5)]
    for r in costs.itertuples():
        cells = " | ".join(f"{getattr(r, s):.3f}" for s in (*STAGES, "other", "total"))
        lines.append(f"| {r.robot} | {r.method} | {r.runs} | {r.motion_s:.0f} | {cells} | {r.wall_per_run_s:.1f} |")
    return lines


def projection_lines(costs: pd.DataFrame) -> list[str]:
    names = list(DATASETS)
    lines = ["| robot | method | CPU-s per motion-s | " + " | ".join(f"{n} core-h" for n in names) + " |"]
    lines.append("| --- | --- | ---: |" + " ---: |" * len(names))
    for r in costs.itertuples():
        lines.append(
            f"| {r.robot} | {r.method} | {r.total:.3f} | "
            + " | ".join(f"{r.total * s / 3600:.1f}" for s in DATASETS.values())
            + " |"
        )
    for robot, part in costs.groupby("robot", sort=False):  # every method of a suite, the reference once
        per = part["total"].sum() - part["reference"].iloc[0] * (len(part) - 1)
        lines.append(
            f"| {robot} | all {len(part)} (reference shared) | {per:.3f} | "
            + " | ".join(f"{per * s / 3600:.1f}" for s in DATASETS.values())
            + " |"
        )
    return lines


def memory_lines(table: pd.DataFrame) -> list[str]:
    if "worker_max_rss_mb" not in table:
        return ["(the rows do not record memory)"]
    per_worker = table.groupby("worker")["worker_max_rss_mb"].max()
    return [
        f"Peak resident memory per worker process: median {per_worker.median():.0f} MB, largest "
        f"{per_worker.max():.0f} MB over {len(per_worker)} worker processes (a worker is replaced when a "
        "run times out or dies, so there can be more processes than workers)."
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--out", default=str(REPO / "results" / "corpus.md"))
    ap.add_argument("--note", action="append", default=[], help="a line to add under the header (repeatable)")
    args = ap.parse_args()
    from bench.results import read_table

    run = Path(args.run_dir)
    table = read_table(run)
    meta = json.loads((run / "meta.json").read_text())
    costs = cost_table(table)
    cpu_h = sum(table.get(f"cpu_{s}_s", pd.Series(0.0)).fillna(0.0).sum() for s in (*STAGES, *OTHER)) / 3600
    motion_min = table.drop_duplicates("clip").clip_duration_s.sum() / 60
    lines = [
        f"# The corpus suite: {table['clip'].nunique()} clips x {table['robot'].nunique()} robots x "
        f"{table['method'].nunique()} methods",
        "",
        *run_facts(table, meta, meta.get("elapsed_s", float("nan"))),
        f"- CPU time of all runs: {cpu_h:.2f} core-hours; motion: {motion_min:.1f} min per robot x method",
        *[f"- {note}" for note in args.note],
        "",
        "Regenerate: `mimicbench run --suite corpus --clips ../shared/corpus/cmu_subjects_01-09 --out DIR`, then "
        "`python benchmarks/corpus_results.py DIR` (this run: "
        f"`{' '.join(meta.get('command', []))}`).",
        "",
        "## Cost per stage (CPU-seconds per motion-second)",
        "",
        "Each stage's CPU time summed over the runs, divided by the motion time of the clips (the clip's "
        "duration; a re-timed plan may last longer). `reference` is the shared reference of a clip x robot "
        "(charged once), `plan_check` the 1 kHz plan check (self-collision included), `fidelity` the "
        "plan-vs-human metrics, `write` the motion file, `replay` the MuJoCo replay with its scoring, `log` "
        "the series file (this suite writes no rerun recording), `other` the job setup and the clip read.",
        "",
        *cost_lines(costs),
        "",
        "## Memory",
        "",
        *memory_lines(table),
        "",
        "## Projection to whole datasets",
        "",
        "Core-hours = CPU-s per motion-s x the dataset's motion time (CMU ~9 h, AMASS ~40 h), at this "
        "corpus' mix of motions; the last rows run every method of the suite on a clip with one reference. "
        "Wall hours on N cores: core-hours / N (the runs are independent).",
        "",
        *projection_lines(costs),
        "",
        *comparison_tables(table),
    ]
    bad = table[table["status"] == "failed"]
    if len(bad):
        lines += ["## Failed runs", ""] + [f"- {r.clip} / {r.robot} / {r.method}: {r.error}" for r in bad.itertuples()]
    Path(args.out).write_text("\n".join(lines) + "\n")
    print(f"corpus_results: wrote {args.out} ({len(table)} runs)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
