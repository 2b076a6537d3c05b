"""The Ray backend on a real two-node cluster gives the local backend's rows (timings aside).

    python benchmarks/ray_vs_local.py [--corpus DIR] [--clips 8] [--out DIR] [--suite corpus]

Starts the README's two-node cluster on this machine's loopback (`ray start --head` on 127.0.0.2,
a second node on 127.0.0.3, one CPU each, bench/raycluster.py), runs the suite over the N shortest
clips of the corpus folder with `--backend local --workers 2` and with `--backend ray
--ray-address HEAD:PORT`, and compares every row field that is not a timing
(`bench.results.is_timing`). The clips reach the nodes as bytes (no shared folder is assumed:
the clip folder is a temporary copy outside the repository). Prints a markdown report; exit 0
when every row matches and both nodes ran jobs.
"""

from __future__ import annotations

import argparse
import math
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

from bench import raycluster
from bench.results import is_timing

REPO = Path(__file__).resolve().parent.parent
MIMICBENCH = Path(sys.executable).with_name("mimicbench")


def shortest_clips(corpus: Path, n: int, into: Path) -> list[str]:
    """Copy the n shortest BVH clips (by file size) of `corpus` into `into`."""
    clips = sorted(corpus.glob("*.bvh"), key=lambda p: (p.stat().st_size, p.name))[:n]
    into.mkdir(parents=True, exist_ok=True)
    for clip in clips:
        shutil.copy2(clip, into / clip.name)
    return [c.stem for c in clips]


def run(suite: str, clips: Path, out: Path, extra: list[str]) -> float:
    t0 = time.monotonic()
    cmd = [str(MIMICBENCH), "run", "--suite", suite, "--clips", str(clips), "--out", str(out), *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr[-2000:]}")
    return time.monotonic() - t0


def same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return bool(a == b) if not hasattr(a, "__len__") or isinstance(a, str) else list(a) == list(b)


def differences(local: pd.DataFrame, remote: pd.DataFrame) -> list[str]:
    if set(local.run_key) != set(remote.run_key):
        return [f"run keys differ: {sorted(set(local.run_key) ^ set(remote.run_key))}"]
    a, b = local.set_index("run_key"), remote.set_index("run_key")
    cols = [c for c in a.columns if not is_timing(c)]
    missing = [f"column {c} missing from the ray rows" for c in cols if c not in b.columns]
    return missing + [
        f"{key} {c}: local {a.at[key, c]!r} ray {b.at[key, c]!r}"
        for key in a.index
        for c in cols
        if c in b.columns and not same(a.at[key, c], b.at[key, c])
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", default=str(REPO.parent / "shared" / "corpus" / "cmu_subjects_01-09"))
    ap.add_argument("--clips", type=int, default=8)
    ap.add_argument("--suite", default="corpus")
    ap.add_argument("--out", default=None, help="keep both run folders here (default: a temporary folder)")
    args = ap.parse_args()
    root = Path(args.out or tempfile.mkdtemp(prefix="ray_vs_local_"))
    names = shortest_clips(Path(args.corpus), args.clips, root / "clips")
    t_local = run(args.suite, root / "clips", root / "local", ["--workers", "2"])
    with raycluster.two_nodes(root / "ray-logs") as address:
        t_ray = run(args.suite, root / "clips", root / "ray", ["--backend", "ray", "--ray-address", address])
    local = pd.read_parquet(root / "local" / "runs.parquet")
    remote = pd.read_parquet(root / "ray" / "runs.parquet")
    diffs = differences(local, remote)
    nodes = sorted({w.split(":")[1] for w in remote.worker.dropna() if w.startswith("ray:")})
    print(f"# Ray two-node cluster vs local backend ({args.suite} suite, {len(names)} clips)\n")
    print(f"clips: {', '.join(names)}; run folders under {root}\n")
    print("| backend | runs | statuses | wall s |\n| --- | ---: | --- | ---: |")
    for name, df, t in (("local (2 workers)", local, t_local), ("ray (2 nodes x 1 CPU)", remote, t_ray)):
        print(f"| {name} | {len(df)} | {df.status.value_counts().to_dict()} | {t:.0f} |")
    print(f"\nnodes that ran jobs: {', '.join(nodes)}")
    print(f"fields compared per row: {sum(1 for c in local.columns if not is_timing(c))} (timings left out)")
    print(f"rows that differ: {len({d.split(' ')[0] for d in diffs})}" + "".join(f"\n- {d}" for d in diffs[:20]))
    return 0 if not diffs and len(local) == len(remote) > 0 and len(nodes) == 2 else 1


if __name__ == "__main__":
    sys.exit(main())
