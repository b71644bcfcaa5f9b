"""The same campaign on the local pool, on Ray and on Dask gives identical results flight by flight; a worker
killed mid-campaign costs its flights a retry, not the campaign."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest

from offboard.sim.campaign import FlightSpec, expand, load_campaign, resolve_laws, run_campaign
from offboard.sim.executors import LocalExecutor, WorkerLost
from offboard.sim.results_store import read_rows
from tests.scale.helpers import result_columns, write_campaign

KILL_TIMEOUT_S = 60.0


def _flights(tmp_path: Path, seeds: int = 2, sites: int = 3) -> list[FlightSpec]:
    spec = load_campaign(write_campaign(tmp_path, seeds=seeds, sites=sites, hover=(0.5, 0.52)))
    return expand(spec, resolve_laws(spec.laws))


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[FlightSpec], dict[str, tuple[object, ...]]]:
    """The campaign flown serially in this process: what every executor must reproduce."""
    tmp = tmp_path_factory.mktemp("ref")
    flights = _flights(tmp, seeds=3)
    out = tmp / "serial.csv"
    run_campaign(flights, LocalExecutor(1), out, progress=False)
    return flights, result_columns(out)


@pytest.fixture(scope="module")
def long_reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[FlightSpec], dict[str, tuple[object, ...]]]:
    """A longer campaign (120 flights) for the kill tests: a compiled flight takes a few milliseconds, so a
    short campaign on a warm cluster can end before the killer sees a task running; 120 give it ~0.5 s of
    tasks in flight (measured on the 2-core VM: 14 sightings of a running task on the worker node, 0 with 18
    flights when the workers were warm)."""
    tmp = tmp_path_factory.mktemp("longref")
    flights = _flights(tmp, seeds=20)
    out = tmp / "serial.csv"
    run_campaign(flights, LocalExecutor(1), out, progress=False)
    return flights, result_columns(out)


class _Killer(threading.Thread):
    killed: int | None = None


def _kill_when_started(pids, written: Path, sig: int = signal.SIGKILL) -> _Killer:
    """A thread that kills one of the pids (a callable giving them) once the first rows are written;
    ``killed`` is the pid it killed."""
    def run() -> None:
        deadline = time.monotonic() + KILL_TIMEOUT_S
        while time.monotonic() < deadline:
            if written.exists() and written.stat().st_size > 0 and len(written.read_text().splitlines()) >= 2:
                candidates = pids()
                if candidates:
                    os.kill(candidates[0], sig)
                    t.killed = candidates[0]
                    return
            time.sleep(0.01)
    t = _Killer(target=run, daemon=True)
    t.start()
    return t


def test_that_the_local_pool_gives_the_serial_results_flight_by_flight(tmp_path: Path, reference):
    flights, expected = reference
    out = tmp_path / "pool.csv"
    assert run_campaign(flights, LocalExecutor(2), out, batch_size=2, progress=False) == (0, len(flights))
    assert result_columns(out) == expected
    assert len({r["worker"] for r in read_rows(out)}) == 2


def test_that_a_local_worker_killed_mid_campaign_costs_a_retry_not_the_campaign(tmp_path: Path, long_reference, caplog):
    flights, expected = long_reference
    out = tmp_path / "killed.csv"
    ex = LocalExecutor(2)
    killer = _kill_when_started(ex.pids, out)  # the pool's own processes, not a cluster fixture's
    run_campaign(flights, ex, out, batch_size=1, progress=False)
    killer.join(timeout=5)
    assert killer.killed is not None
    assert "exit code -9" in caplog.text  # it was killed (busy: its item retried; idle: replaced)
    assert result_columns(out) == expected  # every flight, once, and the same numbers


def test_that_a_worker_dying_on_every_attempt_gives_up_its_item_only():
    results = dict(LocalExecutor(2, max_retries=1).run(_die_on_three, [1, 2, 3, 4]))  # index → output
    assert results[0] == 1 and results[1] == 2 and results[3] == 4
    assert isinstance(results[2], WorkerLost) and results[2].attempts == 2


def _die_on_three(x: int) -> int:
    if x == 3:
        os._exit(3)
    return x


@pytest.mark.slow
def test_that_ray_gives_the_local_results_flight_by_flight(tmp_path: Path, reference, ray_cluster):
    from offboard.sim.executors import RayExecutor

    flights, expected = reference
    ex = RayExecutor(str(ray_cluster["address"]))
    try:
        out = tmp_path / "ray.csv"
        run_campaign(flights, ex, out, batch_size=2, progress=False)
    finally:
        ex.close()
    assert result_columns(out) == expected
    assert len({r["worker"] for r in read_rows(out)}) >= 2  # the head's and the worker node's processes


@pytest.mark.slow
def test_that_a_ray_worker_killed_mid_campaign_is_retried(tmp_path: Path, long_reference, ray_cluster):
    from offboard.sim.executors import RayExecutor

    flights, expected = long_reference
    out = tmp_path / "ray_killed.csv"
    ex = RayExecutor(str(ray_cluster["address"]))

    def task_pids() -> list[int]:
        return _descendants_named(int(ray_cluster["worker"].pid), "fly_batch")  # type: ignore[attr-defined]

    try:
        killer = _kill_when_started(task_pids, out)
        run_campaign(flights, ex, out, batch_size=1, progress=False)
        killer.join(timeout=5)
    finally:
        ex.close()
    assert killer.killed is not None
    assert result_columns(out) == expected


@pytest.mark.slow
def test_that_dask_gives_the_local_results_flight_by_flight(tmp_path: Path, reference, dask_cluster):
    from offboard.sim.executors import DaskExecutor

    flights, expected = reference
    ex = DaskExecutor(dask_cluster.scheduler_address)  # type: ignore[attr-defined]
    try:
        out = tmp_path / "dask.csv"
        run_campaign(flights, ex, out, batch_size=2, progress=False)
    finally:
        ex.close()
    assert result_columns(out) == expected
    assert len({r["worker"] for r in read_rows(out)}) == 2


@pytest.mark.slow
def test_that_a_dask_worker_killed_mid_campaign_is_rescheduled(tmp_path: Path, long_reference, dask_cluster):
    from offboard.sim.executors import DaskExecutor

    flights, expected = long_reference
    ex = DaskExecutor(dask_cluster.scheduler_address)  # type: ignore[attr-defined]

    def worker_pids() -> list[int]:
        info = ex.client.run(os.getpid)  # worker address → pid of the worker process (the nanny restarts it)
        return sorted(int(p) for p in info.values())

    out = tmp_path / "dask_killed.csv"
    try:
        killer = _kill_when_started(worker_pids, out)
        run_campaign(flights, ex, out, batch_size=1, progress=False)
        killer.join(timeout=5)
    finally:
        ex.close()
    assert killer.killed is not None
    assert result_columns(out) == expected


def _descendants_named(root: int, needle: str) -> list[int]:
    """Pids of the processes under ``root`` whose command line contains ``needle`` (Linux /proc)."""
    children: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(d.name))
    out, todo = [], [root]
    while todo:
        pid = todo.pop()
        for c in children.get(pid, []):
            todo.append(c)
            try:
                cmd = Path(f"/proc/{c}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if needle in cmd:
                out.append(c)
    return out


def test_that_a_local_worker_killed_between_items_is_replaced():
    ex = LocalExecutor(2)
    it = ex.run(_slow_identity, list(range(8)))
    got = [next(it)]
    os.kill(ex.pids()[0], signal.SIGKILL)  # whichever it is, idle or busy: both must be survivable
    time.sleep(0.3)  # let the kill land while the driver is not waiting
    got.extend(it)
    assert sorted(i for i, _ in got) == list(range(8)) and all(i == out for i, out in got)


def _slow_identity(x: int) -> int:
    time.sleep(0.05)
    return x
