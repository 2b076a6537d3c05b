"""The real pipeline on a small suite: a short real clip on g1, kinematic beside GMR's output for
it (an `external` entry). Local run, a second local run (determinism), a Ray run (same rows); and
the Ray backend's failure isolation with stand-in jobs (one local Ray with 2 CPUs for both)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest
from conftest import gmr_dir

from bench.cli import main
from bench.results import is_timing

CLIP = "bandai2_wave_right_hand_normal_001"  # 6 s at 30 fps, the shortest public clip
PEERS = gmr_dir()


def _have_pipeline() -> bool:
    try:
        import bench.pipeline  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.fixture(scope="module")
def suite(clips_dir, tmp_path_factory) -> Path:
    if not (PEERS / f"{CLIP}.pkl").is_file():
        pytest.skip("the shared GMR outputs are not here")
    path = tmp_path_factory.mktemp("suite") / "small.toml"
    path.write_text(
        f'clips = ["{clips_dir / (CLIP + ".bvh")}"]\nrobots = ["g1"]\ntimeout_s = 300\n'
        f'[methods.kinematic]\n[replay]\nhold_s = 0.5\n[[external]]\nlabel = "gmr"\nfolder = "{PEERS}"\n'
    )
    return path


@pytest.fixture(scope="module", autouse=True)
def _stable_code_version():
    # helpers edit the tree while tests run: pin the code part of the run keys for this module
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MIMICBENCH_CODE_VERSION", "e2e-test")
        yield


def _run(suite: Path, out: Path, *extra: str) -> pd.DataFrame:
    assert main(["run", "--suite", str(suite), "--out", str(out), "--workers", "2", *extra]) == 0
    return pd.read_parquet(out / "runs.parquet")


@pytest.fixture(scope="module")
def first(suite, tmp_path_factory) -> tuple[Path, pd.DataFrame]:
    out = tmp_path_factory.mktemp("first")
    return out, _run(suite, out)


def _metrics(df: pd.DataFrame) -> list[dict]:
    keep = [c for c in df.columns if not is_timing(c)]
    rows = df[keep].sort_values(["clip", "robot", "method"]).to_dict("records")
    return [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in rows]


def test_small_suite_rows_files_and_table(first, capsys):
    out, df = first
    assert sorted(df["method"]) == ["gmr", "kinematic"] and set(df["clip"]) == {CLIP}
    gmr = df[df["method"] == "gmr"].iloc[0]
    assert gmr["status"] == "ok", gmr["error"]
    if _have_pipeline():
        kin = df[df["method"] == "kinematic"].iloc[0]
        assert kin["status"] in ("ok", "infeasible", "not_converged"), kin["error"]
    for _, row in df[df["status"] != "failed"].iterrows():
        assert row["plan_max_torque_ratio"] > 0 and row["sim_sim_time_s"] > 0
        assert isinstance(row["sim_fell"], bool | type(pd.NA)) or row["sim_fell"] in (True, False)
        for col in ("motion_path", "rrd_path", "series_path"):
            assert (out / row[col]).is_file(), col
        assert 0.9 < row["time_stretch"] < 1.1  # GMR and kinematic keep the clip's timing
    meta = json.loads((out / "meta.json").read_text())
    assert meta["suite"]["external"][0]["label"] == "gmr" and meta["machine"]["cores"] >= 1
    assert meta["versions"]["mujoco"] and "commit" in meta["git"]
    summary = (out / "summary.md").read_text()
    assert "| gmr | 1 |" in summary and (out / "plots" / "torque_ratio_by_method.png").is_file()
    capsys.readouterr()
    assert main(["compare", str(out), "--format", "json"]) == 0
    groups = json.loads(capsys.readouterr().out)["groups"]
    assert [g["method"] for g in groups] == ["kinematic", "gmr"]  # the label beside the built-in method


def _differences(a: list[dict], b: list[dict]) -> list[str]:
    return [
        f"{ra['method']}.{k}: {ra.get(k)!r} != {rb.get(k)!r}"
        for ra, rb in zip(a, b, strict=True)
        for k in sorted(set(ra) | set(rb))
        if ra.get(k) != rb.get(k)
    ]


def test_same_suite_twice_gives_identical_metrics(first, suite, tmp_path):
    _, df = first
    again = _run(suite, tmp_path / "again")
    assert len(again) == len(df)
    assert _differences(_metrics(again), _metrics(df)) == []


@pytest.fixture(scope="module")
def ray_cluster():
    """One local Ray with 2 CPUs for both Ray tests (the runner uses a Ray already started)."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


def test_ray_backend_gives_the_same_rows(first, suite, tmp_path, ray_cluster):
    _, df = first
    ray_df = _run(suite, tmp_path / "ray", "--backend", "ray")
    assert len(ray_df) == len(df)
    assert _differences(_metrics(ray_df), _metrics(df)) == []


def test_ray_backend_isolates_failures_like_local(tmp_path, ray_cluster):
    """Stand-in jobs: the same rows on both backends, a raising job and a hung one (timeout)."""
    import test_runner_fakes
    from test_runner_fakes import fake_execute, register_fake_method

    from bench import runner
    from bench.suite import load_suite, resolve_clips

    register_fake_method()
    clips = tmp_path / "clips"
    clips.mkdir()
    for name in ("ok_a", "ok_b", "raise_c", "hang_d"):
        (clips / f"{name}.bvh").write_text(f"HIERARCHY {name}\n")
    (tmp_path / "s.toml").write_text('clips = ["clips"]\nrobots = ["g1"]\ntimeout_s = 3\nmethods = ["fake"]\n')
    suite = load_suite(tmp_path / "s.toml")
    jobs, _ = runner.expand_jobs(suite, resolve_clips(suite, []), tmp_path / "out", version="t")
    local, remote = {}, {}
    runner.run_jobs(jobs, lambda j, r: local.setdefault(j.run_key, r), execute=fake_execute, workers=2)
    ray_cluster.cloudpickle.register_pickle_by_value(test_runner_fakes)  # Ray workers cannot import tests/
    try:
        runner.run_jobs(
            jobs, lambda j, r: remote.setdefault(j.run_key, r), execute=fake_execute, workers=2, backend="ray"
        )
    finally:
        ray_cluster.cloudpickle.unregister_pickle_by_value(test_runner_fakes)
    assert ray_cluster.is_initialized()  # a Ray the runner did not start is left running
    assert set(local) == set(remote) == {j.run_key for j in jobs}
    strip = lambda row: {k: v for k, v in row.items() if not is_timing(k)}  # noqa: E731
    for key in local:
        lo, re = strip(local[key]), strip(remote[key])
        if lo["clip"].startswith("hang"):  # both time out, each in its backend's words
            assert lo["status"] == re["status"] == "failed" and "timed out after 3 s" in re["error"]
            continue
        assert lo == re
    assert [remote[j.run_key]["status"] for j in jobs if j.clip.startswith(("raise", "hang"))] == ["failed"] * 2
