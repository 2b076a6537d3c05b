"""A two-node Ray cluster on this machine's loopback, as the README's recipe starts it: `ray start
--head` on 127.0.0.2 plus a second `ray start --address` on 127.0.0.3, each with its own CPU count.
Used by the Ray tests and `benchmarks/ray_vs_local.py`. Ray maps 127.0.0.1 itself to the machine's
network address, hence the other loopback addresses."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

HEAD, NODE = "127.0.0.2", "127.0.0.3"
RAY = Path(sys.executable).with_name("ray")
START_TIMEOUT_S = 180


def free_port(host: str = HEAD) -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def start_node(args: list[str], log: Path, cpus: int) -> subprocess.Popen:
    """`ray start --block` with `args`; returns once the node says it runs (its log is `log`)."""
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    proc = subprocess.Popen([str(RAY), "start", "--block", f"--num-cpus={cpus}", *args], stdout=log.open("w"),
                            stderr=subprocess.STDOUT, env=env)  # fmt: skip
    deadline = time.monotonic() + START_TIMEOUT_S
    while "Ray runtime started" not in log.read_text():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError(f"ray start failed: {log.read_text()[-2000:]}")
        time.sleep(0.5)
    return proc


def stop_node(proc: subprocess.Popen) -> None:
    proc.terminate()  # SIGTERM: `ray start --block` drains and stops what it started
    try:
        proc.wait(60)
    except subprocess.TimeoutExpired:
        proc.kill()


@contextmanager
def two_nodes(logs: Path, head_cpus: int = 1, node_cpus: int = 1) -> Iterator[str]:
    """Start the head and a second node; yield the cluster address; stop both."""
    logs.mkdir(parents=True, exist_ok=True)
    port = free_port()
    head = start_node(["--head", f"--node-ip-address={HEAD}", f"--port={port}", "--include-dashboard=false",
                       "--disable-usage-stats"], logs / "head.log", head_cpus)  # fmt: skip
    address = f"{HEAD}:{port}"
    try:
        node = start_node([f"--address={address}", f"--node-ip-address={NODE}"], logs / "node.log", node_cpus)
    except Exception:
        stop_node(head)
        raise
    try:
        yield address
    finally:
        for proc in (node, head):
            stop_node(proc)
        forget(address)


def forget(address: str) -> None:
    """`ray start --head` leaves its address in Ray's temp folder, where a later plain ray.init()
    takes it for a running cluster: remove it once that cluster is gone."""
    current = Path(tempfile.gettempdir()) / "ray" / "ray_current_cluster"
    if current.is_file() and current.read_text().strip() == address:
        current.unlink()
