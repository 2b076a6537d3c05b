#!/usr/bin/env bash
# Time the default suite on the public clips: 12 clips x 2 robots x 3 methods = 72 runs.
#   benchmarks/full_suite.sh [CLIPS_DIR] [OUT_DIR] [extra mimicbench run options...]
# Defaults: $MIMICBENCH_CLIPS (else ../shared/clips beside the repository), a fresh temp dir.
# Prints the wall time, the runs per status and the comparison table.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
clips="${1:-${MIMICBENCH_CLIPS:-$here/../shared/clips}}"
out="${2:-$(mktemp -d -t mimicbench-full-XXXXXX)}"
shift $(( $# > 2 ? 2 : $# )) || true
if [ -n "$(ls -A "$out" 2>/dev/null)" ]; then
  echo "full_suite: $out is not empty; give a fresh directory (resume would skip finished runs)" >&2
  exit 2
fi
bin="$(command -v mimicbench || echo "$here/.venv/bin/mimicbench")"
py="$(dirname "$bin")/python"
[ -x "$py" ] || py=python3
start=$(date +%s.%N)
"$bin" run --clips "$clips" --out "$out" "$@"
end=$(date +%s.%N)
"$py" - "$out" "$start" "$end" <<'PY'
import json, sys
import pandas as pd
out, start, end = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
df = pd.read_parquet(f"{out}/runs.parquet")
meta = json.load(open(f"{out}/meta.json"))
m = meta["machine"]
print(f"full_suite: {len(df)} runs in {end - start:.1f} s wall on {m['cores']} cores ({m['cpu']}), "
      f"{meta['workers']} workers; statuses: {df['status'].value_counts().to_dict()}; results in {out}")
PY
