"""summary.md and plots from a hand-made run directory."""

from __future__ import annotations

import numpy as np

from bench import results
from bench.report import write_report

PNG = b"\x89PNG\r\n\x1a\n"


def _run_dir(tmp_path):
    rows = []
    t = np.linspace(0, 4, 401)
    for i, method in enumerate(("kinematic", "alm", "sequential")):
        for robot in ("talos", "g1"):
            for clip in ("cmu_02_05_punch_strike", "walk"):
                series = f"series/{clip}__{robot}__{method}.npz"
                (tmp_path / "series").mkdir(exist_ok=True)
                np.savez(tmp_path / series, times=t, zmp_margin_m=0.05 - 0.01 * i * np.sin(t))
                rows.append(
                    {
                        "clip": clip,
                        "robot": robot,
                        "method": method,
                        "status": "ok",
                        "error": "",
                        "run_key": f"{clip}{robot}{method}",
                        "plan_max_torque_ratio": 0.5 + i,
                        "sim_min_zmp_margin_m": 0.04 - 0.01 * i,
                        "sim_fell": False,
                        "series_path": series,
                        "motion_path": None,
                    }
                )
    rows.append({"clip": "walk", "robot": "g1", "method": "gmr", "status": "failed", "error": "a | b", "run_key": "x"})
    for r in rows:
        results.write_row(tmp_path, r)
    return results.write_tables(tmp_path, current=[r["run_key"] for r in rows])


def test_report_has_the_tables_and_the_plots(tmp_path):
    table = _run_dir(tmp_path)
    meta = {"suite": {"name": "t"}, "machine": {"cpu": "test cpu", "cores": 2}, "code_version": "0.1.0+abc"}
    path = write_report(tmp_path, table, meta)
    text = path.read_text()
    assert text.startswith("# mimicbench results: suite `t`")
    assert "test cpu, 2 cores" in text
    for heading in ("## By method", "## By method, talos", "## By method, g1", "## By robot", "## By clip"):
        assert heading in text
    assert "| alm | 4 | 4 | 0 | 0 | 0 | 1.5 / 1.5 |" in text
    assert "| walk | g1 | gmr | failed | a \\| b |" in text
    assert "![Torque ratio per method (plan check)](plots/torque_ratio_by_method.png)" in text
    assert "(plots/zmp_margin_cmu_02_05_punch_strike_talos.png)" in text  # the boxing clip on talos first
    for png in ("torque_ratio_by_method.png", "zmp_margin_cmu_02_05_punch_strike_talos.png"):
        assert (tmp_path / "plots" / png).read_bytes()[:8] == PNG
    assert "Seed Fig. 2" in text  # drawn, or listed with the reason it was not


def test_report_without_metrics_still_writes(tmp_path):
    results.write_row(
        tmp_path, {"clip": "a", "robot": "g1", "method": "alm", "status": "failed", "error": "x", "run_key": "k"}
    )
    table = results.write_tables(tmp_path)
    text = write_report(tmp_path, table, {}).read_text()
    assert "1 runs: 0 ok, 0 not_converged, 0 infeasible, 1 failed" in text
    assert "Torque ratio per method (plan check): no run has a plan torque ratio" in text


def test_zmp_plot_never_draws_the_no_support_sentinel(tmp_path, monkeypatch):
    from bench import report

    t = np.linspace(0.0, 4.0, 401)
    old = np.full(len(t), 0.03)
    old[200] = -1.0  # an older series: the sentinel at one sample
    new = np.full(len(t), 0.02)
    new[250:253] = np.nan  # a gap: no support
    (tmp_path / "series").mkdir()
    rows = []
    for name, margin in (("old", old), ("new", new)):
        np.savez(tmp_path / "series" / f"{name}.npz", times=t, zmp_margin_m=margin, settle_s=np.float64(1.0))
        rows.append(
            {"clip": "c", "robot": "g1", "method": name, "status": "ok", "error": "", "run_key": name}
            | {"series_path": f"series/{name}.npz", "sim_fell": False}
        )
    for r in rows:
        results.write_row(tmp_path, r)
    table = results.write_tables(tmp_path)
    seen = {}

    def keep(fig, path):
        ax = fig.axes[0]
        seen["ylim"] = ax.get_ylim()
        seen["lines"] = [line.get_ydata() for line in ax.get_lines()]

    monkeypatch.setattr(report, "_save", keep)
    report.plot_zmp_margin(tmp_path, table, tmp_path)
    assert seen["ylim"][0] > -100  # mm: nothing near -1000
    drawn = np.concatenate([np.asarray(y, dtype=float) for y in seen["lines"]])
    assert np.nanmin(drawn) > -100
