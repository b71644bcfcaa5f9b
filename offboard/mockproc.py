"""The bundled mock autopilot as a child process, for ``offboard demo`` and the integration tests.

``MockProcess`` starts ``python -m sitl_mock.cli`` on loopback with its MAVLink link on a port of the OS's
choice (``udpin://127.0.0.1:0``, read back from its first line), its camera stream sent to a given UDP
port, and its ground-truth report and tlog in given files; it is stopped with SIGINT (the mock then writes
its report) and killed if it does not exit within ``STOP_TIMEOUT_S``. Used as an async context manager, it
leaves no process behind, whatever happens inside.

This module runs the mock as a program; it does not import it (offboard never imports sitl_mock).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import re
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

START_TIMEOUT_S = 20.0
STOP_TIMEOUT_S = 10.0
_PORT_RE = re.compile(r"udpin://[^:\s]+:(\d+)")


class MockProcessError(RuntimeError):
    """The mock did not start (its stderr is in the message) or did not say which port it bound."""


class MockProcess:
    """``sitl-mock`` in a child process; ``port`` is its MAVLink UDP port once started."""

    def __init__(self, scenario: Path | None, camera_port: int | None, report: Path | None = None,
                 tlog: Path | None = None, spawn: str = "air", speed: float = 1.0,
                 params: dict[str, float] | None = None, extra_args: Sequence[str] = ()) -> None:
        args = ["-m", "sitl_mock.cli", "--mavlink", "udpin://127.0.0.1:0", "--spawn", spawn, "--speed", f"{speed:g}"]
        if scenario is not None:
            args += ["--scenario", str(scenario)]
        if camera_port is not None:
            args += ["--camera-udp", f"127.0.0.1:{camera_port}"]
        if report is not None:
            args += ["--report", str(report)]
        if tlog is not None:
            args += ["--tlog", str(tlog)]
        for name, value in (params or {}).items():
            args += ["--param", f"{name}={value:g}"]
        self.args = [*args, *extra_args]
        self.report_path = report
        self.port: int | None = None
        self.returncode: int | None = None
        self._proc: asyncio.subprocess.Process | None = None
        self._stderr: list[str] = []
        self._drain: asyncio.Task[None] | None = None

    async def start(self) -> int:
        """Start the mock and return its MAVLink port (MockProcessError if it does not come up)."""
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
        self._proc = await asyncio.create_subprocess_exec(
            sys.executable, *self.args, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
            stdin=asyncio.subprocess.DEVNULL, env=env)
        assert self._proc.stdout is not None
        try:
            line = await asyncio.wait_for(self._proc.stdout.readline(), START_TIMEOUT_S)
        except TimeoutError:
            await self.stop()
            raise MockProcessError(f"the mock did not start within {START_TIMEOUT_S:g} s") from None
        m = _PORT_RE.search(line.decode(errors="replace"))
        if m is None:
            err = b""
            if self._proc.stderr is not None:
                with contextlib.suppress(TimeoutError):
                    err = await asyncio.wait_for(self._proc.stderr.read(), 2.0)
            await self.stop()
            raise MockProcessError(f"the mock did not start: {(line + err).decode(errors='replace').strip()}")
        self.port = int(m.group(1))
        self._drain = asyncio.create_task(self._drain_output())
        log.info("mock started (pid %d, MAVLink udp port %d)", self._proc.pid, self.port)
        return self.port

    async def _drain_output(self) -> None:
        assert self._proc is not None and self._proc.stdout is not None and self._proc.stderr is not None

        async def pump(stream: asyncio.StreamReader, keep: bool) -> None:
            async for raw in stream:
                text = raw.decode(errors="replace").rstrip()
                if keep:
                    self._stderr.append(text)
                log.debug("mock: %s", text)

        await asyncio.gather(pump(self._proc.stdout, False), pump(self._proc.stderr, True))

    async def stop(self) -> int | None:
        """SIGINT, wait, then SIGKILL; returns the exit code. Idempotent."""
        proc = self._proc
        if proc is None:
            return self.returncode
        if proc.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGINT)
            try:
                await asyncio.wait_for(proc.wait(), STOP_TIMEOUT_S)
            except TimeoutError:
                log.warning("the mock did not stop within %g s: killed", STOP_TIMEOUT_S)
                with contextlib.suppress(ProcessLookupError):
                    proc.kill()
                await proc.wait()
        if self._drain is not None:
            with contextlib.suppress(TimeoutError, asyncio.CancelledError):
                await asyncio.wait_for(self._drain, 2.0)
        self.returncode = proc.returncode
        self._proc = None
        return self.returncode

    @property
    def stderr_lines(self) -> list[str]:
        """What the mock wrote to stderr so far."""
        return list(self._stderr)

    def results(self) -> list[dict[str, Any]]:
        """The mock's ground-truth landing results (its --report), [] if none were written."""
        if self.report_path is None or not self.report_path.exists():
            return []
        data = json.loads(self.report_path.read_text(encoding="utf-8"))
        return list(data) if isinstance(data, list) else []

    async def __aenter__(self) -> MockProcess:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await asyncio.shield(self.stop())
