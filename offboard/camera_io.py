"""The client's camera input: frames from the mock's UDP stream or from any OpenCV VideoCapture source.

Chosen by URL, behind one small interface (``FrameSource``: ``start``, ``read``, ``close``, ``stats``):
- ``udp://HOST:PORT`` — the camera datagram format version 1 (the camera contract, docs/camera.md), as the
  mock's sitl_mock/camera_stream.py sends it; bind HOST:PORT (port 0: the OS picks one, see ``local_port``);
- ``cv:INDEX`` (a camera device), ``cv:PATH`` (a video file), ``cv:rtsp://…`` / ``cv:udp://…`` / a GStreamer
  pipeline — anything ``cv2.VideoCapture`` opens, e.g. PX4 Gazebo's camera stream. A VideoCapture frame has no
  autopilot timestamp: it is stamped with the file position for a file, else the host's monotonic clock, and
  the caller must map that to the autopilot's clock (for the mock's stream the frames carry it).

The datagram format (little-endian, struct "<4sHHIQHHHHB3xI", 36 bytes, then ≤ 8192 payload bytes): magic
b"OFCM", version 1, header_size 36, frame_id (u32, +1 per frame, wraps), timestamp_us (u64, the mock's boot
clock at exposure), width, height (u16 px), chunk_index, chunk_count (u16), pixel_format (u8, 1 = GRAY8), 3
reserved bytes, payload_offset (u32, the chunk's byte offset in the frame's row-major pixel buffer).

Loss tolerance (``FrameAssembler``, pure): chunks are assembled per frame_id; a frame is delivered only when
all its chunks arrived and they cover the buffer exactly; an incomplete frame is dropped when a newer frame
completes or after ``ASSEMBLY_TIMEOUT_S``; a frame older than the last delivered one is dropped (reordered
or duplicated). A datagram with a wrong magic, version, header size, pixel format, inconsistent sizes or an
offset out of range is counted in ``ReceiverStats.bad_datagrams`` and ignored — never an exception.
"""

from __future__ import annotations

import asyncio
import logging
import struct
import time
from collections import OrderedDict
from dataclasses import dataclass, field, replace
from typing import Protocol
from urllib.parse import urlsplit

import cv2
import numpy as np
from numpy.typing import NDArray

log = logging.getLogger(__name__)

MAGIC = b"OFCM"
VERSION = 1
HEADER = struct.Struct("<4sHHIQHHHHB3xI")
HEADER_SIZE = 36
MAX_PAYLOAD_BYTES = 8192
PIXEL_FORMAT_GRAY8 = 1
MAX_FRAME_BYTES = 4096 * 4096  # larger frames are refused: a corrupt header must not allocate gigabytes

ASSEMBLY_TIMEOUT_S = 0.5  # an incomplete frame older than this is dropped
MAX_PENDING_FRAMES = 4  # frames assembled at once; the oldest is dropped beyond this
QUEUE_FRAMES = 2  # complete frames waiting for the reader; older ones are dropped (a slow reader skips)

assert HEADER.size == HEADER_SIZE


class CameraSourceError(RuntimeError):
    """A camera source that cannot be opened (bad URL, device or file that does not open, port in use)."""


@dataclass(frozen=True, slots=True)
class Chunk:
    """One decoded datagram."""

    frame_id: int
    timestamp_us: int
    width: int
    height: int
    chunk_index: int
    chunk_count: int
    payload_offset: int
    payload: bytes


@dataclass(frozen=True)
class Frame:
    """A complete grayscale frame: pixels (H×W uint8), its id and its timestamp (µs; see the module doc for
    which clock)."""

    frame_id: int
    timestamp_us: int
    pixels: NDArray[np.uint8]
    arrival_s: float = float("nan")  # host monotonic clock (s) when the frame was complete; NaN if unknown

    @property
    def timestamp_s(self) -> float:
        """The timestamp in seconds."""
        return self.timestamp_us * 1e-6


class DatagramError(ValueError):
    """A datagram that does not follow the camera format (the message says which field)."""


def parse_datagram(data: bytes) -> Chunk:
    """Decode one datagram; raise DatagramError naming the first field that is wrong."""
    if len(data) < HEADER_SIZE:
        raise DatagramError(f"datagram of {len(data)} bytes is shorter than the {HEADER_SIZE}-byte header")
    magic, version, header_size, frame_id, ts_us, width, height, index, count, fmt, offset = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise DatagramError(f"magic {magic!r} is not {MAGIC!r}")
    if version != VERSION:
        raise DatagramError(f"version {version} is not {VERSION}")
    if header_size != HEADER_SIZE:
        raise DatagramError(f"header_size {header_size} is not {HEADER_SIZE}")
    if fmt != PIXEL_FORMAT_GRAY8:
        raise DatagramError(f"pixel_format {fmt} is not {PIXEL_FORMAT_GRAY8} (GRAY8)")
    if width == 0 or height == 0 or width * height > MAX_FRAME_BYTES:
        raise DatagramError(f"frame size {width}x{height} out of range")
    if count == 0 or index >= count:
        raise DatagramError(f"chunk_index {index} not below chunk_count {count}")
    payload = data[HEADER_SIZE:]
    if not 0 < len(payload) <= MAX_PAYLOAD_BYTES:
        raise DatagramError(f"payload of {len(payload)} bytes outside 1..{MAX_PAYLOAD_BYTES}")
    if offset + len(payload) > width * height:
        raise DatagramError(f"payload_offset {offset} + {len(payload)} bytes beyond the {width * height}-byte frame")
    return Chunk(frame_id, ts_us, width, height, index, count, offset, bytes(payload))


def _newer(a: int, b: int) -> bool:
    """Frame id a comes after b, modulo 2³² (serial-number arithmetic: ids wrap)."""
    return 0 < (a - b) % (1 << 32) < (1 << 31)


@dataclass
class ReceiverStats:
    """Counters of a receiver: datagrams rejected, frames delivered, frames dropped incomplete or late."""

    datagrams: int = 0
    bad_datagrams: int = 0
    frames_completed: int = 0
    frames_dropped: int = 0
    last_error: str = ""


@dataclass
class _Pending:
    chunk: Chunk  # the first chunk: the frame's header fields
    first_arrival_s: float
    buffer: bytearray
    received: set[int] = field(default_factory=set)
    covered: int = 0


class FrameAssembler:
    """Reassembles frames from chunks (pure: the caller passes the arrival time)."""

    def __init__(self, timeout_s: float = ASSEMBLY_TIMEOUT_S, max_pending: int = MAX_PENDING_FRAMES) -> None:
        self.timeout_s = timeout_s
        self.max_pending = max_pending
        self.stats = ReceiverStats()
        self._pending: OrderedDict[int, _Pending] = OrderedDict()
        self._last_delivered: int | None = None

    def feed_datagram(self, data: bytes, now_s: float) -> Frame | None:
        """Decode and add a datagram; return a frame if it completed one. Bad datagrams are counted."""
        self.stats.datagrams += 1
        try:
            chunk = parse_datagram(data)
        except DatagramError as exc:
            self._bad(str(exc))
            return None
        return self.feed(chunk, now_s)

    def _bad(self, reason: str) -> None:
        self.stats.bad_datagrams += 1
        if reason != self.stats.last_error:
            log.debug("camera datagram rejected: %s", reason)
        self.stats.last_error = reason

    def _drop(self, frame_id: int) -> None:
        del self._pending[frame_id]
        self.stats.frames_dropped += 1

    def expire(self, now_s: float) -> None:
        """Drop incomplete frames older than the timeout."""
        for fid in [f for f, p in self._pending.items() if now_s - p.first_arrival_s > self.timeout_s]:
            self._drop(fid)

    def feed(self, chunk: Chunk, now_s: float) -> Frame | None:
        """Add a decoded chunk; return the frame it completes, if any."""
        self.expire(now_s)
        fid = chunk.frame_id
        if self._last_delivered is not None and not _newer(fid, self._last_delivered):
            return None  # late or duplicate: that frame was delivered or skipped already
        p = self._pending.get(fid)
        if p is None:
            if len(self._pending) >= self.max_pending:
                self._drop(next(iter(self._pending)))
            p = self._pending[fid] = _Pending(chunk, now_s, bytearray(chunk.width * chunk.height))
        head = p.chunk
        if (chunk.width, chunk.height, chunk.chunk_count, chunk.timestamp_us) != (
                head.width, head.height, head.chunk_count, head.timestamp_us):
            self._bad(f"frame {fid}: chunk {chunk.chunk_index} disagrees with the frame's header")
            return None
        if chunk.chunk_index in p.received:
            return None  # a duplicated datagram
        p.buffer[chunk.payload_offset:chunk.payload_offset + len(chunk.payload)] = chunk.payload
        p.received.add(chunk.chunk_index)
        p.covered += len(chunk.payload)
        if len(p.received) < head.chunk_count:
            return None
        del self._pending[fid]
        if p.covered != head.width * head.height:
            self._bad(f"frame {fid}: chunks cover {p.covered} of {head.width * head.height} bytes")
            self.stats.frames_dropped += 1
            return None
        # A newer frame is complete: the older incomplete ones will not be shown any more.
        for old in [f for f in self._pending if _newer(fid, f)]:
            self._drop(old)
        self._last_delivered = fid
        self.stats.frames_completed += 1
        pixels = np.frombuffer(bytes(p.buffer), dtype=np.uint8).reshape(head.height, head.width)
        return Frame(fid, head.timestamp_us, pixels)


class FrameSource(Protocol):
    """A camera: ``start`` it, ``read`` frames (None on timeout), ``close`` it."""

    async def start(self) -> None:
        """Open the device/socket; raise CameraSourceError if it cannot be opened."""
        ...

    async def read(self, timeout_s: float) -> Frame | None:
        """The next frame, or None if none arrived within timeout_s (s)."""
        ...

    def close(self) -> None:
        """Release the device/socket (idempotent)."""
        ...

    @property
    def stats(self) -> ReceiverStats:
        """Counters."""
        ...


class _UdpProtocol(asyncio.DatagramProtocol):
    """Hands datagrams to the assembler and completed frames to a bounded queue (the newest win)."""

    def __init__(self, assembler: FrameAssembler, queue: asyncio.Queue[Frame]) -> None:
        self._assembler = assembler
        self._queue = queue

    def datagram_received(self, data: bytes, addr: tuple[str | object, ...]) -> None:
        now = time.monotonic()
        frame = self._assembler.feed_datagram(data, now)
        if frame is None:
            return
        frame = replace(frame, arrival_s=now)
        if self._queue.full():
            self._queue.get_nowait()  # the reader is behind: skip the oldest frame
            self._assembler.stats.frames_dropped += 1
        self._queue.put_nowait(frame)

    def error_received(self, exc: Exception) -> None:
        log.warning("camera socket error: %s", exc)


class UdpFrameSource:
    """Receives the mock's camera datagrams on a UDP port."""

    def __init__(self, host: str, port: int, timeout_s: float = ASSEMBLY_TIMEOUT_S) -> None:
        self.host, self.port = host, port
        self._assembler = FrameAssembler(timeout_s)
        self._queue: asyncio.Queue[Frame] = asyncio.Queue(QUEUE_FRAMES)
        self._transport: asyncio.DatagramTransport | None = None

    @property
    def stats(self) -> ReceiverStats:
        """The assembler's counters."""
        return self._assembler.stats

    @property
    def local_port(self) -> int:
        """The bound port (useful with port 0)."""
        if self._transport is None:
            raise CameraSourceError("not started")
        port: int = self._transport.get_extra_info("sockname")[1]
        return port

    async def start(self) -> None:
        """Bind the socket."""
        loop = asyncio.get_running_loop()
        try:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _UdpProtocol(self._assembler, self._queue), local_addr=(self.host, self.port))
        except OSError as exc:
            raise CameraSourceError(f"cannot bind udp://{self.host}:{self.port}: {exc.strerror or exc}") from exc
        self._transport = transport

    async def read(self, timeout_s: float) -> Frame | None:
        """The next complete frame, or None after timeout_s."""
        try:
            return await asyncio.wait_for(self._queue.get(), timeout_s)
        except TimeoutError:
            self._assembler.expire(time.monotonic())
            return None

    def newest(self, frame: Frame) -> Frame:
        """``frame``, or a newer one already waiting (the older are counted as dropped): a controller that
        fell behind acts on the latest view, not on a queue of old ones."""
        while not self._queue.empty():
            frame = self._queue.get_nowait()
            self._assembler.stats.frames_dropped += 1
        return frame

    def close(self) -> None:
        """Close the socket."""
        if self._transport is not None:
            self._transport.close()
            self._transport = None


class VideoCaptureSource:
    """Any cv2.VideoCapture source, read in a worker thread (VideoCapture.read blocks), as grayscale frames."""

    def __init__(self, target: int | str) -> None:
        self.target = target
        self._cap: cv2.VideoCapture | None = None
        self._stats = ReceiverStats()
        self._count = 0
        self._is_file = isinstance(target, str) and "://" not in target
        self._pending: asyncio.Future[tuple[NDArray[np.uint8], int] | None] | None = None

    @property
    def stats(self) -> ReceiverStats:
        """Frames read; a failed read counts as dropped."""
        return self._stats

    async def start(self) -> None:
        """Open the capture."""
        target = self.target
        cap = await asyncio.to_thread(lambda: cv2.VideoCapture(target))
        if not cap.isOpened():
            raise CameraSourceError(f"cv2.VideoCapture cannot open {self.target!r}")
        self._cap = cap

    def _read_blocking(self) -> tuple[NDArray[np.uint8], int] | None:
        cap = self._cap
        if cap is None:
            return None
        ok, img = cap.read()
        if not ok or img is None:
            return None
        gray = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        pos_ms = float(cap.get(cv2.CAP_PROP_POS_MSEC)) if self._is_file else 0.0
        ts_us = round(pos_ms * 1000.0) if pos_ms > 0.0 else time.monotonic_ns() // 1000
        return np.ascontiguousarray(gray, dtype=np.uint8), ts_us

    async def read(self, timeout_s: float) -> Frame | None:
        """The next frame, or None at the end of a file, on a read error, or after timeout_s.

        A read that times out keeps running in its thread (VideoCapture.read cannot be interrupted); the
        next call waits for that same read rather than starting a second one on the same capture."""
        if self._pending is None:
            self._pending = asyncio.ensure_future(asyncio.to_thread(self._read_blocking))
        try:
            got = await asyncio.wait_for(asyncio.shield(self._pending), timeout_s)
        except TimeoutError:
            return None
        self._pending = None
        if got is None:
            self._stats.frames_dropped += 1
            return None
        self._stats.frames_completed += 1
        self._count += 1
        return Frame(self._count - 1, got[1], got[0], time.monotonic())

    def close(self) -> None:
        """Release the capture (after the read in flight, if any, has returned)."""
        cap, self._cap = self._cap, None
        if cap is None:
            return
        pending, self._pending = self._pending, None
        if pending is not None and not pending.done():
            pending.add_done_callback(lambda _: cap.release())
        else:
            cap.release()


def open_frame_source(url: str) -> UdpFrameSource | VideoCaptureSource:
    """The frame source a URL names (not started yet): ``udp://HOST:PORT`` or ``cv:INDEX|PATH|URL``."""
    if url.startswith("cv:"):
        rest = url[3:]
        if not rest:
            raise CameraSourceError(f"{url!r}: expected cv:INDEX, cv:PATH or cv:URL")
        return VideoCaptureSource(int(rest) if rest.isdigit() else rest)
    parts = urlsplit(url)
    if parts.scheme == "udp":
        try:
            port = parts.port
        except ValueError:
            raise CameraSourceError(f"{url!r}: port is not a number in 0..65535") from None
        if port is None or parts.hostname is None:
            raise CameraSourceError(f"{url!r}: expected udp://HOST:PORT")
        return UdpFrameSource(parts.hostname, port)
    raise CameraSourceError(f"{url!r}: unknown camera URL (udp://HOST:PORT or cv:INDEX|PATH|URL)")
