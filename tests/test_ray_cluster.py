"""The Ray backend on a real two-node cluster started on this machine (`ray start --head` plus a
second `ray start --address`, one CPU each, on loopback addresses): the rows equal the local
backend's, the files a job writes reach the driver's run folder, both nodes work; and the pieces
that make a shared file system unnecessary, alone."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
import test_runner_fakes
from test_runner_fakes import fake_execute_files, register_fake_method

from bench import raycluster, rayship, runner
from bench.errors import BadInput
from bench.jobs import Job
from bench.suite import load_suite, resolve_clips


@pytest.fixture(scope="module")
def two_nodes(tmp_path_factory):
    pytest.importorskip("ray")
    with raycluster.two_nodes(tmp_path_factory.mktemp("ray")) as address:
        yield address


def _jobs(tmp_path: Path, n: int) -> list[Job]:
    folder = tmp_path / "clips"
    folder.mkdir()
    for i in range(n):
        (folder / f"ok_{i}.bvh").write_text(f"HIERARCHY fake {i}\n")
    suite_file = tmp_path / "suite.toml"
    suite_file.write_text(f'clips = ["{folder}"]\nrobots = ["g1"]\ntimeout_s = 120\n[methods.fake]\n')
    suite = load_suite(suite_file)
    jobs, _ = runner.expand_jobs(suite, resolve_clips(suite, []), tmp_path / "out", version="test")
    return jobs


def test_two_node_cluster_rows_equal_local_and_files_reach_the_driver(tmp_path, two_nodes, monkeypatch):
    import ray

    register_fake_method()
    monkeypatch.setenv("FAKE_SLEEP_S", "1.5")  # long enough that both nodes get work, on a loaded machine too
    jobs = _jobs(tmp_path, 6)
    local: dict[str, dict] = {}
    runner.run_jobs(jobs, lambda j, r: local.setdefault(j.run_key, r), execute=fake_execute_files, workers=2)
    for j in jobs:
        (Path(j.out_dir) / local[j.run_key]["motion_path"]).unlink()
    remote: dict[str, dict] = {}
    ray.cloudpickle.register_pickle_by_value(test_runner_fakes)  # the cluster's workers cannot import tests/
    try:
        runner.run_jobs(jobs, lambda j, r: remote.setdefault(j.run_key, r), execute=fake_execute_files,
                        backend="ray", ray_address=two_nodes)  # fmt: skip
    finally:
        ray.cloudpickle.unregister_pickle_by_value(test_runner_fakes)
    assert not ray.is_initialized()  # the runner joined the cluster and left it
    skip = {"wall_time_s", "worker", "finished_at", "node"}
    for j in jobs:
        assert {k: v for k, v in remote[j.run_key].items() if k not in skip} == {
            k: v for k, v in local[j.run_key].items() if k not in skip
        }
        written = Path(j.out_dir) / remote[j.run_key]["motion_path"]
        assert written.read_text() == hashlib.sha256(Path(j.clip_path).read_bytes()).hexdigest()
    assert len({r["node"] for r in remote.values()}) == 2


def test_inputs_missing_on_a_node_are_written_there_from_the_driver_bytes(tmp_path):
    amc, asf = b"AMC bytes", b"ASF bytes"
    job = Job("01_01", "/nowhere/01_01.amc", "g1", "alm", "alm", (), {}, "k", "/out", 60, asf="/nowhere/01.asf")
    inputs = {
        "/nowhere/01_01.amc": (rayship.sha256_bytes(amc), amc),
        "/nowhere/01.asf": (rayship.sha256_bytes(asf), asf),
    }
    here = rayship.materialise(job, inputs, root=tmp_path)
    assert Path(here.clip_path).read_bytes() == amc and Path(here.asf).read_bytes() == asf
    assert Path(here.clip_path).parent == Path(here.asf).parent  # the skeleton stays beside its clip
    assert (Path(here.clip_path).name, Path(here.asf).name) == ("01_01.amc", "01.asf")
    present = tmp_path / "present.bvh"
    present.write_bytes(b"BVH")
    same = Job("p", str(present), "g1", "alm", "alm", (), {}, "k", "/out", 60)
    assert rayship.materialise(same, {str(present): (rayship.sha256_bytes(b"BVH"), b"BVH")}, root=tmp_path) == same
    changed = {str(present): (rayship.sha256_bytes(b"other"), b"other")}  # same path, other bytes: shipped
    assert Path(rayship.materialise(same, changed, root=tmp_path).clip_path).read_bytes() == b"other"


def test_outputs_stay_under_the_run_folder(tmp_path):
    rayship.write_outputs(tmp_path, {"rrd/a.rrd": b"x"})
    assert (tmp_path / "rrd" / "a.rrd").read_bytes() == b"x"
    with pytest.raises(BadInput, match="outside the run folder"):
        rayship.write_outputs(tmp_path / "out", {"../escape": b"x"})
