"""Move the lock forward: install the stack into a scratch venv, run the tests there, and (when
they pass) rewrite constraints.txt with the exact versions that venv holds.

    python tools/update_lock.py            # newest releases inside pyproject.toml's ranges
    python tools/update_lock.py --newest   # newest releases on the index, ranges ignored
    python tools/update_lock.py --dry-run  # test only, leave constraints.txt alone

With --newest the requirements are installed by name alone, then mimicbench itself without its
dependencies; if the tests pass, widen pyproject.toml's ranges to the versions printed and run it
again without --newest. The tests use ../shared/clips (or $MIMICBENCH_CLIPS) like CI does.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HEADER = """# The tested stack: exact versions of every package a fresh install gets (pip constraints file).
# Used by the README's commands and .ci/run: pip install -c constraints.txt -e '.[test,ray]'.
# Move it forward: python tools/update_lock.py (installs the newest releases the pyproject ranges
# allow into a scratch venv, runs the tests there, and rewrites this file); --newest ignores them.
"""


def run(cmd: list[str], **kw) -> None:
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, **kw)


def requirement_names() -> list[str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = list(project["dependencies"])
    for extra in ("test", "ray"):
        reqs += project["optional-dependencies"][extra]
    return [re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", r).group(0) for r in reqs]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--newest", action="store_true", help="ignore pyproject's ranges")
    ap.add_argument("--dry-run", action="store_true", help="do not rewrite constraints.txt")
    ap.add_argument("--venv", type=Path, help="venv folder (default: a temporary one)")
    args = ap.parse_args()
    venv = args.venv or Path(tempfile.mkdtemp(prefix="mimicbench-lock-")) / "venv"
    run([sys.executable, "-m", "venv", str(venv)])
    pip = [str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--upgrade"]
    if args.newest:
        run(pip + requirement_names())
        run(pip + ["--no-deps", "-e", str(ROOT)])
    else:
        run(pip + ["-e", f"{ROOT}[test,ray]"])
    env = {**os.environ, "MIMICBENCH_CLIPS": os.environ.get("MIMICBENCH_CLIPS", str(ROOT.parent / "shared" / "clips"))}
    run([str(venv / "bin" / "python"), "-m", "pytest", "-q", "-x"], cwd=ROOT, env=env)
    frozen = subprocess.run(
        [str(venv / "bin" / "python"), "-m", "pip", "freeze", "--exclude-editable"],
        check=True, capture_output=True, text=True,
    ).stdout  # fmt: skip
    print(frozen)
    if not args.dry_run:
        (ROOT / "constraints.txt").write_text(HEADER + frozen)
        print(f"wrote {ROOT / 'constraints.txt'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
