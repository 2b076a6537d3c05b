"""Comparison tables against hand-computed medians and worst cases; the compare command."""

from __future__ import annotations

import json
import math

import pandas as pd
import pytest

from bench import results
from bench.cli import main
from bench.compare import compare_table, format_table


def _table():
    rows = []
    # alm: torque 0.8, 0.9, 1.3 (median 0.9, worst 1.3); zmp 0.05, 0.02, -0.01 (median 0.02, worst -0.01)
    for i, (tr, zmp, fell, status) in enumerate(
        [(0.8, 0.05, False, "ok"), (0.9, 0.02, False, "ok"), (1.3, -0.01, True, "not_converged")]
    ):
        rows.append(
            {
                "clip": f"c{i}",
                "robot": "talos",
                "method": "alm",
                "status": status,
                "error": "",
                "run_key": f"a{i}",
                "plan_max_torque_ratio": tr,
                "sim_min_zmp_margin_m": zmp,
                "sim_plan_zmp_min_margin_m": zmp - 0.1 * i,
                "sim_fell": fell,
                "time_stretch": 1.0 + i,
                "solve_time_s": 10.0 * (i + 1),
            }
        )
    rows.append(
        {
            "clip": "c0",
            "robot": "talos",
            "method": "kinematic",
            "status": "infeasible",
            "error": "",
            "run_key": "k0",
            "plan_max_torque_ratio": 4.0,
            "sim_min_zmp_margin_m": 0.01,
            "sim_fell": False,
            "time_stretch": 1.0,
            "solve_time_s": 0.5,
        }
    )
    rows.append(
        {"clip": "c1", "robot": "talos", "method": "kinematic", "status": "failed", "error": "boom", "run_key": "k1"}
    )
    return results.to_frame(rows)


def test_medians_worst_cases_and_counts():
    groups = {g["method"]: g for g in compare_table(_table(), "method")}
    assert list(groups) == ["alm", "kinematic"]
    alm, kin = groups["alm"], groups["kinematic"]
    assert (alm["runs"], alm["ok"], alm["not_converged"], alm["infeasible"], alm["failed"]) == (3, 2, 1, 0, 0)
    assert alm["torque_ratio_median"] == pytest.approx(0.9) and alm["torque_ratio_worst"] == pytest.approx(1.3)
    assert alm["zmp_margin_m_median"] == pytest.approx(0.02) and alm["zmp_margin_m_worst"] == pytest.approx(-0.01)
    assert alm["fall_rate"] == pytest.approx(1 / 3)
    assert alm["plan_zmp_margin_m_worst"] == pytest.approx(-0.21)  # the least: 0.05, -0.08, -0.21
    assert alm["time_stretch_median"] == 2.0 and alm["solve_time_s_worst"] == 30.0
    assert math.isnan(alm["tracking_rmse_rad_median"])  # no run has it
    assert (kin["runs"], kin["infeasible"], kin["failed"]) == (2, 1, 1)
    assert kin["torque_ratio_median"] == 4.0 and kin["fall_rate"] == 0.0  # the failed run has no values
    by_clip = {g["clip"]: g for g in compare_table(_table(), "clip")}
    assert by_clip["c0"]["runs"] == 2 and by_clip["c0"]["torque_ratio_worst"] == 4.0


def test_formats():
    groups = compare_table(_table(), "method")
    text = format_table(groups, "method", "md")
    md = text.splitlines()
    assert md[0].startswith("**Plans") and md[2].startswith("| method | runs | ok |")
    plan_rows = [line for line in md if line.startswith("| alm |")]
    assert len(plan_rows) == 3  # one row in each of the three tables
    assert "| alm | 3 | 2 | 1 | 0 | 0 | 0.9 / 1.3 |" in plan_rows[0]
    assert "20 / -10" in plan_rows[2]  # ZMP margin in mm, replay table
    assert "| 33% |" in plan_rows[2]
    assert sum(line.startswith("Legend: ") for line in md) == 3
    assert "self distance" not in text  # no run has the self-collision fields: no column
    obj = json.loads(format_table(groups, "method", "json"))
    assert obj["by"] == "method" and obj["groups"][0]["tracking_rmse_rad_median"] is None
    csv = format_table(groups, "method", "csv").splitlines()
    assert csv[0].startswith("method,runs,ok,not_converged,infeasible,failed,torque_ratio_median")


def test_new_columns_within_limits_reasons_and_the_sentinel():
    rows = []
    for i, (within, reason, zmp) in enumerate([(True, "", 0.02), (False, "tipped_forward", -1.0), (False, "", 0.01)]):
        rows.append(
            {
                "clip": f"c{i}",
                "robot": "g1",
                "method": "sequential",
                "status": "ok",
                "error": "",
                "run_key": f"s{i}",
                "plan_within_limits": within,
                "plan_min_self_distance_m": 0.004 * (i + 1),
                "sim_fell": bool(reason),
                "sim_fall_reason": reason,
                "sim_min_zmp_margin_m": zmp,  # -1.0: an old row's no-support sentinel
            }
        )
    (g,) = compare_table(results.to_frame(rows), "method")
    assert g["within_limits"] == pytest.approx(1 / 3)
    assert g["fall_reasons"] == "tipped_forward 1"
    assert g["zmp_margin_m_worst"] == pytest.approx(0.01) and g["zmp_margin_m_median"] == pytest.approx(0.015)
    md = format_table([g], "method", "md")
    assert "self distance mm (med / worst)" in md and "| 8 / 4 |" in md
    assert "| 33% |" in md and "tipped_forward 1" in md


def test_compare_command(tmp_path, capsys):
    table = _table()
    for row in table.to_dict("records"):
        results.write_row(tmp_path, {k: v for k, v in row.items() if not (isinstance(v, float) and math.isnan(v))})
    results.write_tables(tmp_path, current=list(table["run_key"]))
    assert main(["compare", str(tmp_path), "--by", "robot", "--format", "json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert [g["robot"] for g in obj["groups"]] == ["talos"] and obj["groups"][0]["runs"] == 5
    assert main(["compare", str(tmp_path / "nope")]) == 2
    assert "no such run directory" in capsys.readouterr().err
    assert isinstance(pd.read_parquet(tmp_path / "runs.parquet"), pd.DataFrame)
