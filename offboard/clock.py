"""Mapping the host's monotonic clock onto the autopilot's boot clock (pure).

Every measurement the law uses must be on the autopilot's boot clock. The mock's and the side-car's frames
carry it; a frame from an OpenCV VideoCapture carries the host's clock. Each telemetry message stamped by the
autopilot (ATTITUDE_QUATERNION's time_boot_ms, HIGHRES_IMU's time_usec) arrives at host time
``arrival = stamp + offset + delay``, with a transport delay ≥ 0. The lower envelope of ``arrival − stamp``
over a recent window is therefore the offset plus the smallest delay seen, so

    autopilot_time ≈ host_time − min(arrival − stamp)

is late by that smallest delay (on loopback about 0.1–1 ms; over a 57600-baud telemetry radio a few ms) plus
the autopilot's own stamping quantum (1 ms for time_boot_ms), never early. A clock drift between the two is
followed because only the last ``window_s`` of samples count. Samples with non-finite values are ignored.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

WINDOW_S = 10.0


@dataclass
class ClockMap:
    """Host monotonic seconds → autopilot boot seconds, from (stamp, arrival) pairs of telemetry."""

    window_s: float = WINDOW_S
    _samples: deque[tuple[float, float]] = field(default_factory=deque)  # (arrival, arrival − stamp)

    def add(self, stamp_s: float, arrival_s: float) -> None:
        """One telemetry message: its autopilot stamp and its host arrival time (both s)."""
        if not (math.isfinite(stamp_s) and math.isfinite(arrival_s)) or stamp_s <= 0.0:
            return
        d = arrival_s - stamp_s
        # Keep the window's lower envelope only: a sample above a newer one can never be the minimum again.
        while self._samples and self._samples[-1][1] >= d:
            self._samples.pop()
        self._samples.append((arrival_s, d))
        while self._samples and arrival_s - self._samples[0][0] > self.window_s:
            self._samples.popleft()

    @property
    def offset_s(self) -> float | None:
        """host − autopilot (s), or None before the first sample."""
        return self._samples[0][1] if self._samples else None

    def to_autopilot(self, host_s: float) -> float | None:
        """The autopilot time of a host instant, or None before the first sample."""
        off = self.offset_s
        return None if off is None else host_s - off
