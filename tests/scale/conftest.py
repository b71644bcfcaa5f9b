"""Clusters for the executor tests: started by the test session, always stopped by it.

Ray: a head and one separate worker node, each a `ray start --block` process this session starts (1 CPU
each, no dashboard), so tasks run in processes of both. Dask: a LocalCluster of two worker processes.
Both are skipped cleanly when the engine is not installed.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

RAY_START_TIMEOUT_S = 90.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ray_bin() -> str:
    exe = Path(sys.executable).with_name("ray")
    return str(exe) if exe.exists() else (shutil.which("ray") or "ray")


def _stop(proc: subprocess.Popen[bytes]) -> None:
    """Stop a `ray start --block` process and everything it started (its own process group)."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


@pytest.fixture(scope="session")
def ray_cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, object]]:
    """(address, head process, worker process) of a local two-node Ray cluster."""
    ray = pytest.importorskip("ray")
    port = _free_port()
    address = f"127.0.0.1:{port}"
    tmp = tmp_path_factory.mktemp("ray")
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", OPENBLAS_NUM_THREADS="1",
               RAY_DEDUP_LOGS="0")
    common = ["--num-cpus=1", "--disable-usage-stats", "--block"]
    head = subprocess.Popen([_ray_bin(), "start", "--head", f"--port={port}", "--node-ip-address=127.0.0.1",
                             "--include-dashboard=false", "--object-store-memory=100000000",
                             f"--temp-dir={tmp}", *common],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    worker = None
    try:
        deadline = time.monotonic() + RAY_START_TIMEOUT_S
        connected = False
        while time.monotonic() < deadline and head.poll() is None:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=1.0):
                    connected = True
                    break
            except OSError:
                time.sleep(0.5)
        if not connected:
            pytest.skip("the Ray head did not start")
        worker = subprocess.Popen([_ray_bin(), "start", f"--address={address}", "--node-ip-address=127.0.0.1",
                                   "--object-store-memory=100000000", *common],
                                  env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                  start_new_session=True)
        ray.init(address=address, include_dashboard=False, log_to_driver=False, configure_logging=False)
        while len([n for n in ray.nodes() if n["Alive"]]) < 2:
            if time.monotonic() > deadline or worker.poll() is not None:
                pytest.skip("the Ray worker node did not join")
            time.sleep(0.5)
        yield {"address": address, "head": head, "worker": worker}
    finally:
        if ray.is_initialized():
            ray.shutdown()
        if worker is not None:
            _stop(worker)
        _stop(head)


@pytest.fixture(scope="session")
def dask_cluster() -> Iterator[object]:
    """A LocalCluster of two single-threaded worker processes."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    try:
        yield cluster
    finally:
        cluster.close(timeout=30)
