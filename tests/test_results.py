"""Row store and tables: atomic files, one row per clip x robot x method, parquet == csv."""

from __future__ import annotations

import math

import pandas as pd

from bench import results


def _row(clip, method, key, finished, **kw):
    return {
        "clip": clip,
        "robot": "g1",
        "method": method,
        "status": "ok",
        "error": "",
        "run_key": key,
        "finished_at": finished,
        **kw,
    }


def test_rows_are_whole_files_and_leftovers_are_ignored(tmp_path):
    results.write_row(tmp_path, _row("a", "alm", "k1", "2026-01-01T00:00:00Z", plan_max_torque_ratio=1.5))
    (tmp_path / "rows" / ".k2.json.123.tmp").write_text('{"clip": "half')  # a write killed midway
    rows = results.read_rows(tmp_path)
    assert [r["run_key"] for r in rows] == ["k1"]
    assert results.done_keys(tmp_path) == {"k1"}
    # reading leaves the temporary alone (it may be a live run's); the start-up cleanup removes it
    assert sorted(p.name for p in (tmp_path / "rows").iterdir()) == [".k2.json.123.tmp", "k1.json"]
    results.clean_partials(tmp_path)
    assert sorted(p.name for p in (tmp_path / "rows").iterdir()) == ["k1.json"]


def test_nan_is_stored_as_null_and_read_back_as_missing(tmp_path):
    results.write_row(tmp_path, _row("a", "alm", "k1", "t", sim_min_zmp_margin_m=float("nan")))
    assert '"sim_min_zmp_margin_m": null' in (tmp_path / "rows" / "k1.json").read_text()
    df = results.write_tables(tmp_path)
    assert df["sim_min_zmp_margin_m"].isna().all()


def test_current_suite_rows_win_and_other_results_are_kept(tmp_path):
    old = _row("a", "alm", "old", "2026-01-01T00:00:00Z", plan_max_torque_ratio=2.0)
    new = _row("a", "alm", "new", "2025-01-01T00:00:00Z", plan_max_torque_ratio=1.0)  # older clock, current key
    other = _row("b", "kinematic", "kb", "2026-01-02T00:00:00Z", plan_max_torque_ratio=3.0)
    for r in (old, new, other):
        results.write_row(tmp_path, r)
    df = results.write_tables(tmp_path, current=["new"])
    assert df["run_key"].tolist() == ["new", "kb"]
    assert len(list((tmp_path / "rows").glob("*.json"))) == 3  # nothing overwritten
    df_latest = results.write_tables(tmp_path)  # no current suite: the latest per clip x robot x method
    assert sorted(df_latest["run_key"]) == ["kb", "old"]


def test_columns_follow_the_contract_and_parquet_equals_csv(tmp_path):
    results.write_row(
        tmp_path,
        _row(
            "a",
            "alm",
            "k1",
            "t1",
            sim_fell=True,
            plan_max_torque_ratio=1.25,
            fidelity_joint_rmse_rad=0.1,
            extra_note="x",
            solve_time_s=2.0,
            iterations=12,
            motion_path="motions/a.npz",
        ),
    )
    results.write_row(tmp_path, _row("b", "alm", "k2", "t2", status="failed", error="boom"))
    df = results.write_tables(tmp_path, current=["k1", "k2"])
    cols = list(df.columns)
    assert cols[:7] == ["clip", "robot", "method", "controller", "status", "error", "run_key"]  # CONTRACT order
    assert cols.index("solve_time_s") < cols.index("plan_max_torque_ratio") < cols.index("fidelity_joint_rmse_rad")
    assert cols.index("fidelity_joint_rmse_rad") < cols.index("sim_fell") < cols.index("motion_path")
    assert cols.index("motion_path") < cols.index("rrd_path") < cols.index("extra_note")
    pq = pd.read_parquet(tmp_path / "runs.parquet")
    csv = pd.read_csv(tmp_path / "runs.csv")
    assert pq["sim_fell"].tolist()[0] is True and pd.isna(pq["sim_fell"].tolist()[1])
    assert pq["error"].tolist() == ["", "boom"]
    assert csv["plan_max_torque_ratio"].tolist()[0] == 1.25 and math.isnan(csv["plan_max_torque_ratio"].tolist()[1])
    assert csv["run_key"].tolist() == pq["run_key"].tolist()
    assert results.read_table(tmp_path)["run_key"].tolist() == ["k1", "k2"]


def test_partial_files_of_a_killed_run_are_cleaned(tmp_path):
    for rel in (
        "rows/.k.json.1.tmp",
        "motions/a.npz.tmp.npz",
        "rrd/.a.partial.rrd",
        "series/.a.partial.npz",
        ".runs.parquet.x.tmp",
    ):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes(b"half")
    for rel in ("rows/k.json", "motions/a.npz", "rrd/a.rrd", "series/a.npz"):
        (tmp_path / rel).write_bytes(b"{}")
    assert len(results.clean_partials(tmp_path)) == 5
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file()) == [
        "motions/a.npz",
        "rows/k.json",
        "rrd/a.rrd",
        "series/a.npz",
    ]
