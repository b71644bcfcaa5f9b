"""The setpoint stream and the watchdog: the client's two safety nets around the control loop.

``SetpointStream`` is an asyncio task of our own that sends the latest attitude/thrust setpoint at a fixed
rate (50 Hz default) and at once when a new one is set, so the autopilot sees a steady stream whatever the
camera's frame rate. It refuses — raising ``SetpointRefusedError``, never sending — a setpoint with a non-finite
value, a thrust outside 0..1 or a tilt beyond the limit: the last good one keeps being sent, and the caller
decides what to do.

``Watchdog`` is a thread (it does not depend on the asyncio loop): MAVSDK re-sends the last setpoint from
its own thread even when Python's loop hangs, so PX4's offboard-loss failsafe never fires for a hung client.
The control loop ``kick()``s it on every iteration; when no kick comes for ``timeout_s`` (the loop is
blocked, or dead), the watchdog calls its ``on_fire`` (the landing task passes one that switches the
autopilot to Land or Hold through MAVSDK's blocking API) once, and logs why.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import sys
import threading
import time
import traceback
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

from offboard.setpoint import AttitudeSetpoint

log = logging.getLogger(__name__)

TILT_TOLERANCE_DEG = 0.5  # rounding of the conversion's own limit
WATCHDOG_PERIOD_S = 0.01  # how often the watchdog looks


class SetpointRefusedError(ValueError):
    """A setpoint that must not reach the autopilot; the message says which value and the limit."""


def check_setpoint(sp: AttitudeSetpoint, max_tilt_deg: float) -> None:
    """Raise SetpointRefusedError for a non-finite value, a thrust outside 0..1 or a tilt beyond ``max_tilt_deg``."""
    values = (*sp.q_wxyz, sp.roll_deg, sp.pitch_deg, sp.yaw_deg, sp.thrust)
    if not all(math.isfinite(v) for v in values):
        raise SetpointRefusedError(f"non-finite setpoint: {sp}")
    if not 0.0 <= sp.thrust <= 1.0:
        raise SetpointRefusedError(f"thrust {sp.thrust} outside 0..1")
    w, x, y, z = sp.q_wxyz
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if abs(n - 1.0) > 1e-3:
        raise SetpointRefusedError(f"attitude quaternion of norm {n:.4f}")
    # Tilt = angle between body z and the vertical: cos = R[2,2] = 1 − 2(x² + y²) for a unit quaternion.
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y) / (n * n)))))
    if tilt > max_tilt_deg + TILT_TOLERANCE_DEG:
        raise SetpointRefusedError(f"tilt {tilt:.1f}° beyond the limit {max_tilt_deg:g}°")


@dataclass
class StreamStats:
    """What the stream did: setpoints sent, refused, failed sends, and the largest gap between sends (s)."""

    sent: int = 0
    refused: int = 0
    send_errors: int = 0
    max_gap_s: float = 0.0
    first_send_s: float | None = None
    last_send_s: float | None = None

    @property
    def rate_hz(self) -> float:
        """Average send rate over the stream's life."""
        if self.first_send_s is None or self.last_send_s is None or self.sent < 2:
            return 0.0
        return (self.sent - 1) / max(1e-9, self.last_send_s - self.first_send_s)


class SetpointStream:
    """Sends the latest setpoint every ``1/rate_hz`` s and at once when it changes."""

    def __init__(self, send: Callable[[AttitudeSetpoint], Awaitable[None]], rate_hz: float, max_tilt_deg: float,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self._send = send
        self.period_s = 1.0 / rate_hz
        self.max_tilt_deg = max_tilt_deg
        self.clock = clock
        self.stats = StreamStats()
        self._latest: AttitudeSetpoint | None = None
        self._origin_s: float | None = None  # host time the latest setpoint's input arrived, until it is sent
        self.latencies_s: list[float] = []  # input arrival → first send of its setpoint, per setpoint
        self._wake = asyncio.Event()
        self._task: asyncio.Task[None] | None = None
        self.sent_at: list[float] = []  # send times (host monotonic), for the latency benchmark

    @property
    def latest(self) -> AttitudeSetpoint | None:
        """The setpoint being streamed."""
        return self._latest

    def set(self, sp: AttitudeSetpoint, origin_s: float | None = None) -> None:
        """Stream ``sp`` from now on (sent at once); SetpointRefusedError leaves the previous one streaming.

        ``origin_s``: the host time (this stream's clock) the input behind ``sp`` arrived, e.g. the camera
        frame; its first send then records the latency in ``latencies_s``."""
        try:
            check_setpoint(sp, self.max_tilt_deg)
        except SetpointRefusedError:
            self.stats.refused += 1
            raise
        self._latest = sp
        self._origin_s = origin_s if origin_s is not None and math.isfinite(origin_s) else None
        self._wake.set()

    def start(self) -> None:
        """Start the task (needs a setpoint first, as PX4 needs a stream before OFFBOARD)."""
        if self._latest is None:
            raise RuntimeError("set a setpoint before starting the stream")
        if self._task is None:
            self._task = asyncio.create_task(self._run(), name="setpoint-stream")

    @property
    def running(self) -> bool:
        """True while the task runs."""
        return self._task is not None and not self._task.done()

    def halt(self) -> None:
        """Stop sending now, from synchronous code (a telemetry callback): cancels the task."""
        if self._task is not None:
            self._task.cancel()

    async def stop(self) -> None:
        """Stop sending (idempotent). MAVSDK's own re-sending ends when the mode leaves OFFBOARD."""
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    async def _run(self) -> None:
        while True:
            self._wake.clear()
            sp, origin = self._latest, self._origin_s
            if sp is not None:
                now = self.clock()
                try:
                    await self._send(sp)
                except Exception as exc:  # a failed send is counted and retried on the next period
                    self.stats.send_errors += 1
                    log.warning("setpoint send failed: %s", exc)
                else:
                    s = self.stats
                    if s.last_send_s is not None:
                        s.max_gap_s = max(s.max_gap_s, now - s.last_send_s)
                    if s.first_send_s is None:
                        s.first_send_s = now
                    s.last_send_s = now
                    s.sent += 1
                    self.sent_at.append(now)
                    if origin is not None and self._origin_s is origin:
                        self.latencies_s.append(self.clock() - origin)  # sent: the setpoint has left us
                        self._origin_s = None
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wake.wait(), self.period_s)


class Watchdog:
    """A thread that calls ``on_fire(reason)`` once when ``kick()`` has not been called for ``timeout_s``."""

    def __init__(self, timeout_s: float, on_fire: Callable[[str], None], clock: Callable[[], float] = time.monotonic,
                 period_s: float = WATCHDOG_PERIOD_S) -> None:
        self.timeout_s = timeout_s
        self.on_fire = on_fire
        self.clock = clock
        self.period_s = period_s
        self.fired_reason: str | None = None
        self.fired_at_s: float | None = None
        self._last_kick = clock()
        self._last_where = "start"
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._watched_ident: int | None = None
        # Where the watched thread was when the watchdog fired (its Python stack), for the log: a stall that
        # happens once in fifty flights is found from this, not by reproducing it.
        self.stalled_stack: str | None = None

    def kick(self, where: str = "") -> None:
        """The control loop is alive; ``where`` (what it is about to do) goes into the reason if it stalls."""
        self._last_kick = self.clock()
        self._last_where = where

    def start(self) -> None:
        """Start watching (counts from now) the calling thread (the control loop's)."""
        self._watched_ident = threading.get_ident()
        self.kick()
        self._thread = threading.Thread(target=self._run, name="watchdog", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop watching (idempotent; joins the thread)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    @property
    def fired(self) -> bool:
        """True once it fired."""
        return self.fired_reason is not None

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            silent = self.clock() - self._last_kick
            if silent > self.timeout_s:
                self.fired_reason = (f"control loop silent for {silent:.2f} s (watchdog timeout {self.timeout_s:g} s)"
                                     + (f", last alive before {self._last_where}" if self._last_where else ""))
                self.fired_at_s = self.clock()
                frame = sys._current_frames().get(self._watched_ident) if self._watched_ident is not None else None
                self.stalled_stack = "".join(traceback.format_stack(frame)) if frame is not None else None
                log.error("watchdog: %s: leaving offboard; the control loop's thread was at:\n%s",
                          self.fired_reason, self.stalled_stack or "(its stack is not available)")
                try:
                    self.on_fire(self.fired_reason)
                except Exception:
                    log.exception("watchdog: the failsafe call failed")
                return
