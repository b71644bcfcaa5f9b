"""A telemetry log in the standard .tlog format QGroundControl and MAVExplorer open.

A .tlog is the raw MAVLink byte stream with each frame preceded by its reception (or sending) time as a
big-endian unsigned 64-bit count of microseconds since the Unix epoch. The mock writes every datagram it
receives and every frame it sends, in the order they pass through it; the time is the mock's simulated
Unix time (wall time at boot plus the boot clock), so a log recorded at ``--speed 10`` replays at
simulated speed.
"""

from __future__ import annotations

import struct
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Appends stamped frames to a file; ``close`` (or ``with``) flushes it."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file: BinaryIO | None = path.open("wb")
        self.records = 0

    def write(self, unix_time_us: int, data: bytes) -> None:
        """One record: the stamp, then the frame bytes (a datagram may hold several frames)."""
        if self._file is None:
            return
        self._file.write(_STAMP.pack(max(0, unix_time_us)))
        self._file.write(data)
        self.records += 1

    def close(self) -> None:
        """Flush and close; further writes are ignored."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
