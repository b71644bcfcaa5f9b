"""The mock's camera stream: rendered frames as UDP datagrams (format version 1, docs/camera.md).

A frame is split into chunks of at most ``MAX_PAYLOAD_BYTES`` of its row-major GRAY8 pixel buffer; every
datagram is a 36-byte little-endian header (``HEADER``: magic ``b"OFCM"``, version, header size, frame id,
boot-clock timestamp in µs at exposure, width, height, chunk index, chunk count, pixel format, payload offset)
followed by its chunk. Nothing is acknowledged or resent: a receiver that misses a chunk skips that frame.

``encode_frame`` is pure. ``FrameSchedule`` (pure) decides on which ticks of the mock's clock a frame is due,
at ``frame_rate_hz`` without drift. ``CameraStreamer`` is the I/O shell: a tick observer for the mock's
runtime (``runtime.add_tick_observer(streamer)``, called with the true state and the boot time in µs) that
renders the due frames and sends them from a non-blocking UDP socket. Sending never raises into the runtime
and never blocks it: a refused or full socket drops the rest of that frame and is counted in ``StreamStats``.
"""

from __future__ import annotations

import logging
import socket
import struct
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from sitl_mock.camera_model import camera_from_section
from sitl_mock.pad_layout import load_pad_layout
from sitl_mock.render import Renderer, render_settings_from_section, scene_for_scenario
from sitl_mock.scenario import Scenario
from sitl_mock.vehicle import VehicleState

log = logging.getLogger(__name__)

MAGIC = b"OFCM"
VERSION = 1
HEADER = struct.Struct("<4sHHIQHHHHB3xI")
HEADER_SIZE = HEADER.size  # 36
MAX_PAYLOAD_BYTES = 8192
PIXEL_FORMAT_GRAY8 = 1
_U16_MAX = 0xFFFF
_U32_MOD = 1 << 32
_U64_MAX = (1 << 64) - 1

assert HEADER_SIZE == 36  # the contract's table; a change here is a new version


def encode_frame(
    frame: npt.NDArray[np.uint8],
    frame_id: int,
    timestamp_us: int,
    max_payload_bytes: int = MAX_PAYLOAD_BYTES,
) -> list[bytes]:
    """The datagrams of one GRAY8 frame (H×W uint8), in chunk order.

    ``frame_id`` is taken modulo 2³² (it wraps); ``timestamp_us`` is the mock's boot clock at exposure.
    Raises ValueError for a frame that is not 2-D uint8, larger than 65535 px a side, empty, or that would
    need more than 65535 chunks, and for a timestamp outside 0..2⁶⁴−1.
    """
    if frame.dtype != np.uint8 or frame.ndim != 2:
        raise ValueError(f"a GRAY8 frame is a 2-D uint8 array, got {frame.dtype} with shape {frame.shape}")
    height, width = frame.shape
    if not (0 < width <= _U16_MAX and 0 < height <= _U16_MAX):
        raise ValueError(f"frame size {width}x{height} outside 1..65535 px")
    if not 0 < max_payload_bytes <= MAX_PAYLOAD_BYTES:
        raise ValueError(f"max_payload_bytes must be 1..{MAX_PAYLOAD_BYTES}, got {max_payload_bytes}")
    if not 0 <= timestamp_us <= _U64_MAX:
        raise ValueError(f"timestamp_us {timestamp_us} outside 0..2^64-1")
    buf = np.ascontiguousarray(frame).tobytes()
    count = -(-len(buf) // max_payload_bytes)
    if count > _U16_MAX:
        raise ValueError(f"a {width}x{height} frame needs {count} chunks, more than 65535")
    fid = frame_id % _U32_MOD
    out = []
    for i in range(count):
        off = i * max_payload_bytes
        head = HEADER.pack(
            MAGIC, VERSION, HEADER_SIZE, fid, timestamp_us, width, height, i, count, PIXEL_FORMAT_GRAY8, off
        )
        out.append(head + buf[off : off + max_payload_bytes])
    return out


class FrameSchedule:
    """When frames are due on the mock's clock: at start + k/rate (k = 0, 1, …), one frame per tick at most.

    ``due(boot_time_us)`` is True on the first tick at or after each slot; when ticks are sparser than frames,
    the missed slots are skipped (the stream keeps its rate, never bursts).
    """

    def __init__(self, frame_rate_hz: float) -> None:
        if not frame_rate_hz > 0.0:
            raise ValueError(f"frame_rate_hz must be > 0, got {frame_rate_hz}")
        self.frame_rate_hz = frame_rate_hz
        self._start_us: int | None = None
        self._k = 0

    def _slot_us(self, k: int) -> int:
        assert self._start_us is not None
        return self._start_us + round(k * 1e6 / self.frame_rate_hz)

    def due(self, boot_time_us: int) -> bool:
        """Whether a frame should be taken at this tick (call once per tick, with non-decreasing times)."""
        if self._start_us is None:
            self._start_us = boot_time_us
            self._k = 1
            return True
        if boot_time_us < self._slot_us(self._k):
            return False
        # Skip every slot that has passed, so the next frame waits for the next slot after now.
        elapsed_us = boot_time_us - self._start_us
        self._k = int(elapsed_us * self.frame_rate_hz // 1e6) + 1
        while self._k > 1 and self._slot_us(self._k - 1) > boot_time_us:
            self._k -= 1
        while self._slot_us(self._k) <= boot_time_us:
            self._k += 1
        return True


@dataclass
class StreamStats:
    """Counters of a CameraStreamer.

    ``frames_sent``/``datagrams_sent``: what left the socket; ``frames_dropped``: frames cut short by a socket
    error (refused, buffer full); ``frames_skipped``: due frames the worker thread had no time to render
    (their frame ids are still used, so a receiver sees the gap).
    """

    frames_sent: int = 0
    datagrams_sent: int = 0
    frames_dropped: int = 0
    frames_skipped: int = 0
    last_error: str = ""


JOIN_TIMEOUT_S = 2.0  # how long close() waits for the worker thread to finish its frame


class CameraStreamer:
    """Renders and sends a frame whenever one is due; a tick observer ``(state, boot_time_us) -> None``.

    ``render`` is any pure frame source (``Renderer.render``). ``address`` is the receiver's (host, port).
    The socket is created here (non-blocking UDP); ``close()`` releases it. ``sock`` may be injected (tests).

    ``threaded=False`` renders inside the observer call (deterministic; what tests and the lockstep-like uses
    want). ``threaded=True`` hands the due (state, time) to one worker thread through a one-slot mailbox, so the
    mock's event loop only pays for a copy: rendering is numpy/OpenCV work that releases the GIL. A frame still
    waiting when the next is due is replaced (counted in ``frames_skipped``): a slow renderer lowers the frame
    rate, never the mock's tick rate, and every frame keeps the timestamp of the state it shows.
    """

    def __init__(
        self,
        render: Callable[[VehicleState], npt.NDArray[np.uint8]],
        address: tuple[str, int],
        frame_rate_hz: float = 30.0,
        sock: socket.socket | None = None,
        threaded: bool = False,
    ) -> None:
        self._render = render
        self.address = address
        self.schedule = FrameSchedule(frame_rate_hz)
        self.stats = StreamStats()
        self._frame_id = 0
        self._sock = sock or socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._cv = threading.Condition()
        self._pending: tuple[VehicleState, int, int] | None = None
        self._closing = False
        self._worker: threading.Thread | None = None
        if threaded:
            self._worker = threading.Thread(target=self._work, name="camera-stream", daemon=True)
            self._worker.start()

    def __call__(self, state: VehicleState, boot_time_us: int) -> None:
        """The tick observer: take and send a frame if one is due at ``boot_time_us``."""
        if not self.schedule.due(boot_time_us):
            return
        frame_id = self._frame_id
        self._frame_id = (self._frame_id + 1) % _U32_MOD
        if self._worker is None:
            self._send(self._render(state), frame_id, boot_time_us)
            return
        with self._cv:
            if self._pending is not None:
                self.stats.frames_skipped += 1
            self._pending = (state, boot_time_us, frame_id)
            self._cv.notify()

    def send(self, frame: npt.NDArray[np.uint8], timestamp_us: int) -> None:
        """Send one frame now, with the next frame id."""
        frame_id = self._frame_id
        self._frame_id = (self._frame_id + 1) % _U32_MOD
        self._send(frame, frame_id, timestamp_us)

    def _send(self, frame: npt.NDArray[np.uint8], frame_id: int, timestamp_us: int) -> None:
        for d in encode_frame(frame, frame_id, timestamp_us):
            try:
                self._sock.sendto(d, self.address)
            except OSError as exc:  # refused (no receiver yet), buffer full, unreachable: drop this frame
                self.stats.frames_dropped += 1
                if str(exc) != self.stats.last_error:
                    log.warning("camera stream to %s:%d: %s (frame dropped)", *self.address, exc)
                self.stats.last_error = str(exc)
                return
            self.stats.datagrams_sent += 1
        self.stats.frames_sent += 1

    def _work(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._closing:
                    self._cv.wait()
                if self._closing:
                    return
                assert self._pending is not None
                state, t_us, frame_id = self._pending
                self._pending = None
            try:
                self._send(self._render(state), frame_id, t_us)
            except Exception:  # a renderer bug must not kill the stream silently nor the mock
                self.stats.frames_dropped += 1
                log.exception("camera stream: rendering failed (frame dropped)")

    def close(self) -> None:
        """Stop the worker (bounded wait) and close the socket (idempotent)."""
        with self._cv:
            self._closing = True
            self._cv.notify()
        if self._worker is not None:
            self._worker.join(JOIN_TIMEOUT_S)
            if self._worker.is_alive():
                log.warning("camera stream worker did not stop within %.1f s", JOIN_TIMEOUT_S)
            self._worker = None
        self._sock.close()


DEFAULT_CAMERA_SECTION: dict[str, Any] = {"file": "fisheye-320", "render": {"marker_size_m": 4.0}}
"""What a scenario's ``camera:`` section starts from: the ~200° fisheye (and a 4 m marker, for a scenario that
prints the single marker), the same defaults as the client's (configs/client.yaml) and the lockstep
simulator's camera mode, so that the defaults fly together. The section's own keys, and its ``render`` keys
one by one, replace these."""

DEFAULT_PAD_LAYOUT = "board-4m"
"""The layout (configs/pads/) a scenario's ``target:`` is printed with, unless the scenario's ``camera.render``
sets the marker itself (MARKER_KEYS): the 4 m marker for range with nested small ones, so that the pad is
measured down to touchdown. The client's configs/client.yaml looks for the same pad by default."""

MARKER_KEYS = frozenset({"marker_dictionary", "marker_id", "marker_size_m"})


def camera_section(scenario: Scenario, camera_file: str | None = None) -> dict[str, Any]:
    """The scenario's camera section over DEFAULT_CAMERA_SECTION (``render`` merged key by key);
    ``camera_file`` (a name or path) replaces the ``file``."""
    own = dict(scenario.camera)
    render = own.pop("render", {})
    if isinstance(render, dict):  # anything else is left for the renderer's loader to refuse
        render = {**DEFAULT_CAMERA_SECTION["render"], **render}
    section = {**DEFAULT_CAMERA_SECTION, **own, "render": render}
    if camera_file is not None:
        section["file"] = camera_file
    return section


def default_pad_layout_name(scenario: Scenario) -> str | None:
    """DEFAULT_PAD_LAYOUT, or None when the scenario's render section sets the single marker itself."""
    own = scenario.camera.get("render", {})
    return None if isinstance(own, dict) and MARKER_KEYS & set(own) else DEFAULT_PAD_LAYOUT


def stream_renderer(scenario: Scenario, section: dict[str, Any]) -> Renderer:
    """The renderer of a scenario's camera stream (the mock's, the side-car's): its camera and render settings
    from ``section``, its pads — a ``target:`` printed with ``default_pad_layout_name`` — and obstacles."""
    camera = camera_from_section(section, scenario.source)
    settings = render_settings_from_section(section, scenario.source)
    name = default_pad_layout_name(scenario)
    return Renderer(camera, scene_for_scenario(scenario, None if name is None else load_pad_layout(name)), settings)


def streamer_for_scenario(
    scenario: Scenario,
    address: tuple[str, int],
    camera_file: str | None = None,
    threaded: bool = True,
) -> CameraStreamer:
    """The stream of a scenario's camera: its ``camera:`` section over DEFAULT_CAMERA_SECTION (or
    ``camera_file``, a name or path, which replaces the section's ``file``), rendered with the section's
    ``render`` settings at the camera's rate."""
    renderer = stream_renderer(scenario, camera_section(scenario, camera_file))
    return CameraStreamer(renderer.render, address, renderer.camera.frame_rate_hz, threaded=threaded)


def parse_host_port(text: str) -> tuple[str, int]:
    """``HOST:PORT`` → (host, port); ValueError naming the problem."""
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"port is not a number in {text!r}") from None
    if not 0 < p < 65536:
        raise ValueError(f"port {p} outside 1..65535")
    return host, p
