"""The mock's asyncio shell: clock, physics tick, telemetry scheduler, MAVLink dispatch, report and tlog.

``MockRuntime`` wires the pure parts together and owns the only clock. The boot clock runs ``speed`` times
faster than the wall clock; every ``1/physics_rate_hz`` of it, the autopilot (``autopilot.Autopilot``) turns
the true vehicle state into a ``VehicleCommand``, ``vehicle.step`` advances the physics, the tick observers
run, ``result.LandingMonitor`` judges the flight, and due telemetry goes out. Ticks that fall behind the
clock are caught up (a backlog beyond ``CATCHUP_LIMIT_S`` of wall time slips the clock instead), and each
tick's lateness (wall time between when it was due and when it ran) is recorded for the benchmark. Whatever
the speed factor, a HEARTBEAT goes out at least every ``HEARTBEAT_WALL_PERIOD_S`` of wall time (MAVSDK drops
a link after 3 s of wall time without one; at --speed 0.1 the 1 Hz boot-clock stream alone is 10 s apart).

Ground truth (``--report``): a flight starts at liftoff (or at an air spawn) and ends at its touchdown or
collision, judged by ``result.LandingMonitor`` on the true state. The live mock never ends a flight on the
scenario's ``time_limit_s`` nor on distance (those are the lockstep simulator's notions): a result that
came after the time limit carries ``extra["exceeded_time_limit_s"]``. A flight still airborne when the mock
stops is reported ``aborted``.

Home (``home_ned_m``) is the camera's resting point below the spawn, ``gear_height_m`` above the ground:
telemetry's local frame has its origin there (PX4's EKF origin), the report uses the scenario frame.

Use in tests (bind port 0 and let MAVSDK connect out with ``udpout://127.0.0.1:PORT``)::

    async with MockRuntime(scenario, links=["udpin://127.0.0.1:0"], speed=4.0) as mock:
        port = mock.port
        ...

Camera hook: ``add_tick_observer(fn)`` registers ``fn(state: VehicleState, time_us: int)``, called after
every physics tick with the true state and the boot time in µs (the time base telemetry is stamped in).
It runs inside the event loop, so it must be quick (hand heavy work to a queue); exceptions are logged and
counted, never fatal. It returns a function that removes the observer.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import random
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import TracebackType

from sitl_mock import estimator_model
from sitl_mock.auto_profiles import distance_sensor_m
from sitl_mock.autopilot import Autopilot
from sitl_mock.autopilot_types import (
    AutopilotConfig,
    CommandRequest,
    MissionCurrent,
    MissionReached,
    ModeChange,
    StatusText,
)
from sitl_mock.estimator_model import EstimatorError, EstimatorParams
from sitl_mock.fidelity import Fidelity
from sitl_mock.ftp import FtpServer
from sitl_mock.mavlink_io import (
    COMPONENT_ID,
    SYSTEM_ID,
    Address,
    Codec,
    InAttitudeTarget,
    Inbound,
    InCommand,
    InFtp,
    InMission,
    InParamRequestList,
    InParamRequestRead,
    InParamSet,
    InPing,
    InPositionTarget,
    InTimesync,
    UdpLink,
    open_link,
    parse_link_url,
)
from sitl_mock.mission import MissionProtocol, Reply
from sitl_mock.mock_config import MockConfig, load_mock_config
from sitl_mock.px4_enums import FlightMode, MavResult
from sitl_mock.px4_params import ParamError, ParamStore, ParamType, spec
from sitl_mock.report_file import write_results
from sitl_mock.result import EndReason, LandingMonitor, LandingResult
from sitl_mock.scenario import Scenario
from sitl_mock.telemetry import (
    MSG_IDS,
    MSG_NAMES,
    BatteryModel,
    ImuModel,
    OutMsg,
    Snapshot,
    TelemetrySchedule,
    autopilot_version,
    build,
    decode_param_wire,
    heartbeat,
    param_value,
)
from sitl_mock.tlog import TlogWriter
from sitl_mock.vehicle import StepEvent, VehicleCommand, VehicleState, initial_state, step

log = logging.getLogger(__name__)

CATCHUP_LIMIT_S = 0.5  # wall seconds of backlog the loop catches up on; a longer stall slips the clock
YIELD_EVERY_TICKS = 25  # while catching up, let the event loop handle datagrams this often
LATENESS_SAMPLES = 20000  # ring buffer of tick lateness for the benchmark
HEARTBEAT_WALL_PERIOD_S = 1.0  # longest wall-time gap between heartbeats (MAVSDK's link timeout is 3 s)
# PX4 sends HEARTBEAT strictly at its stream rate (1 Hz), not on a mode or arming change, so a client sees a
# change up to 1 s late. True sends one more at once (a test that wants speed may set it).
HEARTBEAT_ON_CHANGE = False
MISSION_CURRENT_PERIOD_S = 1.0  # PX4's mission manager repeats MISSION_CURRENT at 1 Hz (and sends it on change)
MISSION_REACHED_REPEATS = 10  # ... and the last MISSION_ITEM_REACHED with it this many more times
# Streams PX4 sends only when their content changes, whatever their configured rate: GPS_GLOBAL_ORIGIN goes out
# when the EKF origin is set or moves (mavlink's GPS_GLOBAL_ORIGIN stream), in SITL once at boot, before any
# client listens (tests/px4/test_px4_differential.py saw none in a whole flight). The mock's origin never
# moves: at Fidelity.PX4 it sends these once, then on request only.
ON_CHANGE_STREAMS = frozenset({"GPS_GLOBAL_ORIGIN"})
MAV_CMD_MISSION_START = 300
MAV_CMD_DO_SET_MISSION_CURRENT = 224
UID = 0x4D4F434B  # "MOCK", AUTOPILOT_VERSION.uid

MAV_CMD_GET_MESSAGE_INTERVAL = 510
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520

# Messages that name a target system and component; the mock acts only on those addressed to it (or to all).
_ADDRESSED = (InCommand, InAttitudeTarget, InPositionTarget, InParamRequestList, InParamRequestRead, InParamSet,
              InMission, InFtp)

TickObserver = Callable[[VehicleState, int], None]
FrameObserver = Callable[[bytes, str], None]
InputFilter = Callable[[Inbound], bool]


class SimClock:
    """Boot clock in µs, ``speed`` times the wall clock's pace (monotonic)."""

    def __init__(self, speed: float) -> None:
        if not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(f"speed must be a positive number, got {speed}")
        self.speed = speed
        self._t0 = time.monotonic()

    def now_us(self) -> int:
        """Boot time now."""
        return int((time.monotonic() - self._t0) * self.speed * 1e6)

    def slip(self, boot_us: int) -> None:
        """Hold the boot clock back by ``boot_us`` (after a stall, so boot time never jumps)."""
        self._t0 += boot_us / (self.speed * 1e6)

    def wall_of(self, boot_us: int) -> float:
        """The monotonic wall time at which the boot clock reads ``boot_us``."""
        return self._t0 + boot_us / (self.speed * 1e6)


@dataclass
class RuntimeStats:
    """Counters and samples the tests and the benchmark read."""

    ticks: int = 0
    clock_slips: int = 0  # wake-ups that could not catch up and dropped boot time
    lateness_s: deque[float] = field(default_factory=lambda: deque(maxlen=LATENESS_SAMPLES))
    wake_lateness_s: deque[float] = field(default_factory=lambda: deque(maxlen=LATENESS_SAMPLES))
    sent_by_name: dict[str, int] = field(default_factory=dict)
    bytes_sent: int = 0
    datagrams_received: int = 0
    not_for_us: int = 0
    dropped_by_filter: int = 0
    observer_errors: int = 0
    param_refusals: int = 0
    report_errors: int = 0
    malformed_commands: int = 0  # COMMAND_INT/LONG frames PX4 refuses by their markers (answered DENIED)
    params_out_of_range: int = 0  # PARAM_SETs stored although outside the documented range (PX4 stores them)
    ftp_requests: int = 0
    wall_heartbeats: int = 0  # heartbeats sent because the boot-clock stream was slower than the wall limit


def spawn_state(scenario: Scenario, spawn: str) -> VehicleState:
    """The vehicle at the scenario's start: hovering there (``air``) or on the ground below it (``ground``)."""
    s = scenario.start
    yaw = math.radians(s.yaw_deg)
    if spawn == "air":
        return initial_state(scenario.vehicle, s.position_ned_m, s.velocity_ned_m_s, yaw)
    if spawn == "ground":
        p = s.position_ned_m
        return initial_state(scenario.vehicle, (p[0], p[1], -scenario.vehicle.gear_height_m), yaw_rad=yaw)
    raise ValueError(f"spawn must be 'air' or 'ground', got {spawn!r}")


class MockRuntime:
    """One mock autopilot: links, clock, physics and autopilot; start/stop or ``async with``.

    ``spawn``: "ground" (disarmed below the scenario's start) or "air" (armed, hovering in Hold at it).
    ``speed``: boot-clock rate over wall-clock rate. ``links``: udpin/udpout URLs (default: mock.yaml's,
    PX4 SITL's 14540/14550). ``report_path``: JSON array of LandingResult, rewritten after each result.
    ``tlog_path``: .tlog of all traffic. ``param_overrides``: PX4 parameters at boot (on top of mock.yaml).
    ``seed``: IMU and estimator noise seed (default: the scenario's noise seed, else 0).
    ``crash_on_collision``: stop the motors when LandingMonitor reports a collision. ``fidelity``: "px4"
    (PX4 SITL's estimator error, profiles and streams) or "ideal" (the truth, instantaneous); default:
    mock.yaml's. The vehicle flown is ``scenario.vehicle``: parse scenarios with
    ``mock_config.mock_scenario``/``load_mock_scenario`` to get mock.yaml's (PX4 SIH's) vehicle.
    """

    def __init__(
        self,
        scenario: Scenario,
        config: MockConfig | None = None,
        *,
        spawn: str = "ground",
        speed: float = 1.0,
        links: Sequence[str] | None = None,
        report_path: Path | None = None,
        tlog_path: Path | None = None,
        param_overrides: dict[str, float] | None = None,
        seed: int | None = None,
        crash_on_collision: bool = True,
        fidelity: Fidelity | str | None = None,
    ) -> None:
        self.scenario = scenario
        self.config = config if config is not None else load_mock_config()
        self.fidelity = Fidelity.parse(fidelity) if fidelity is not None else self.config.fidelity
        self.clock = SimClock(speed)
        self._link_specs = [parse_link_url(u) for u in (links if links is not None else self.config.links)]
        self._report_path = report_path
        self._tlog_path = tlog_path
        self._crash_on_collision = crash_on_collision
        self.tick_us = round(1e6 / self.config.physics_rate_hz)
        self.stats = RuntimeStats()
        self.codec = Codec()
        self.params = ParamStore({**self.config.px4_params, **(param_overrides or {})})
        self.schedule = TelemetrySchedule(self.config.rates_for(self.fidelity))
        self.state = spawn_state(scenario, spawn)
        p = self.state.position_ned_m
        # Home = where the camera rests on the ground below the spawn (PX4 takes home, and its EKF origin,
        # at the vehicle's position on the ground): a landed vehicle then reads z = 0, relative_alt = 0.
        self.home_ned_m = (p[0], p[1], -scenario.vehicle.gear_height_m)
        self.autopilot = Autopilot(
            AutopilotConfig(scenario.vehicle, self.config.origin, self.home_ned_m, fidelity=self.fidelity),
            self.params, self.state, armed=(spawn == "air"),
        )
        noise_seed = seed if seed is not None else (scenario.noise.seed if scenario.noise else 0)
        self._imu = ImuModel(scenario.vehicle, random.Random(noise_seed))
        # The position estimate's error (zero at Fidelity.IDEAL) and the GPS receiver's noise, own streams.
        self.estimator_params = EstimatorParams() if self.fidelity is Fidelity.PX4 else EstimatorParams.ideal()
        self.estimate = EstimatorError()
        self._est_rng = random.Random(1_000_003 * noise_seed + 17)
        self._gps_rng = random.Random(1_000_033 * noise_seed + 29)
        self._last_cmd: VehicleCommand | None = None
        self._battery = BatteryModel(scenario.vehicle.hover_thrust)
        self.time_us = 0
        self.results: list[LandingResult] = []
        self._monitor: LandingMonitor | None = self._new_monitor() if not self.state.on_ground else None
        self._observers: list[TickObserver] = []
        self._frame_observers: list[FrameObserver] = []
        self.input_filter: InputFilter | None = None
        self._links: list[UdpLink] = []
        self._tlog: TlogWriter | None = None
        self._task: asyncio.Task[None] | None = None
        self._unix0_us = 0
        self._last_heartbeat_wall = -math.inf  # monotonic time of the last HEARTBEAT sent
        self.heartbeat_on_change = HEARTBEAT_ON_CHANGE
        self.missions = MissionProtocol()
        self._ftp = FtpServer()
        self._next_mission_current_us = 0
        self._last_reached: int | None = None
        self._reached_repeats = 0

    # ----------------------------------------------------------------- lifecycle
    async def start(self) -> None:
        """Open the links and start the clock and the physics task."""
        if self._task is not None:
            raise RuntimeError("mock already started")
        self._unix0_us = time.time_ns() // 1000
        if self._tlog_path is not None:
            self._tlog = TlogWriter(self._tlog_path)
        try:
            for s in self._link_specs:
                self._links.append(await open_link(s, self._on_datagram))
        except OSError:
            self._close_links()
            raise
        self.clock = SimClock(self.clock.speed)
        self._task = asyncio.create_task(self._run(), name="sitl-mock-physics")
        self._task.add_done_callback(self._physics_ended)
        log.info("sitl-mock up: %s", ", ".join(self.link_descriptions()))

    async def stop(self) -> None:
        """Stop the physics, close the links, finish the report and the tlog. Safe to call twice."""
        task, self._task = self._task, None
        try:
            if task is not None:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task  # re-raises a crash of the physics loop, after the cleanup below
        finally:
            links = list(self._links)
            self._close_links()
            for link in links:
                await link.wait_closed()
            if self._monitor is not None:
                self.results.append(self._monitor.end_without_landing(
                    self.state.time_s, EndReason.ABORTED, "mock shut down before the flight ended"))
                self._monitor = None
            self._write_report()
            if self._tlog is not None:
                self._tlog.close()
                self._tlog = None

    @staticmethod
    def _physics_ended(task: asyncio.Task[None]) -> None:
        # The physics loop never returns on its own: an exception here is a bug, and it must be loud (stop()
        # re-raises it too) rather than a mock that silently stops flying.
        if not task.cancelled() and task.exception() is not None:
            log.critical("physics loop died", exc_info=task.exception())

    async def __aenter__(self) -> MockRuntime:
        await self.start()
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                        tb: TracebackType | None) -> None:
        await self.stop()

    def _close_links(self) -> None:
        for link in self._links:
            link.close()
        self._links = []

    @property
    def port(self) -> int:
        """The local port of the first ``udpin`` link (the one tests connect to)."""
        for link in self._links:
            if link.spec.kind == "udpin":
                return link.local_port
        raise RuntimeError("no udpin link")

    def link_descriptions(self) -> list[str]:
        """Human-readable link list (bound ports resolved)."""
        out = []
        for link in self._links:
            if link.spec.kind == "udpin":
                out.append(f"udpin://{link.spec.host}:{link.local_port}")
            else:
                out.append(f"{link.spec.url} (from local port {link.local_port})")
        return out

    # ----------------------------------------------------------------- hooks
    def add_tick_observer(self, fn: TickObserver) -> Callable[[], None]:
        """Call ``fn(state, time_us)`` after every physics tick; returns the function that removes it."""
        self._observers.append(fn)

        def remove() -> None:
            if fn in self._observers:
                self._observers.remove(fn)

        return remove

    def add_frame_observer(self, fn: FrameObserver) -> Callable[[], None]:
        """Call ``fn(frame, name)`` with every MAVLink frame the mock sends; returns the remover."""
        self._frame_observers.append(fn)

        def remove() -> None:
            if fn in self._frame_observers:
                self._frame_observers.remove(fn)

        return remove

    def advance(self, seconds: float) -> None:
        """Run ``seconds`` of mock time at once, tick by tick, without the wall clock (lockstep): for tools
        and tests that measure the mock's behaviour deterministically. Not while the mock is started."""
        if self._task is not None:
            raise RuntimeError("advance() is for a mock that is not started")
        for _ in range(round(seconds * 1e6 / self.tick_us)):
            self._tick(self.time_us + self.tick_us)

    async def wait_until(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Wait (wall time) until ``predicate()``; TimeoutError naming ``what`` otherwise."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                raise TimeoutError(f"{what} not reached within {timeout_s} s (mock time {self.time_us / 1e6:.2f} s)")
            await asyncio.sleep(0.01)

    # ----------------------------------------------------------------- physics loop
    async def _run(self) -> None:
        next_us = self.time_us + self.tick_us
        while True:
            guard = self._heartbeat_needs_wall_guard()
            if guard:
                self._heartbeat_on_wall_clock()
            now_us = self.clock.now_us()
            if now_us < next_us:
                wake = self.clock.wall_of(next_us)
                if guard:
                    wake = min(wake, self._last_heartbeat_wall + HEARTBEAT_WALL_PERIOD_S)
                await asyncio.sleep(max(0.0, wake - time.monotonic()))
                continue
            behind_s = (now_us - next_us) / (self.clock.speed * 1e6)
            if behind_s > CATCHUP_LIMIT_S:
                # The machine stalled for longer than we catch up on: hold the boot clock back (counted)
                # instead of bursting through stale ticks, so boot time never jumps.
                self.stats.clock_slips += 1
                self.clock.slip(now_us - next_us)
                now_us = next_us
            ran = 0
            while next_us <= now_us:
                # Lateness: how long after its due wall time the tick began (the first of a batch is the
                # wake-up lateness, comparable to any process's timer jitter; the rest is catching up).
                late = time.monotonic() - self.clock.wall_of(next_us)
                self.stats.lateness_s.append(late)
                if ran == 0:
                    self.stats.wake_lateness_s.append(late)
                self._tick(next_us)
                next_us += self.tick_us
                ran += 1
                if ran % YIELD_EVERY_TICKS == 0:
                    await asyncio.sleep(0)  # let datagrams in while catching up
            await asyncio.sleep(0)

    def _tick(self, t_us: int) -> None:
        dt = self.tick_us * 1e-6
        self.time_us = t_us
        cmd = self.autopilot.update(self.state, t_us, dt)
        wind = self.scenario.wind.at(self.state.time_s)
        was_on_ground = self.state.on_ground
        self.state, event = step(self.scenario.vehicle, self.state, cmd, dt, wind)
        self._last_cmd = cmd
        self.estimate = estimator_model.step(self.estimator_params, self.estimate, dt, not self.state.on_ground,
                                             self._est_rng)
        self.stats.ticks += 1
        self._imu.observe(self.state)
        self._battery.update(cmd.thrust, self.autopilot.armed, dt)
        self._judge(was_on_ground, event)
        for fn in list(self._observers):
            try:
                fn(self.state, t_us)
            except Exception:
                self.stats.observer_errors += 1
                log.exception("tick observer failed")
        self._flush_events()
        for name in self.schedule.due(t_us):
            self._broadcast(self._build(name))
            if name in ON_CHANGE_STREAMS and self.fidelity is Fidelity.PX4:
                self.schedule.set_interval(MSG_IDS[name], -1.0)
        if t_us >= self._next_mission_current_us:
            self._next_mission_current_us = t_us + round(MISSION_CURRENT_PERIOD_S * 1e6)
            self._broadcast(self._mission_current())
            if self._last_reached is not None and self._reached_repeats < MISSION_REACHED_REPEATS:
                # PX4 repeats the last MISSION_ITEM_REACHED with MISSION_CURRENT, 10 more times.
                self._reached_repeats += 1
                self._broadcast(OutMsg("MISSION_ITEM_REACHED", {"seq": self._last_reached}))

    def _heartbeat_needs_wall_guard(self) -> bool:
        """True when the boot-clock heartbeat stream is slower in wall time than HEARTBEAT_WALL_PERIOD_S
        (speed factors below 1 at the 1 Hz default, or the stream switched off)."""
        interval_us = self.schedule.interval_us("HEARTBEAT")
        return interval_us is None or interval_us / (self.clock.speed * 1e6) > HEARTBEAT_WALL_PERIOD_S

    def _heartbeat_on_wall_clock(self) -> None:
        # The streams run on the boot clock; below speed 1 the heartbeat alone must keep wall-clock pace.
        if time.monotonic() - self._last_heartbeat_wall >= HEARTBEAT_WALL_PERIOD_S:
            self.stats.wall_heartbeats += 1
            self._broadcast(heartbeat(self.autopilot))

    def _new_monitor(self) -> LandingMonitor:
        v = self.scenario.vehicle
        # No divergence radius: a live vehicle may fly anywhere, and its touchdown there is still a result.
        return LandingMonitor(self.scenario.name, self.scenario.target_ned_m, self.scenario.obstacles,
                              v.radius_m, math.inf, start_time_s=self.state.time_s,
                              pads_ned_m=tuple(p.position_ned_m for p in self.scenario.pads))

    def _judge(self, was_on_ground: bool, event: StepEvent | None) -> None:
        if self._monitor is None and was_on_ground and not self.state.on_ground:
            self._monitor = self._new_monitor()  # a new flight begins at liftoff
        if self._monitor is None:
            return
        result = self._monitor.observe(self.state, event)
        if result is None:
            return
        self._monitor = None
        limit = self.scenario.time_limit_s
        if result.time_s > limit:  # kept, not cut: the limit is the lockstep simulator's, not a live one's
            result = replace(result, extra={**result.extra, "exceeded_time_limit_s": limit})
        bad = self.autopilot.counters.summary()
        if bad:  # a client's bad setpoints show in its results (counts since boot)
            result = replace(result, extra={**result.extra, **bad})
        self.results.append(result)
        log.info("flight ended: %s", result.to_json())
        if result.collided and self._crash_on_collision and self.autopilot.armed:
            self.autopilot.crash(result.detail, self.time_us)
        self._write_report()

    def _write_report(self) -> None:
        if self._report_path is None:
            return
        if not write_results(self._report_path, self.results):
            self.stats.report_errors += 1

    # ----------------------------------------------------------------- sending
    def _snapshot(self, with_imu: bool, with_gps: bool = False) -> Snapshot:
        st = self.state
        gps = (estimator_model.gps_sample(self.estimator_params, st.position_ned_m, st.velocity_ned_m_s,
                                          self._gps_rng) if with_gps else None)
        return Snapshot(
            time_us=self.time_us,
            unix_time_us=self._unix0_us + self.time_us,
            state=self.state,
            autopilot=self.autopilot,
            origin=self.config.origin,
            home_ned_m=self.home_ned_m,
            imu=self._imu.sample(self.state, self.config.origin.alt_amsl_m) if with_imu else None,
            battery=self._battery,
            errors_comm=self.codec.stats.total_bad,
            estimate=self.estimate,
            gps=gps,
            command=self._last_cmd,
            distance_m=distance_sensor_m(self.scenario.vehicle, st),
            accel_ned_m_s2=self._imu.accel_ned_m_s2,
            fidelity=self.fidelity,
        )

    def _build(self, name: str) -> OutMsg:
        # The IMU and GPS samples (and their noise draws) are made only for the messages that carry them.
        return build(name, self._snapshot(with_imu=name == "HIGHRES_IMU", with_gps=name == "GPS_RAW_INT"))

    def _send_frame(self, frame: bytes, name: str, links: Sequence[UdpLink] | None = None,
                    addr: Address | None = None) -> None:
        if name == "HEARTBEAT" and links is None:
            self._last_heartbeat_wall = time.monotonic()
        self.stats.sent_by_name[name] = self.stats.sent_by_name.get(name, 0) + 1
        self.stats.bytes_sent += len(frame)
        if self._tlog is not None:
            self._tlog.write(self._unix0_us + self.time_us, frame)
        for fn in self._frame_observers:
            fn(frame, name)
        for link in links if links is not None else self._links:
            if addr is not None:
                link.send_to(frame, addr)
            else:
                link.send(frame)

    def _broadcast(self, msg: OutMsg, links: Sequence[UdpLink] | None = None) -> None:
        self._send_frame(self.codec.encode(msg), msg.name, links)

    def _flush_events(self) -> None:
        for ev in self.autopilot.take_events():
            if isinstance(ev, ModeChange):
                if self.heartbeat_on_change:
                    self._broadcast(heartbeat(self.autopilot))
            elif isinstance(ev, StatusText):
                log.info("STATUSTEXT %s", ev.text)
                self._send_statustext(int(ev.severity), ev.text)
            elif isinstance(ev, MissionCurrent):
                self.missions.current_seq = ev.seq
                self._broadcast(self._mission_current())
            elif isinstance(ev, MissionReached):
                self._last_reached, self._reached_repeats = ev.seq, 0
                self._broadcast(OutMsg("MISSION_ITEM_REACHED", {"seq": ev.seq}))

    def _send_statustext(self, severity: int, text: str) -> None:
        for frame in self.codec.statustext_frames(severity, text):  # PX4's 50-byte chunks
            self._send_frame(frame, "STATUSTEXT")

    def _mission_current(self) -> OutMsg:
        # PX4: total is UINT16_MAX without a mission; mission_state 1 = no mission, 2 not started, 3 active,
        # 5 complete (MISSION_STATE).
        n = len(self.missions.mission)
        ap = self.autopilot
        if n == 0:
            state = 1
        elif ap.mission_finished:
            state = 5
        elif ap.mode is FlightMode.MISSION and ap.armed:
            state = 3
        else:
            state = 2
        return OutMsg("MISSION_CURRENT", {"seq": ap.mission_seq if n else 0, "total": n if n else 65535,
                                          "mission_state": state,
                                          "mission_mode": 1 if ap.mode is FlightMode.MISSION else 0})

    # ----------------------------------------------------------------- receiving
    def _on_datagram(self, link: UdpLink, data: bytes, addr: Address) -> None:
        self.stats.datagrams_received += 1
        if self._tlog is not None:
            self._tlog.write(self._unix0_us + self.time_us, data)
        for msg in self.codec.decode(data):
            if self.input_filter is not None and self.input_filter(msg):
                self.stats.dropped_by_filter += 1
                continue
            self._dispatch(link, msg)
        self._flush_events()

    @staticmethod
    def _for_us(target_system: int, target_component: int) -> bool:
        return target_system in (0, SYSTEM_ID) and target_component in (0, COMPONENT_ID)

    def _dispatch(self, link: UdpLink, msg: Inbound) -> None:
        reply = [link]
        if isinstance(msg, _ADDRESSED) and not self._for_us(msg.target_system, msg.target_component):
            self.stats.not_for_us += 1  # another system's or component's message: ignored, like PX4
            return
        if isinstance(msg, InCommand):
            follow: list[OutMsg] = []
            if msg.wire_error is not None:
                self.stats.malformed_commands += 1
                log.warning("command %d denied: %s", msg.request.command, msg.wire_error)
                result = MavResult.DENIED
            else:
                result, follow = self._command(msg.request)
            ack = OutMsg("COMMAND_ACK", {"command": msg.request.command, "result": int(result), "progress": 0,
                                         "result_param2": 0, "target_system": msg.src.sysid,
                                         "target_component": msg.src.compid})
            self._broadcast(ack, reply)
            for out in follow:
                self._broadcast(out, reply)
        elif isinstance(msg, InAttitudeTarget):
            self.autopilot.offer_attitude_target(msg.target, self.time_us)
        elif isinstance(msg, InPositionTarget):
            self.autopilot.offer_position_target(msg.target, self.time_us)
        elif isinstance(msg, InParamRequestList):
            for i, s in enumerate(self.params):
                self._broadcast(param_value(s, self.params.raw(s.name), len(self.params), i), reply)
        elif isinstance(msg, InParamRequestRead):
            self._param_read(msg, reply)
        elif isinstance(msg, InParamSet):
            self._param_set(msg, reply)
        elif isinstance(msg, InTimesync):
            if msg.tc1 == 0:  # a request: answer with our boot clock in ns (never 0, that means "request")
                now_ns = max(1, self.clock.now_us() * 1000)
                self._broadcast(OutMsg("TIMESYNC", {"tc1": now_ns, "ts1": msg.ts1}), reply)
        elif isinstance(msg, InMission):
            self._mission(msg, reply)
        elif isinstance(msg, InFtp):
            self.stats.ftp_requests += 1
            self._broadcast(OutMsg("FILE_TRANSFER_PROTOCOL", {
                "target_network": 0, "target_system": msg.src.sysid, "target_component": msg.src.compid,
                "payload": list(self._ftp.reply(msg.payload))}), reply)
        elif isinstance(msg, InPing) and msg.target_system == 0:
            self._broadcast(OutMsg("PING", {"time_usec": msg.time_usec, "seq": msg.seq,
                                            "target_system": msg.src.sysid,
                                            "target_component": msg.src.compid}), reply)

    def _command(self, req: CommandRequest) -> tuple[MavResult, list[OutMsg]]:
        """Commands the shell answers itself (message intervals and requests); the rest go to the autopilot."""
        p = req.params
        if req.command == MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = math.isfinite(p[0]) and self.schedule.set_interval(int(p[0]), p[1])
            return (MavResult.ACCEPTED if ok else MavResult.UNSUPPORTED), []
        if req.command == MAV_CMD_GET_MESSAGE_INTERVAL:
            if not math.isfinite(p[0]) or int(p[0]) not in MSG_NAMES:
                return MavResult.UNSUPPORTED, []
            interval = self.schedule.interval_us(MSG_NAMES[int(p[0])])
            return MavResult.ACCEPTED, [OutMsg("MESSAGE_INTERVAL", {"message_id": int(p[0]),
                                                                    "interval_us": interval or -1})]
        if req.command == MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = int(p[0]) if math.isfinite(p[0]) else -1
            if not self.missions.set_current(seq):
                return MavResult.DENIED, []
            self.autopilot.set_mission_current(seq)
            return MavResult.ACCEPTED, []
        if req.command == MAV_CMD_MISSION_START:
            return self.autopilot.handle_command(CommandRequest(176, (1.0, 4.0, 4.0, *p[3:])), self.time_us), []
        if req.command == MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return MavResult.ACCEPTED, [autopilot_version(UID)]
        if req.command == MAV_CMD_REQUEST_MESSAGE:
            if not math.isfinite(p[0]):
                return MavResult.DENIED, []
            msg_id = int(p[0])
            if msg_id == MSG_IDS["AUTOPILOT_VERSION"]:
                return MavResult.ACCEPTED, [autopilot_version(UID)]
            name = MSG_NAMES.get(msg_id)
            if name is None:
                return MavResult.UNSUPPORTED, []
            return MavResult.ACCEPTED, [self._build(name)]
        return self.autopilot.handle_command(req, self.time_us), []

    def _param_read(self, msg: InParamRequestRead, reply: Sequence[UdpLink]) -> None:
        """PARAM_REQUEST_READ by index (>= 0) or name; PX4 main answers an unknown one with PARAM_ERROR
        DOES_NOT_EXIST (older PX4 stayed silent and the client timed out)."""
        if msg.target_system != SYSTEM_ID:
            self.stats.not_for_us += 1
            return
        try:
            s = self.params.by_index(msg.index) if msg.index >= 0 else spec(msg.name)
        except ParamError:
            self._param_error(msg.src.sysid, msg.src.compid, msg.name if msg.index < 0 else "", msg.index, 1,
                              reply)
            return
        self._broadcast(param_value(s, self.params.raw(s.name), len(self.params), self.params.index_of(s.name)),
                        reply)

    def _param_error(self, sysid: int, compid: int, name: str, index: int, error: int,
                     reply: Sequence[UdpLink]) -> None:
        self.stats.param_refusals += 1
        self._broadcast(OutMsg("PARAM_ERROR", {"target_system": sysid, "target_component": compid,
                                               "param_id": name, "param_index": index, "error": error}), reply)

    def _param_set(self, msg: InParamSet, reply: Sequence[UdpLink]) -> None:
        """PARAM_SET as PX4's mavlink_parameters handles it: only for our system id; unknown name → PARAM_ERROR
        DOES_NOT_EXIST, a type other than INT32/REAL32 → TYPE_UNSUPPORTED, the other of the two → TYPE_MISMATCH;
        otherwise the value is stored whatever its range and PARAM_VALUE answers at once."""
        if msg.target_system != SYSTEM_ID:
            self.stats.not_for_us += 1
            return
        try:
            s = spec(msg.name)
        except ParamError:
            self._param_error(msg.src.sysid, msg.src.compid, msg.name, -1, 1, reply)  # DOES_NOT_EXIST
            return
        if msg.param_type not in (ParamType.INT32.value, ParamType.REAL32.value):
            self._param_error(msg.src.sysid, msg.src.compid, msg.name, -1, 6, reply)  # TYPE_UNSUPPORTED
            return
        if msg.param_type != s.type.value:
            self._param_error(msg.src.sysid, msg.src.compid, msg.name, -1, 7, reply)  # TYPE_MISMATCH
            return
        try:
            self.params.set(s.name, decode_param_wire(msg.wire_value, msg.param_type))
        except ParamError:  # cannot happen for a decoded INT32/REAL32 value; answered with the old value
            self.stats.param_refusals += 1
        if s.name in self.params.out_of_range():
            self.stats.params_out_of_range += 1
            log.warning("parameter %s set to %s, outside its range: the mock uses %s", s.name,
                        self.params.raw(s.name), self.params.get(s.name))
        self._broadcast(param_value(s, self.params.raw(s.name), len(self.params), self.params.index_of(s.name)),
                        reply)

    def _mission(self, msg: InMission, reply: Sequence[UdpLink]) -> None:
        """The mission protocol (``mission.MissionProtocol``); a new mission goes to the autopilot."""
        src = (msg.src.sysid, msg.src.compid)
        mp = self.missions
        out: list[Reply]
        if msg.name == "MISSION_COUNT":
            out = mp.on_count(src, msg.value, msg.mission_type)
        elif msg.name in ("MISSION_ITEM", "MISSION_ITEM_INT"):
            assert msg.item is not None
            out = mp.on_item(src, msg.item, msg.name == "MISSION_ITEM_INT")
        elif msg.name == "MISSION_REQUEST_LIST":
            out = mp.on_request_list(src, msg.mission_type)
        elif msg.name in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
            out = mp.on_request(src, msg.value, msg.mission_type, msg.name == "MISSION_REQUEST_INT")
        elif msg.name == "MISSION_CLEAR_ALL":
            out = mp.on_clear_all(src, msg.mission_type)
        elif msg.name == "MISSION_SET_CURRENT":
            if mp.set_current(msg.value):
                self.autopilot.set_mission_current(msg.value)
                out = []
            else:
                out = [Reply("MISSION_ACK", {"type": 13, "mission_type": 0}, src)]  # INVALID_SEQUENCE
        else:  # MISSION_ACK from the client ends a download; nothing to answer
            out = []
        if mp.changed:
            mp.changed = False
            if self.autopilot.mission != mp.mission:
                self._last_reached = None  # PX4 forgets the last reached item with a new mission
                self.autopilot.set_mission(mp.mission, mp.current_seq)
        for r in out:
            fields = dict(r.fields)
            if r.name != "MISSION_CURRENT":
                fields.update({"target_system": r.to[0], "target_component": r.to[1]})
            self._broadcast(OutMsg(r.name, fields), reply)
        self._flush_events()
