"""The camera side-car: the world's camera for an autopilot that has none (PX4 SIH), or for the mock.

It joins an autopilot's MAVLink link, rebuilds the vehicle's true state from its telemetry
(``sitl_mock/truth.py``: HIL_STATE_QUATERNION where offered, else ATTITUDE_QUATERNION + LOCAL_POSITION_NED),
renders the scenario's world at that state with the mock's renderer and streams the frames in the camera
datagram format (``camera_stream.CameraStreamer``, docs/camera.md) at the camera's rate, stamped with the
AUTOPILOT's boot clock, and judges each landing with ``result.LandingMonitor`` like ``sitl-mock --report``.

Links (``--connect``): PX4 SITL instance N sends SIH's ground truth on its "SIH display" link, from UDP
19450+N to 127.0.0.1:19410+N: ``udpin://127.0.0.1:19410+N`` (it must not use the offboard link 14580+N: PX4
answers only the first peer there, which must be MAVSDK). The mock answers every peer of a ``udpin`` link:
``udpout://127.0.0.1:PORT``. The side-car is system ``SYSTEM_ID``, component 100 (MAV_COMP_ID_CAMERA); it
sends a camera HEARTBEAT at 1 Hz (the mock forgets peers silent for 10 s) and asks, one command at a time,
for what it lacks (``truth.StreamRequests``).

Frames fall on the autopilot's boot clock at start + k/rate; each shows the newest state carried forward to
the frame's time (``truth.predict``, at most 0.1 s) and carries that time. When no state arrives for
``LINK_SILENT_S`` the side-car says so and stops streaming (resuming when states return); after ``give_up_s``
of silence, or without any state ``first_state_timeout_s`` after the start, ``done`` is set and the CLI exits 1. Corrupt
MAVLink is counted by the codec and dropped; a NaN state is counted and dropped (``truth.BadStateError``).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from sitl_mock.camera_stream import CameraStreamer, FrameSchedule, camera_section, stream_renderer
from sitl_mock.mavlink_io import Address, Codec, UdpLink, open_link, parse_link_url
from sitl_mock.report_file import write_results
from sitl_mock.result import EndReason, LandingMonitor, LandingResult
from sitl_mock.scenario import Scenario
from sitl_mock.telemetry import OutMsg
from sitl_mock.truth import (
    GROUND_PARAM,
    AttitudeQuaternion,
    CommandAck,
    ContactTracker,
    HilStateQuaternion,
    HomePosition,
    LocalPositionNed,
    ParamValue,
    Request,
    StateReconstructor,
    StreamRequests,
    Telemetry,
    WorldPlacement,
    predict,
)
from sitl_mock.vehicle import StepEvent, VehicleState

log = logging.getLogger(__name__)

SYSTEM_ID = 199  # the side-car's MAVLink system (not PX4's N+1, MAVSDK's 245 or a GCS's 255)
COMPONENT_ID = 100  # MAV_COMP_ID_CAMERA
HEARTBEAT_PERIOD_S = 1.0
REQUEST_POLL_S = 0.05  # how often the request state machine is consulted
LINK_SILENT_S = 1.0  # no state for this long: the stream stops (and says so)
DEFAULT_GIVE_UP_S = 10.0  # silent this long: the side-car is done
DEFAULT_FIRST_STATE_TIMEOUT_S = 15.0  # no state at all this long after the start: done too
IDLE_POLL_S = 0.02  # frame loop's sleep while it has nothing to stream
LATENCY_SAMPLES = 2000
SOURCE = "sitl-camera"

_HIL, _ATT_Q, _LPOS, _HOME = 115, 31, 32, 242
_MSG_IDS = {HilStateQuaternion: _HIL, AttitudeQuaternion: _ATT_Q, LocalPositionNed: _LPOS, HomePosition: _HOME}


@dataclass
class SidecarStats:
    """Counters the tests, the CLI and the measurements read."""

    datagrams: int = 0
    states: int = 0
    frames_due: int = 0
    silences: int = 0  # times the stream stopped for want of states
    requests_sent: int = 0
    # Per frame: how far the newest state was carried forward to the frame's time (s).
    extrapolation_s: deque[float] = field(default_factory=lambda: deque(maxlen=LATENCY_SAMPLES))
    messages_by_name: dict[str, int] = field(default_factory=dict)


def _now_us() -> int:
    return time.monotonic_ns() // 1000


class CameraSidecar:
    """One side-car: ``start()``, then ``await done.wait()`` (or ``stop()``); ``async with`` works too.

    ``connect``: the link URL (udpin/udpout, see the module doc). ``camera_address``: where frames go.
    ``report_path``: the landing results (a JSON array, rewritten after each). ``give_up_s``: silence after
    which it is done; ``first_state_timeout_s``: the same before the first state. ``clock_us``: the local
    monotonic clock in µs (tests may replace it).
    """

    def __init__(
        self,
        scenario: Scenario,
        connect: str,
        camera_address: tuple[str, int],
        *,
        camera_file: str | None = None,
        report_path: Path | None = None,
        give_up_s: float = DEFAULT_GIVE_UP_S,
        first_state_timeout_s: float = DEFAULT_FIRST_STATE_TIMEOUT_S,
        clock_us: Callable[[], int] = _now_us,
    ) -> None:
        self.scenario = scenario
        self.spec = parse_link_url(connect)
        self.renderer = stream_renderer(scenario, camera_section(scenario, camera_file))
        self.frame_rate_hz = self.renderer.camera.frame_rate_hz
        self.streamer = CameraStreamer(self.renderer.render, camera_address, self.frame_rate_hz, threaded=True)
        self.reconstructor = StateReconstructor(WorldPlacement.for_scenario(scenario))
        self.requests = StreamRequests()
        self.contact = ContactTracker(scenario.vehicle.gear_height_m)
        self.codec = Codec(SYSTEM_ID, COMPONENT_ID)
        self.stats = SidecarStats()
        self.results: list[LandingResult] = []
        self.latest: VehicleState | None = None
        self.done = asyncio.Event()
        self.done_reason = ""
        self._report_path = report_path
        self._give_up_s = give_up_s
        self._first_state_timeout_s = first_state_timeout_s
        self._clock_us = clock_us
        self._latest_local_us: int | None = None
        self._monitor: LandingMonitor | None = None
        self._link: UdpLink | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._started_us = 0
        self._streaming = False
        self._clock_resets = 0

    # ----------------------------------------------------------------- lifecycle
    async def start(self) -> None:
        """Open the link and start the request and frame loops."""
        if self._link is not None:
            raise RuntimeError("side-car already started")
        self._link = await open_link(self.spec, self._on_datagram)
        self._started_us = self._clock_us()
        self._tasks = [asyncio.create_task(self._request_loop(), name="sidecar-requests"),
                       asyncio.create_task(self._frame_loop(), name="sidecar-frames")]
        log.info("sitl-camera: %s, frames to %s:%d at %.0f Hz", self.link_description(), *self.streamer.address,
                 self.frame_rate_hz)

    async def stop(self) -> None:
        """Stop the loops, close link and stream, finish the report. Safe to call twice."""
        tasks, self._tasks = self._tasks, []
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        if self._link is not None:
            link, self._link = self._link, None
            link.close()
            await link.wait_closed()
        self.streamer.close()
        if self._monitor is not None:
            end_s = self.latest.time_s if self.latest is not None else 0.0
            why = self.done_reason or "side-car stopped before the flight ended"
            self._record(self._monitor.end_without_landing(end_s, EndReason.ABORTED, why))
            self._monitor = None
        self._write_report()

    async def __aenter__(self) -> CameraSidecar:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    def link_description(self) -> str:
        """The link with its bound port."""
        if self._link is None:
            return self.spec.url
        if self.spec.kind == "udpin":
            return f"udpin://{self.spec.host}:{self._link.local_port}"
        return f"{self.spec.url} (from local port {self._link.local_port})"

    @property
    def local_port(self) -> int:
        """The link's bound port."""
        assert self._link is not None
        return self._link.local_port

    def _finish(self, reason: str) -> None:
        if not self.done.is_set():
            self.done_reason = reason
            log.error("sitl-camera: %s", reason)
            self.done.set()

    # ----------------------------------------------------------------- receiving
    def _on_datagram(self, link: UdpLink, data: bytes, addr: Address) -> None:
        self.stats.datagrams += 1
        now = self._clock_us()
        for msg in self.codec.decode_telemetry(data):
            self._on_message(msg, now)

    def _on_message(self, msg: Telemetry, now_us: int) -> None:
        name = type(msg).__name__
        self.stats.messages_by_name[name] = self.stats.messages_by_name.get(name, 0) + 1
        rec = self.reconstructor
        from_autopilot = rec.sysid is not None and msg.sysid == rec.sysid and msg.compid == 1
        if isinstance(msg, CommandAck) and from_autopilot:
            if msg.target_system == SYSTEM_ID:
                self.requests.on_ack(msg.command, msg.result)
            return
        if isinstance(msg, ParamValue) and from_autopilot and msg.name == GROUND_PARAM:
            if not self.requests.ground_param_answered:
                self.requests.ground_param_answered = True
                log.info("sitl-camera: the ground is at %s = %.3f m AMSL", GROUND_PARAM, msg.value)
                rec.set_ground_altitude(msg.value)
            return
        msg_id = _MSG_IDS.get(type(msg))
        if msg_id is not None and from_autopilot:
            self.requests.heard(msg_id, now_us * 1e-6)
        state = rec.on_message(msg, now_us)
        if state is None:
            return
        self.stats.states += 1
        state, event, lifted = self.contact.observe(state)
        self.latest, self._latest_local_us = state, now_us
        self._judge(state, event, lifted)

    def _judge(self, state: VehicleState, event: StepEvent | None, lifted: bool) -> None:
        if self._monitor is None and lifted:
            v = self.scenario.vehicle
            self._monitor = LandingMonitor(self.scenario.name, self.scenario.target_ned_m, self.scenario.obstacles,
                                           v.radius_m, math.inf, start_time_s=state.time_s,
                                           pads_ned_m=tuple(p.position_ned_m for p in self.scenario.pads))
        if self._monitor is None:
            return
        result = self._monitor.observe(state, event)
        if result is not None:
            self._monitor = None
            self._record(result)

    def _record(self, result: LandingResult) -> None:
        limit = self.scenario.time_limit_s
        extra = dict(result.extra)
        if result.time_s > limit:
            extra["exceeded_time_limit_s"] = limit
        extra["state_source"] = self.reconstructor.source
        if self.latest is not None:
            extra["end_position_ned_m"] = list(self.latest.position_ned_m)  # scenario frame, where it ended
        result = replace(result, source=SOURCE, extra=extra)
        self.results.append(result)
        log.info("flight ended: %s", result.to_json())
        self._write_report()

    def _write_report(self) -> None:
        if self._report_path is None:
            return
        write_results(self._report_path, self.results)

    # ----------------------------------------------------------------- sending
    def _send(self, msg: OutMsg) -> None:
        if self._link is not None:
            self._link.send(self.codec.encode(msg))

    def _send_request(self, req: Request) -> None:
        target = self.reconstructor.sysid
        assert target is not None
        self.stats.requests_sent += 1
        if req.param_name:
            self._send(OutMsg("PARAM_REQUEST_READ", {"target_system": target, "target_component": 1,
                                                     "param_id": req.param_name, "param_index": -1}))
            return
        p = req.params
        self._send(OutMsg("COMMAND_LONG", {
            "target_system": target, "target_component": 1, "command": req.command, "confirmation": 0,
            "param1": p[0], "param2": p[1], "param3": p[2], "param4": p[3], "param5": p[4], "param6": p[5],
            "param7": p[6]}))

    async def _request_loop(self) -> None:
        next_heartbeat = 0.0
        while True:
            t = self._clock_us() * 1e-6
            if t >= next_heartbeat:
                # A camera's heartbeat: keeps the mock's udpin link answering us (it forgets silent peers).
                self._send(OutMsg("HEARTBEAT", {"type": 30, "autopilot": 8, "base_mode": 0, "custom_mode": 0,
                                                "system_status": 4, "mavlink_version": 3}))
                next_heartbeat = t + HEARTBEAT_PERIOD_S
            if self.reconstructor.sysid is not None:
                req = self.requests.next_request(t)
                if req is not None:
                    self._send_request(req)
                if self.requests.ground_param_settled and not self.reconstructor.ground_settled:
                    log.info("sitl-camera: no %s: the ground is at HOME_POSITION's altitude", GROUND_PARAM)
                    self.reconstructor.set_ground_altitude(None)
            await asyncio.sleep(REQUEST_POLL_S)

    async def _frame_loop(self) -> None:
        period_us = 1e6 / self.frame_rate_hz
        t0: int | None = None
        k = 0
        while True:
            now = self._clock_us()
            latest, got = self.latest, self._latest_local_us
            silent_s = (now - (got if got is not None else self._started_us)) * 1e-6
            if latest is None or silent_s > LINK_SILENT_S:
                if self._streaming:
                    self._streaming = False
                    self.stats.silences += 1
                    log.warning("sitl-camera: no state from the autopilot for %.1f s: camera stream stopped",
                                silent_s)
                if silent_s > (self._give_up_s if latest is not None else self._first_state_timeout_s):
                    what = "no state from the autopilot" if latest is None else "the autopilot went silent"
                    self._finish(f"{what} for {silent_s:.1f} s ({self._heard_summary()})")
                    return
                await asyncio.sleep(IDLE_POLL_S)
                continue
            boot_now = self.reconstructor.clock.boot_us(now)
            if boot_now is None:
                await asyncio.sleep(IDLE_POLL_S)
                continue
            if not self._streaming:
                self._streaming = True
                log.info("sitl-camera: streaming (state from %s)", self.reconstructor.source)
            if t0 is None or self.reconstructor.clock.resets != self._clock_resets:
                # First frame, or the autopilot rebooted (its clock stepped back): a new grid.
                self._clock_resets = self.reconstructor.clock.resets
                t0, k = boot_now, 0
                self.streamer.schedule = FrameSchedule(self.frame_rate_hz)
            slot = t0 + round(k * period_us)
            if boot_now < slot:
                await asyncio.sleep((slot - boot_now) * 1e-6)
                continue
            self.stats.extrapolation_s.append(slot * 1e-6 - latest.time_s)
            self.stats.frames_due += 1
            self.streamer(predict(latest, slot * 1e-6), slot)
            k = int((boot_now - t0) // period_us) + 1

    def _heard_summary(self) -> str:
        rec = self.reconstructor
        parts = [f"autopilot {'system ' + str(rec.sysid) if rec.sysid is not None else 'not heard'}",
                 f"home {'locked' if rec.home is not None else 'missing'}",
                 f"{self.stats.datagrams} datagrams", f"{self.codec.stats.total_bad} malformed",
                 f"{rec.stats.bad_states} bad states"]
        return ", ".join(parts)
