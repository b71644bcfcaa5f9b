"""Drive MAVProxy (pymavlink's ground station) non-interactively: commands on its stdin, lines from its stdout.

MAVProxy runs as a child process with ``--master udpout:127.0.0.1:PORT`` (it speaks first, the mock answers),
``--no-state`` (no logs written), ``--non-interactive`` is *not* used because it stops MAVProxy reading
stdin; instead stdin is a pipe and commands are written one per line. Only the text modules a ground station
needs are loaded (param, wp, arm, mode, cmdlong, misc, ftp: no GUI, no wxPython). ``HOME`` points at a
temporary directory so no user ``.mavinit.scr`` is read. Every wait is bounded; ``stop`` sends ``exit`` and
kills the process if it has not ended within a few seconds.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import re
import shutil
import sys
import time
from pathlib import Path

MODULES = "param,wp,arm,mode,cmdlong,misc,ftp"
_PROMPTS = re.compile(r"^(?:[A-Za-z0-9_]+> )+")  # one or more prompts at the start of a printed line


def mavproxy_command() -> list[str]:
    """How to start MAVProxy from this interpreter's environment (the script, else the module)."""
    script = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent))
    if script is not None:
        return [sys.executable, script]
    return [sys.executable, "-m", "MAVProxy.mavproxy"]


class MavProxy:
    """One MAVProxy process; ``lines`` holds (monotonic time, text) of everything it printed."""

    def __init__(self) -> None:
        self.proc: asyncio.subprocess.Process | None = None
        self.lines: list[tuple[float, str]] = []
        self._reader: asyncio.Task[None] | None = None

    async def start(self, port: int, home: Path) -> None:
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "HOME": str(home), "MAVLINK20": "1"}
        self.proc = await asyncio.create_subprocess_exec(
            *mavproxy_command(), f"--master=udpout:127.0.0.1:{port}", "--no-state",
            f"--default-modules={MODULES}", stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.STDOUT, cwd=str(home), env=env)
        self._reader = asyncio.create_task(self._read())

    async def _read(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        while True:
            raw = await self.proc.stdout.readline()
            if not raw:
                return
            # MAVProxy prints its prompt ("MAV> ", "LOITER> ") before the text on the same line when the two
            # interleave (under load): the prompts are stripped, so that "^ARMED" finds "LOITER> ARMED".
            text = raw.decode("utf-8", "replace").rstrip("\n")
            self.lines.append((time.monotonic(), _PROMPTS.sub("", text)))

    def send(self, command: str) -> float:
        """Type one command; returns the time it was sent (for ``expect(after=...)``)."""
        assert self.proc is not None and self.proc.stdin is not None
        t = time.monotonic()
        self.proc.stdin.write((command + "\n").encode())
        return t

    async def expect(self, pattern: str, timeout_s: float, after: float = 0.0) -> re.Match[str]:
        """The first printed line (at or after ``after``) matching ``pattern``; TimeoutError otherwise."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while True:
            for t, line in self.lines:
                if t >= after and (m := rx.search(line)):
                    return m
            if time.monotonic() > deadline:
                tail = "\n".join(line for _, line in self.lines[-15:])
                raise TimeoutError(f"MAVProxy printed no line matching {pattern!r} within {timeout_s} s; "
                                   f"last lines:\n{tail}")
            await asyncio.sleep(0.02)

    async def stop(self) -> None:
        if self.proc is None:
            return
        if self.proc.returncode is None:
            with contextlib.suppress(BrokenPipeError, ConnectionResetError):
                self.send("exit")
            try:
                await asyncio.wait_for(self.proc.wait(), 5.0)
            except TimeoutError:
                self.proc.kill()
                await self.proc.wait()
        if self._reader is not None:
            with contextlib.suppress(asyncio.CancelledError):
                await asyncio.wait_for(self._reader, 2.0)
