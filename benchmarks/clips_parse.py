"""How long reading a clip takes: parse only (read_bvh / read_asf+read_amc) and the full load_clip.

    python benchmarks/clips_parse.py [CLIP_DIR]      # default: $MIMICBENCH_CLIPS or ../shared/clips

Prints one line per clip: size, frames, best-of-3 parse and load times in seconds.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from bench.clips import asf_for, find_clips, load_clip
from bench.clips.asfamc import read_amc, read_asf
from bench.clips.bvh import read_bvh
from bench.paths import REPO_ROOT


def best_of(fn, n: int = 3) -> float:
    times = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    default = os.environ.get("MIMICBENCH_CLIPS", str(REPO_ROOT.parent / "shared" / "clips")).split(os.pathsep)[0]
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else default)
    total = 0.0
    print(f"{'clip':48s} {'MB':>5s} {'frames':>6s} {'parse_s':>8s} {'load_s':>7s}")
    for path in find_clips([folder]):
        if path.suffix == ".bvh":
            parse = best_of(lambda p=path: read_bvh(p))
        else:
            asf = asf_for(path)
            parse = best_of(lambda p=path, a=asf: read_amc(p, read_asf(a)))
        load = best_of(lambda p=path: load_clip(p))
        total += load
        frames = load_clip(path).file_frames
        print(f"{path.name:48s} {path.stat().st_size / 1e6:5.2f} {frames:6d} {parse:8.3f} {load:7.3f}")
    print(f"total load_clip time: {total:.2f} s")


if __name__ == "__main__":
    main()
