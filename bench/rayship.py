"""What a Ray task needs brought to it and taken back, so that a cluster needs no shared file system.

Inputs: the job's clip, its ASF skeleton and an external motion file travel as bytes (one object
in Ray's store per file, put once per run). On the worker's node a file whose path exists with the
same sha256 is used where it is; otherwise the bytes are written into a node-local folder keyed by
their hash and the job is pointed there.

Outputs: the task runs with a node-local run folder; the files it writes there (motion, rerun
recording, time series) come back as bytes with the row, and the driver writes them under the real
`--out` folder (atomically: temporary name, then rename).

Code and robots are not shipped: every node runs the same mimicbench install. `check_nodes` asks
each node for its code version and robot fingerprints before the first job and refuses a cluster
whose nodes disagree with the driver (one clear error naming the node).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from bench.errors import BadInput
from bench.jobs import Job

_INPUT_FIELDS = ("clip_path", "asf", "motion_file")
_LOCAL_ROOT = Path(tempfile.gettempdir()) / "mimicbench-ray"


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def input_files(job: Job) -> list[str]:
    """The files a job reads (paths as the driver sees them)."""
    return [getattr(job, f) for f in _INPUT_FIELDS if getattr(job, f)]


def materialise(job: Job, inputs: dict[str, tuple[str, bytes]], root: Path = _LOCAL_ROOT) -> Job:
    """The job with each input path pointing at a file with the driver's bytes on this node.
    `inputs`: {driver path: (sha256, bytes)}. An ASF keeps its name beside its AMC (the reader
    finds the skeleton by name), so all of a job's files go in one folder."""
    changes = {}
    missing = {f: getattr(job, f) for f in _INPUT_FIELDS if getattr(job, f) and not _same(getattr(job, f), inputs)}
    if not missing:
        return job
    folder = root / sha256_bytes("".join(inputs[p][0] for p in sorted(missing.values())).encode())[:16]
    folder.mkdir(parents=True, exist_ok=True)
    for field, path in missing.items():
        target = folder / Path(path).name
        if not (target.is_file() and _sha_file(target) == inputs[path][0]):
            tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
            tmp.write_bytes(inputs[path][1])
            os.replace(tmp, target)
        changes[field] = str(target)
    return dataclasses.replace(job, **changes)


def _same(path: str, inputs: dict[str, tuple[str, bytes]]) -> bool:
    p = Path(path)
    return p.is_file() and _sha_file(p) == inputs[path][0]


def _sha_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def run_shipped(safe_execute, execute, job: Job, inputs: dict[str, tuple[str, bytes]]) -> tuple[dict, dict[str, bytes]]:
    """On the worker: materialise the inputs, run the job in a node-local run folder, return the
    row and the files it wrote ({path relative to the run folder: bytes})."""
    if hasattr(inputs, "resolve"):  # object refs from the driver
        import ray

        inputs = inputs.resolve(ray)
    local = Path(tempfile.mkdtemp(prefix="run-", dir=_ensure(_LOCAL_ROOT)))
    try:
        here = dataclasses.replace(materialise(job, inputs), out_dir=str(local))
        row = safe_execute(execute, here)
        outputs = {p.relative_to(local).as_posix(): p.read_bytes() for p in sorted(local.rglob("*")) if p.is_file()}
        return row, outputs
    finally:
        shutil.rmtree(local, ignore_errors=True)


def _ensure(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def write_outputs(out_dir: str | Path, outputs: dict[str, bytes]) -> None:
    """On the driver: the task's files under the real run folder (never outside it)."""
    out = Path(out_dir).resolve()
    for rel, data in outputs.items():
        target = (out / rel).resolve()
        if out not in target.parents:
            raise BadInput(f"a Ray task returned a file outside the run folder: {rel!r}", out)
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(f".{target.name}.{os.getpid()}.partial")
        tmp.write_bytes(data)
        os.replace(tmp, target)


def node_identity(robots: list[str]) -> dict[str, Any]:
    """What a node must agree on with the driver: the code version and each robot's fingerprint."""
    from bench.jobs import code_version, robot_fingerprint

    return {"code_version": code_version(), "robots": {r: robot_fingerprint(r) for r in robots}}


def check_nodes(ray, robots: list[str]) -> int:
    """Ask every alive node of the cluster for its identity; BadInput on the first that differs
    from the driver's. Returns the number of nodes checked."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    mine = node_identity(robots)
    ask = ray.remote(num_cpus=0, max_retries=0)(node_identity)
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    refs = {
        n["NodeID"]: ask.options(scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)).remote(
            robots
        )
        for n in nodes
    }
    for node_id, ref in refs.items():
        theirs = ray.get(ref, timeout=120)
        if theirs != mine:
            what = "code version" if theirs["code_version"] != mine["code_version"] else "robot files"
            raise BadInput(
                f"Ray node {node_id[:12]} has another {what} than this machine "
                f"({theirs['code_version']} vs {mine['code_version']}): every node needs the same mimicbench "
                "install (code and robots/); clips and outputs travel with the jobs"
            )
    return len(refs)
