"""Where a campaign's flights run: a local process pool (default), a Ray cluster or a Dask cluster.

Every executor takes a module-level function and a list of work items (batches of flights, plain picklable
data) and yields ``(index, output)`` pairs as the items finish, in completion order. Each flight is
deterministic from its scenario (its seed included), so which worker flies it, and when, never changes a
result: the caller reorders by index.

A worker that dies (killed, out of memory, a crash in native code) costs the item it was running a retry
(``max_retries``, then the item is reported as a ``WorkerLost`` output and the rest go on); it never
stops the run. Interrupting the driver (Ctrl-C) stops the local workers; the Ray and Dask executors cancel
what they submitted. The engines are optional (``pip install '.[cluster]'``); asking for one that is
missing raises ``ExecutorError`` with the command that installs it.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

log = logging.getLogger(__name__)

EXECUTORS = ("local", "ray", "dask")
DEFAULT_MAX_RETRIES = 3  # attempts after the first, per item, when its worker dies
INSTALL_HINT = "pip install 'oflow-landing[cluster]'"

WorkFn = Callable[[Any], Any]


class ExecutorError(RuntimeError):
    """An executor that cannot be used (engine not installed, cluster unreachable)."""


@dataclass(frozen=True)
class WorkerLost:
    """The output of an item whose worker died on every attempt (``attempts`` of them)."""

    attempts: int
    detail: str


class Executor:
    """Runs items through a function somewhere; ``run`` yields (index, output) as items finish."""

    name = "executor"
    workers = 1

    def run(self, fn: WorkFn, items: Sequence[Any]) -> Iterator[tuple[int, Any]]:  # pragma: no cover
        raise NotImplementedError

    def describe(self) -> str:
        """One line for logs and reports."""
        return f"{self.name} ({self.workers} workers)"


def _worker_main(conn: multiprocessing.connection.Connection, fn: WorkFn) -> None:
    """A local worker: receive an item, send (ok, output) back; None ends it. SIGINT is the driver's."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    while True:
        try:
            item = conn.recv()
        except EOFError:
            return
        if item is None:
            return
        try:
            out = (True, fn(item))
        except Exception:  # an item's bug is reported to the driver, the worker lives on
            out = (False, traceback.format_exc())
        conn.send(out)


@dataclass
class _Slot:
    process: Any  # multiprocessing.Process (context-specific class)
    conn: multiprocessing.connection.Connection
    item: int | None = None


class LocalExecutor(Executor):
    """A pool of local processes, one item at a time each, so a dead worker's item is known exactly.

    With one worker the items run in this process (no start-up cost, easy debugging).
    """

    name = "local"

    def __init__(self, workers: int | None = None, max_retries: int = DEFAULT_MAX_RETRIES) -> None:
        self.workers = max(1, workers if workers is not None else (os.cpu_count() or 1))
        self.max_retries = max_retries
        self._slots: list[_Slot] = []

    def pids(self) -> list[int]:
        """The worker processes of the run in progress (none when it runs in this process)."""
        return [s.process.pid for s in list(self._slots) if s.process.pid is not None]

    def run(self, fn: WorkFn, items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        n = min(self.workers, len(items))
        if n <= 1:
            for i, item in enumerate(items):
                yield i, fn(item)
            return
        ctx: Any = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else "spawn")
        queue: deque[int] = deque(range(len(items)))
        attempts = [0] * len(items)
        slots: list[_Slot] = []

        def spawn() -> _Slot:
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker_main, args=(child, fn), daemon=True)
            proc.start()
            child.close()
            return _Slot(proc, parent)

        try:
            slots = self._slots = [spawn() for _ in range(n)]
            busy = 0
            while queue or busy:
                for k, s in enumerate(slots):
                    if s.item is None and queue:
                        idx = queue.popleft()
                        try:
                            if not s.process.is_alive():
                                raise BrokenPipeError
                            s.conn.send(items[idx])
                        except (BrokenPipeError, ConnectionError, OSError):
                            # Died while idle (between items): replace it; the item was not started.
                            log.warning("local worker died while idle (exit code %s); replacing it",
                                        s.process.exitcode)
                            s.process.join(timeout=1.0)
                            s.conn.close()
                            slots[k] = s = spawn()
                            s.conn.send(items[idx])
                        s.item = idx
                        attempts[idx] += 1
                        busy += 1
                waitables: list[Any] = [s.conn for s in slots if s.item is not None]
                waitables += [s.process.sentinel for s in slots if s.item is not None]
                ready = set(multiprocessing.connection.wait(waitables))
                for k, s in enumerate(slots):
                    if s.item is None:
                        continue
                    idx = s.item
                    got: tuple[bool, Any] | None = None
                    if s.conn in ready or s.process.sentinel in ready:
                        try:
                            if s.conn.poll():
                                got = s.conn.recv()
                        except (EOFError, OSError):
                            got = None
                        if got is None and s.process.is_alive():
                            continue  # sentinel not really ready: nothing to do yet
                    else:
                        continue
                    s.item = None
                    busy -= 1
                    if got is not None:
                        ok, out = got
                        if not ok:
                            raise RuntimeError(f"work item {idx} failed in a worker:\n{out}")
                        yield idx, out
                        continue
                    # The worker died with this item: replace it, retry the item (or give it up).
                    code = s.process.exitcode
                    s.process.join(timeout=1.0)
                    s.conn.close()
                    slots[k] = spawn()
                    if attempts[idx] <= self.max_retries:
                        log.warning("local worker died (exit code %s) on item %d; retrying it (attempt %d)",
                                    code, idx, attempts[idx] + 1)
                        queue.appendleft(idx)
                    else:
                        yield idx, WorkerLost(attempts[idx], f"local worker died {attempts[idx]} times "
                                                             f"(last exit code {code})")
        finally:
            for s in slots:
                if s.process.is_alive():
                    if s.item is None:
                        with contextlib.suppress(OSError):
                            s.conn.send(None)
                    else:
                        s.process.terminate()
            for s in slots:
                s.process.join(timeout=2.0)
                if s.process.is_alive():
                    s.process.kill()
                    s.process.join(timeout=2.0)
                s.conn.close()
            self._slots = []


class RayExecutor(Executor):
    """Ray tasks, one per item; Ray re-runs a task whose worker or node died (``max_retries``).

    ``address``: a running cluster (``ray start --head`` prints it, e.g. ``10.0.0.5:6379``), or None for a
    Ray instance started here with ``workers`` CPUs and no dashboard.
    """

    name = "ray"

    def __init__(self, address: str | None, workers: int | None = None,
                 max_retries: int = DEFAULT_MAX_RETRIES) -> None:
        try:
            import ray
        except ImportError:
            raise ExecutorError(f"the Ray executor needs ray: {INSTALL_HINT}") from None
        self._ray = ray
        self.address = address
        self.max_retries = max_retries
        self._owned = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                      "configure_logging": False}
            if address:
                kwargs["address"] = address
            else:
                kwargs["num_cpus"] = max(1, workers if workers is not None else (os.cpu_count() or 1))
            try:
                ray.init(**kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise ExecutorError(f"cannot reach the Ray cluster at {address}: {exc}") from None
            self._owned = True
        self.workers = int(ray.cluster_resources().get("CPU", 1))

    def run(self, fn: WorkFn, items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        ray = self._ray
        remote = ray.remote(num_cpus=1, max_retries=self.max_retries, retry_exceptions=False)(fn)
        refs = {remote.remote(item): i for i, item in enumerate(items)}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    idx = refs[ref]
                    try:
                        out = ray.get(ref)
                    except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                            ray.exceptions.OwnerDiedError, ray.exceptions.ObjectLostError) as exc:
                        out = WorkerLost(self.max_retries + 1, f"ray: {type(exc).__name__}")
                    yield idx, out
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)

    def close(self) -> None:
        """Disconnect (and stop the instance if this executor started it)."""
        if self._owned:
            self._ray.shutdown()
            self._owned = False


class DaskExecutor(Executor):
    """Dask futures, one per item. The scheduler reschedules the tasks of a worker that died
    (``distributed.scheduler.allowed-failures``, 3 by default, then the item is given up).

    ``address``: a running scheduler (``tcp://host:8786``), or None for a LocalCluster of ``workers``
    single-threaded processes started here.
    """

    name = "dask"

    def __init__(self, address: str | None, workers: int | None = None) -> None:
        try:
            import distributed as _distributed
        except ImportError:
            raise ExecutorError(f"the Dask executor needs dask[distributed]: {INSTALL_HINT}") from None
        distributed: Any = _distributed  # untyped library
        self._distributed = distributed
        self.client: Any = None
        self._cluster: Any = None
        try:
            if address:
                self.client = distributed.Client(address, timeout="30s")
            else:
                n = max(1, workers if workers is not None else (os.cpu_count() or 1))
                self._cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                         dashboard_address=None)
                self.client = distributed.Client(self._cluster)
        except (OSError, TimeoutError) as exc:
            raise ExecutorError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        self.workers = max(1, sum(w.get("nthreads", 1)
                                  for w in self.client.scheduler_info()["workers"].values()))

    def run(self, fn: WorkFn, items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        d = self._distributed
        futures = [self.client.submit(fn, item, pure=False) for item in items]
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for fut in d.as_completed(futures):
                idx = index[fut.key]
                try:
                    out = fut.result()
                except d.KilledWorker as exc:
                    out = WorkerLost(-1, f"dask: {exc}")
                yield idx, out
        finally:
            self.client.cancel([f for f in futures if not f.done()])

    def close(self) -> None:
        """Disconnect (and stop the LocalCluster if this executor started it)."""
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None


def make_executor(kind: str, address: str | None = None, workers: int | None = None) -> Executor:
    """The executor of a kind (``local``, ``ray`` or ``dask``)."""
    if kind == "local":
        if address:
            raise ExecutorError("--address is for the ray and dask executors")
        return LocalExecutor(workers)
    if kind == "ray":
        return RayExecutor(address, workers)
    if kind == "dask":
        return DaskExecutor(address, workers)
    raise ExecutorError(f"unknown executor {kind!r} (choose from {', '.join(EXECUTORS)})")


def close_executor(ex: Executor) -> None:
    """Release an executor's cluster connection, if it has one."""
    close = getattr(ex, "close", None)
    if close is not None:
        close()
