"""A run directory's results: one JSON file per finished run, and the tables made from them.

    DIR/rows/<run_key>.json     one finished run (written to a temporary name, then renamed)
    DIR/runs.parquet, runs.csv  one row per clip x robot x method, regenerated from rows/
    DIR/meta.json               machine, versions, git commit, suite

The row files are the source of truth: a run killed at any instant leaves whole files only (a
temporary `*.tmp` at worst, ignored and cleaned up), and `runs.parquet` can always be rebuilt.
Rows with another run key (other code, settings or clip bytes) are kept in rows/ and never
overwritten; the tables show, per clip x robot x method, the row of the latest suite run.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import pandas as pd

from bench.jsonable import to_jsonable

ROWS_DIR = "rows"
REJECTED_DIR = "rows-rejected"
ID_COLUMNS = ["clip", "robot", "method", "controller", "status", "error", "run_key"]
RETARGET_COLUMNS = ["solve_time_s", "iterations", "clip_duration_s", "motion_duration_s", "time_stretch"]
TIMING_COLUMNS = ("solve_time_s", "sim_wall_time_s", "wall_time_s", "finished_at", "worker", "node")


def is_timing(column: str) -> bool:
    """Columns that measure the machine, not the motion (left out of determinism checks)."""
    if column in TIMING_COLUMNS or column.endswith(("real_time_factor", "_build_s")):
        return True
    if "_us_" in column:  # the wbc's QP solve times (sim_wbc_qp_solve_us_median, ...)
        return True
    if column.startswith("cpu_") or column.endswith("_rss_mb"):  # bench.runjob's stage costs
        return True
    return "wall" in column  # wall_time_s, rollout_wall_time_s, log_wall_time_s, ...


def write_atomic(path: Path, data: bytes) -> Path:
    """Write `data` to `path` so that readers see the old file or the new one, never a part."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


PARTIAL_PATTERNS = ("rows/*.tmp", "rows/.*.tmp", "motions/*.tmp.npz", "rrd/.*.partial.rrd", "series/.*.partial.npz")


def clean_partials(out_dir: Path) -> list[Path]:
    """Remove files a killed run left half-written (their runs have no row, so they are redone)."""
    removed = []
    for pattern in PARTIAL_PATTERNS:
        for path in Path(out_dir).glob(pattern):
            with contextlib.suppress(OSError):
                path.unlink()
                removed.append(path)
    for path in Path(out_dir).glob(".*.tmp"):  # runs.parquet / runs.csv / meta.json temporaries
        with contextlib.suppress(OSError):
            path.unlink()
            removed.append(path)
    return removed


def write_json(path: Path, obj: Any) -> Path:
    return write_atomic(path, (json.dumps(to_jsonable(obj), indent=1, sort_keys=False) + "\n").encode())


def write_row(out_dir: Path, row: dict[str, Any]) -> Path:
    return write_json(Path(out_dir) / ROWS_DIR / f"{row['run_key']}.json", row)


def read_rows(out_dir: Path) -> list[dict[str, Any]]:
    """Every finished run in `out_dir/rows`, oldest first; a row file that fails bench.rowcheck is
    moved to rows-rejected/ (named on stderr), not trusted. Temporaries (`*.tmp`) are skipped, not
    removed: one may be a live run's row being written (`clean_partials` removes them, under the
    run folder's lock)."""
    folder = Path(out_dir) / ROWS_DIR
    if not folder.is_dir():
        return []
    rows = []
    for path in folder.iterdir():
        if path.suffix != ".json" or path.name.endswith(".tmp"):
            continue
        row = _read_row(path)
        if row is not None:
            rows.append(row)
    rows.sort(key=lambda r: (str(r.get("finished_at", "")), str(r.get("run_key", ""))))
    return rows


def _read_row(path: Path) -> dict[str, Any] | None:
    """The row in `path` when it is sound; else None, the file set aside in rows-rejected/."""
    from bench.limits import MAX_FILE_BYTES
    from bench.rowcheck import row_problem

    try:
        if not path.is_file() or path.stat().st_size > MAX_FILE_BYTES:
            problem = "not a regular file of at most 64 MiB"
        else:
            row = json.loads(path.read_bytes().decode("utf-8"))
            problem = row_problem(row, path.name)
    except OSError:
        return None  # gone meanwhile: nothing to set aside
    except (ValueError, RecursionError) as exc:  # not JSON (UnicodeDecodeError is a ValueError)
        problem = f"not JSON ({type(exc).__name__})"
    if problem is None:
        return row
    set_aside(path, problem)
    return None


def set_aside(path: Path, problem: str) -> None:
    """Move a bad row file to <run dir>/rows-rejected/ (kept for a look, never read as a row)."""
    import sys

    target = path.parent.parent / REJECTED_DIR / path.name
    try:
        target.parent.mkdir(exist_ok=True)
        os.replace(path, target)
        where = f"moved to {REJECTED_DIR}/"
    except OSError as exc:
        where = f"left in place ({exc.strerror or exc})"
    sys.stderr.write(f"mimicbench: warning: {path}: bad row file ({problem}); {where}, its run will be redone\n")


def done_keys(out_dir: Path) -> set[str]:
    """Keys of the runs a resumed suite skips: every stored run that did not fail (a failed run,
    e.g. one killed at its deadline, is tried again)."""
    return {str(r["run_key"]) for r in read_rows(out_dir) if "run_key" in r and r.get("status") != "failed"}


def select_rows(rows: list[dict[str, Any]], current: list[str] | None = None) -> list[dict[str, Any]]:
    """One row per clip x robot x method x controller: the one whose key is in `current` (the suite just run,
    in its order) when there is one, else the latest; current rows first, in `current`'s order."""
    by_key = {r["run_key"]: r for r in rows}
    chosen: dict[tuple, dict] = {}
    order = []
    for key in current or []:
        row = by_key.get(key)
        if row is None:
            continue
        ident = (row["clip"], row["robot"], row["method"], row.get("controller") or "held")
        if ident not in chosen:
            order.append(ident)
        chosen[ident] = row
    rest: dict[tuple, dict] = {}
    for row in rows:  # oldest first: later ones win
        ident = (row["clip"], row["robot"], row["method"], row.get("controller") or "held")
        if ident not in chosen:
            rest[ident] = row
    return [chosen[i] for i in order] + [rest[i] for i in sorted(rest)]


def to_frame(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """Rows as a DataFrame with the CONTRACT columns first (plan_*, fidelity_*, sim_*, paths)."""
    df = pd.DataFrame.from_records(rows) if rows else pd.DataFrame(columns=ID_COLUMNS)
    for col in ID_COLUMNS + RETARGET_COLUMNS + ["motion_path", "rrd_path"]:
        if col not in df.columns:
            df[col] = None
    cols = list(df.columns)
    ordered = ID_COLUMNS + RETARGET_COLUMNS
    ordered += sorted((c for c in cols if c.startswith("plan_")), key=cols.index)
    ordered += sorted((c for c in cols if c.startswith("fidelity_")), key=cols.index)
    ordered += sorted((c for c in cols if c.startswith("sim_")), key=cols.index)
    ordered += ["motion_path", "rrd_path"]
    ordered += [c for c in cols if c not in ordered]
    df = df[ordered]
    df["error"] = df["error"].fillna("").astype(str)
    for col in df.columns:
        if df[col].dtype == object:
            df[col] = _tidy(df[col])
    return df.reset_index(drop=True)


def _tidy(col: pd.Series) -> pd.Series:
    """An object column of numbers/bools with gaps becomes numeric / nullable bool (parquet-safe)."""
    values = [v for v in col if v is not None and not (isinstance(v, float) and math.isnan(v))]
    if values and all(isinstance(v, bool) for v in values):
        return col.map(lambda v: v if isinstance(v, bool) else pd.NA).astype("boolean")
    if values and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return pd.to_numeric(col, errors="coerce")
    if values and all(isinstance(v, str) for v in values):
        return col.map(lambda v: v if isinstance(v, str) else None)
    if values:  # mixed: store as JSON text
        return col.map(lambda v: None if v is None else (v if isinstance(v, str) else json.dumps(to_jsonable(v))))
    return col


def write_tables(out_dir: Path, current: list[str] | None = None) -> pd.DataFrame:
    """Regenerate runs.parquet and runs.csv from rows/ (atomically); returns the table."""
    out_dir = Path(out_dir)
    df = to_frame(select_rows(read_rows(out_dir), current))
    import io

    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    write_atomic(out_dir / "runs.parquet", buf.getvalue())
    write_atomic(out_dir / "runs.csv", df.to_csv(index=False).encode())
    return df


def read_table(out_dir: Path) -> pd.DataFrame:
    """The run directory's table: runs.parquet, else runs.csv, else rebuilt from rows/."""
    from bench.errors import BadInput

    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise BadInput("no such run directory", out_dir)
    if (out_dir / "runs.parquet").is_file():
        try:
            return pd.read_parquet(out_dir / "runs.parquet")
        except Exception as exc:  # noqa: BLE001
            raise BadInput(f"unreadable runs.parquet ({exc})", out_dir / "runs.parquet") from None
    if (out_dir / "runs.csv").is_file():
        return pd.read_csv(out_dir / "runs.csv", keep_default_na=True)
    rows = read_rows(out_dir)
    if not rows:
        raise BadInput("not a run directory (no runs.parquet, runs.csv or rows/)", out_dir)
    return to_frame(select_rows(rows))
