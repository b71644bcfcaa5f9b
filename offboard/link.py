"""The link to the autopilot: the one module that imports MAVSDK (4.x, ``mavsdk.asyncio``).

``Link.connect(url)`` opens a MAVSDK connection (``udpin://0.0.0.0:14540``, PX4 SITL's offboard-API port, by
default; ``udpout://HOST:PORT``, ``tcpout://HOST:PORT``, ``serial:///dev/ttyX:BAUD`` too), waits for an
autopilot within a timeout and starts one pump task per telemetry stream, each writing a timestamped latest
value into ``Telemetry`` (and calling the registered listeners, e.g. the pipeline's attitude and IMU inputs):

- attitude quaternion (FRD→NED) with the autopilot's boot-clock stamp (ATTITUDE_QUATERNION.time_boot_ms) and
  the body rates (rad/s) of the same stream; IMU specific force and rates (HIGHRES_IMU, boot-clock stamp);
- armed, flight mode (from the HEARTBEAT: PX4 sends it at 1 Hz, so a mode change shows up to 1 s late),
  landed state, health, status texts;
- the autopilot's own position estimate (LOCAL_POSITION_NED), kept only so that mission steps (take off, go
  to a point) know when the autopilot got there: the law never sees it — only the camera and the IMU.

Errors are ours, not MAVSDK's: ``LinkError`` and its subclasses name what failed and MAVSDK's result.
Every wait is bounded. ``exit_offboard_blocking`` may be called from any thread (the watchdog's): it uses
MAVSDK's synchronous plugins, so it works while the asyncio loop is blocked.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Coroutine
from dataclasses import dataclass, field
from typing import Any

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.exceptions import MavsdkError
from mavsdk.plugins.action import Action
from mavsdk.plugins.telemetry import FlightMode, LandedState

from offboard.setpoint import AttitudeSetpoint
from offboard.vec import Vec3

log = logging.getLogger(__name__)

Quat = tuple[float, float, float, float]

DEFAULT_URL = "udpin://0.0.0.0:14540"
STATUS_TEXTS_KEPT = 50
EARTH_RADIUS_M = 6_371_000.0


class LinkError(RuntimeError):
    """Something the autopilot link could not do; the message says what and why."""


class ConnectError(LinkError):
    """The connection could not be opened (bad URL, port in use, device missing)."""


class NoAutopilotError(LinkError):
    """No autopilot heartbeat (or no healthy autopilot) within the timeout."""


class CommandError(LinkError):
    """The autopilot refused or did not answer a command; ``result`` is MAVSDK's result name."""

    def __init__(self, what: str, result: str, detail: str = "") -> None:
        super().__init__(f"{what}: {result}" + (f" ({detail})" if detail else ""))
        self.what, self.result = what, result


@dataclass(frozen=True, slots=True)
class AttitudeSample:
    """Attitude (w, x, y, z, FRD→NED) and body rates (FRD, rad/s) at ``time_s`` (autopilot boot clock, s);
    ``arrival_s`` is the host's monotonic clock when it arrived."""

    time_s: float
    q_wxyz: Quat
    rate_body_rad_s: Vec3
    arrival_s: float


@dataclass(frozen=True, slots=True)
class ImuSample:
    """IMU specific force (FRD, m/s²; −g on z at rest) and rates (FRD, rad/s) at ``time_s`` (boot clock)."""

    time_s: float
    accel_body_frd_m_s2: Vec3
    rate_body_rad_s: Vec3
    arrival_s: float


@dataclass
class Telemetry:
    """The latest value of each stream and when it arrived (host monotonic s). Written only by the pumps."""

    attitude: AttitudeSample | None = None
    imu: ImuSample | None = None
    armed: bool | None = None
    flight_mode: str = "UNKNOWN"
    landed_state: str = "UNKNOWN"
    health_ok: bool = False
    # The autopilot's estimate (local NED, origin at its home/EKF origin): for mission steps, never for the law.
    position_ned_m: Vec3 | None = None
    velocity_ned_m_s: Vec3 | None = None
    status_texts: deque[str] = field(default_factory=lambda: deque(maxlen=STATUS_TEXTS_KEPT))
    arrival_s: dict[str, float] = field(default_factory=dict)
    mode_changes: list[tuple[float, str]] = field(default_factory=list)  # (arrival, new mode)

    def age_s(self, stream: str, now_s: float) -> float:
        """Seconds since ``stream`` last delivered (inf if never)."""
        t = self.arrival_s.get(stream)
        return math.inf if t is None else now_s - t


def _register(listeners: list[Any], listener: Any) -> Callable[[], None]:
    listeners.append(listener)

    def remove() -> None:
        if listener in listeners:
            listeners.remove(listener)

    return remove


def _enum_name(enum: Any, value: Any) -> str:
    try:
        return str(enum(int(value)).name)
    except (ValueError, TypeError):
        return str(getattr(value, "name", value))


def _result_name(exc: BaseException) -> str:
    r = getattr(exc, "result", None)
    return str(getattr(r, "result", getattr(r, "name", r)) if r is not None else type(exc).__name__)


class Link:
    """A connected autopilot. Build with ``await Link.connect(url)``; ``await link.close()`` at the end."""

    def __init__(self, mavsdk: Any, system: Any, url: str, clock: Callable[[], float] = time.monotonic) -> None:
        self.url = url
        self.clock = clock
        self.telemetry = Telemetry()
        self._mavsdk = mavsdk
        self._system = system
        self._tel = TelemetryAsync(system)
        self._action = ActionAsync(system)
        self._offboard = OffboardAsync(system)
        self._param = ParamAsync(system)
        self._sync_action = Action(system._system)  # for the watchdog's thread (blocking calls are fine there)
        self._tasks: list[asyncio.Task[None]] = []
        self._attitude_listeners: list[Callable[[AttitudeSample], None]] = []
        self._imu_listeners: list[Callable[[ImuSample], None]] = []
        self._mode_listeners: list[Callable[[str], None]] = []
        self._rate: Vec3 = (0.0, 0.0, 0.0)
        self._closed = False

    # -- connection ------------------------------------------------------------------------------------------

    @classmethod
    async def connect(cls, url: str = DEFAULT_URL, timeout_s: float = 10.0,
                      clock: Callable[[], float] = time.monotonic) -> Link:
        """Open ``url`` and wait up to ``timeout_s`` for an autopilot; start the telemetry pumps."""
        mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
        try:
            try:
                await asyncio.wait_for(mavsdk.add_any_connection(url), timeout_s)
            except TimeoutError:
                raise ConnectError(f"{url}: the connection did not open within {timeout_s:g} s") from None
            except MavsdkError as exc:
                raise ConnectError(f"{url}: cannot open the connection: {exc}") from None
            system = await mavsdk.first_autopilot(timeout_s=timeout_s)
            if system is None:
                raise NoAutopilotError(f"{url}: no autopilot heartbeat within {timeout_s:g} s")
        except BaseException:
            mavsdk.destroy()
            raise
        link = cls(mavsdk, system, url, clock)
        link._start_pumps()
        return link

    async def close(self) -> None:
        """Stop the pumps and MAVSDK. Idempotent."""
        if self._closed:
            return
        self._closed = True
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self._mavsdk.destroy()

    async def __aenter__(self) -> Link:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # -- telemetry -------------------------------------------------------------------------------------------

    def on_attitude(self, listener: Callable[[AttitudeSample], None]) -> Callable[[], None]:
        """Call ``listener`` with every attitude sample (in the loop; keep it quick). Returns its remover."""
        return _register(self._attitude_listeners, listener)

    def on_imu(self, listener: Callable[[ImuSample], None]) -> Callable[[], None]:
        """Call ``listener`` with every IMU sample. Returns its remover."""
        return _register(self._imu_listeners, listener)

    def on_mode(self, listener: Callable[[str], None]) -> Callable[[], None]:
        """Call ``listener`` with every flight-mode change seen in the heartbeat. Returns its remover."""
        return _register(self._mode_listeners, listener)

    def _start_pumps(self) -> None:
        pumps: dict[str, Callable[[], Coroutine[Any, Any, None]]] = {
            "attitude": self._pump_attitude, "rates": self._pump_rates, "imu": self._pump_imu,
            "armed": self._pump_armed, "flight_mode": self._pump_mode, "landed_state": self._pump_landed,
            "health": self._pump_health, "status_text": self._pump_status, "position": self._pump_position,
        }
        for name, pump in pumps.items():
            self._tasks.append(asyncio.create_task(self._guard(name, pump), name=f"link-{name}"))

    async def _guard(self, name: str, pump: Callable[[], Coroutine[Any, Any, None]]) -> None:
        try:
            await pump()
        except asyncio.CancelledError:
            raise
        except Exception:  # a pump must not die silently: the stream's age shows it stalled
            log.exception("telemetry stream %s stopped", name)

    def _arrived(self, stream: str) -> float:
        now = self.clock()
        self.telemetry.arrival_s[stream] = now
        return now

    async def _pump_rates(self) -> None:
        async for av in self._tel.subscribe_attitude_angular_velocity_body():
            self._rate = (float(av.roll_rad_s), float(av.pitch_rad_s), float(av.yaw_rad_s))
            self._arrived("rates")

    async def _pump_attitude(self) -> None:
        async for q in self._tel.subscribe_attitude_quaternion():
            now = self._arrived("attitude")
            sample = AttitudeSample(float(q.timestamp_us) * 1e-6, (float(q.w), float(q.x), float(q.y), float(q.z)),
                                    self._rate, now)
            self.telemetry.attitude = sample
            for listener in tuple(self._attitude_listeners):
                listener(sample)

    async def _pump_imu(self) -> None:
        async for imu in self._tel.subscribe_imu():
            now = self._arrived("imu")
            a, w = imu.acceleration_frd, imu.angular_velocity_frd
            sample = ImuSample(float(imu.timestamp_us) * 1e-6,
                               (float(a.forward_m_s2), float(a.right_m_s2), float(a.down_m_s2)),
                               (float(w.forward_rad_s), float(w.right_rad_s), float(w.down_rad_s)), now)
            self.telemetry.imu = sample
            for listener in tuple(self._imu_listeners):
                listener(sample)

    async def _pump_armed(self) -> None:
        async for armed in self._tel.subscribe_armed():
            self._arrived("armed")
            self.telemetry.armed = bool(armed)

    async def _pump_mode(self) -> None:
        async for mode in self._tel.subscribe_flight_mode():
            now = self._arrived("flight_mode")
            name = _enum_name(FlightMode, mode)
            if name != self.telemetry.flight_mode:
                self.telemetry.flight_mode = name
                self.telemetry.mode_changes.append((now, name))
                for listener in tuple(self._mode_listeners):
                    listener(name)

    async def _pump_landed(self) -> None:
        async for state in self._tel.subscribe_landed_state():
            self._arrived("landed_state")
            self.telemetry.landed_state = _enum_name(LandedState, state)

    async def _pump_health(self) -> None:
        async for ok in self._tel.subscribe_health_all_ok():
            self._arrived("health")
            self.telemetry.health_ok = bool(ok)

    async def _pump_position(self) -> None:
        async for pv in self._tel.subscribe_position_velocity_ned():
            self._arrived("position")
            p, v = pv.position, pv.velocity
            self.telemetry.position_ned_m = (float(p.north_m), float(p.east_m), float(p.down_m))
            self.telemetry.velocity_ned_m_s = (float(v.north_m_s), float(v.east_m_s), float(v.down_m_s))

    async def _pump_status(self) -> None:
        async for st in self._tel.subscribe_status_text():
            self._arrived("status_text")
            text = str(getattr(st, "text", st))
            self.telemetry.status_texts.append(text)
            log.info("autopilot: %s", text)

    async def wait_for(self, predicate: Callable[[Telemetry], bool], timeout_s: float, what: str) -> None:
        """Wait (polling the cache every 20 ms) until ``predicate``; NoAutopilotError naming ``what``."""
        deadline = self.clock() + timeout_s
        while not predicate(self.telemetry):
            if self.clock() > deadline:
                raise NoAutopilotError(f"{self.url}: {what} not seen within {timeout_s:g} s")
            await asyncio.sleep(0.02)

    async def home(self) -> tuple[float, float, float]:
        """Home (latitude deg, longitude deg, altitude AMSL m), for mission steps relative to home."""
        try:
            h = await asyncio.wait_for(self._tel.home(), 5.0)
        except (TimeoutError, MavsdkError) as exc:
            raise CommandError("home position", _result_name(exc)) from None
        return float(h.latitude_deg), float(h.longitude_deg), float(h.absolute_altitude_m)

    # -- parameters ------------------------------------------------------------------------------------------

    async def param_float(self, name: str) -> float:
        """A REAL32 parameter."""
        try:
            return float(await asyncio.wait_for(self._param.get_param_float(name), 5.0))
        except (TimeoutError, MavsdkError) as exc:
            raise CommandError(f"get parameter {name}", _result_name(exc)) from None

    async def param_int(self, name: str) -> int:
        """An INT32 parameter."""
        try:
            return int(await asyncio.wait_for(self._param.get_param_int(name), 5.0))
        except (TimeoutError, MavsdkError) as exc:
            raise CommandError(f"get parameter {name}", _result_name(exc)) from None

    async def set_param_int(self, name: str, value: int) -> None:
        """Set an INT32 parameter (MAVSDK reads it back)."""
        try:
            await asyncio.wait_for(self._param.set_param_int(name, value), 5.0)
        except (TimeoutError, MavsdkError) as exc:
            raise CommandError(f"set parameter {name}={value}", _result_name(exc)) from None

    async def set_param_float(self, name: str, value: float) -> None:
        """Set a REAL32 parameter."""
        try:
            await asyncio.wait_for(self._param.set_param_float(name, value), 5.0)
        except (TimeoutError, MavsdkError) as exc:
            raise CommandError(f"set parameter {name}={value}", _result_name(exc)) from None

    # -- actions ---------------------------------------------------------------------------------------------

    async def _act(self, what: str, call: Callable[[], Coroutine[Any, Any, Any]], timeout_s: float = 5.0) -> None:
        try:
            await asyncio.wait_for(call(), timeout_s)
        except TimeoutError:
            raise CommandError(what, "TIMEOUT", f"no answer within {timeout_s:g} s") from None
        except MavsdkError as exc:
            raise CommandError(what, _result_name(exc)) from None

    async def arm(self) -> None:
        """Arm (the autopilot's pre-arm checks apply)."""
        await self._act("arm", self._action.arm)

    async def disarm(self) -> None:
        """Disarm (refused in the air)."""
        await self._act("disarm", self._action.disarm)

    async def takeoff(self, altitude_m: float | None = None) -> None:
        """Take off to ``altitude_m`` above home (MIS_TAKEOFF_ALT when None)."""
        if altitude_m is not None:
            await self._act("set takeoff altitude", lambda: self._action.set_takeoff_altitude(altitude_m))
        await self._act("takeoff", self._action.takeoff)

    async def land(self) -> None:
        """Switch to AUTO.LAND."""
        await self._act("land", self._action.land)

    async def hold(self) -> None:
        """Switch to AUTO.LOITER (Hold)."""
        await self._act("hold", self._action.hold)

    async def goto_relative(self, north_m: float, east_m: float, up_m: float, yaw_deg: float = math.nan) -> None:
        """Fly (Hold mode's reposition) to a point ``north_m``/``east_m`` from home, ``up_m`` above it."""
        lat0, lon0, alt0 = await self.home()
        lat = lat0 + math.degrees(north_m / EARTH_RADIUS_M)
        lon = lon0 + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
        await self._act("go to", lambda: self._action.goto_location(lat, lon, alt0 + up_m, yaw_deg))

    # -- offboard --------------------------------------------------------------------------------------------

    async def set_attitude(self, sp: AttitudeSetpoint) -> None:
        """Send one attitude/thrust setpoint (MAVSDK then re-sends the last one every 50 ms by itself)."""
        att = Attitude(float(sp.roll_deg), float(sp.pitch_deg), float(sp.yaw_deg), float(sp.thrust))
        await self._act("offboard setpoint", lambda: self._offboard.set_attitude(att), 1.0)

    async def start_offboard(self) -> None:
        """Ask for OFFBOARD (the caller confirms it by the heartbeat: PX4 may ACK and stay where it is)."""
        await self._act("start offboard", self._offboard.start)

    async def stop_offboard(self) -> None:
        """MAVSDK's offboard stop (switches to Hold)."""
        await self._act("stop offboard", self._offboard.stop)

    def exit_offboard_blocking(self, action: str) -> str:
        """From any thread: command Land (``"land"``) or Hold (``"hold"``). Returns MAVSDK's result or error."""
        try:
            if action == "land":
                self._sync_action.land()
            else:
                self._sync_action.hold()
        except MavsdkError as exc:
            return _result_name(exc)
        return "SUCCESS"
