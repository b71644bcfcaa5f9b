"""The camera side-car's pure core: an autopilot's true state, rebuilt from its telemetry in the scenario frame.

PX4 SIH (and any autopilot) has no camera; the side-car (``sitl_mock/sidecar.py``) listens to its MAVLink link,
rebuilds the vehicle's true state here and renders the scenario's world at it. Everything in this module takes
values and returns values: the clock readings (``local_us``, the side-car's monotonic clock) are passed in.

Telemetry (decoded by ``mavlink_io.Codec.decode_telemetry`` into the types below, MAVLink units):
- ``HilStateQuaternion`` — SIH's ground truth (attitude FRD→NED, body rates rad/s, lat/lon degE7, alt mm AMSL,
  NED velocity cm/s). PX4 sends ``time_usec = 0``, so its time comes from the ``BootClockMap``.
- ``AttitudeQuaternion`` + ``LocalPositionNed`` — the fallback where HIL_STATE_QUATERNION is not offered (the
  mock before it has it), stamped by their own ``time_boot_ms``; the local frame is PX4's EKF frame, made
  relative to home with HOME_POSITION's x/y/z.
- ``HomePosition`` — the first one received is the reference the state is expressed about; later ones (PX4
  re-takes home at each arming) do not move the world. Horizontally the reference is its latitude/longitude.
  Vertically it is the true ground: PX4's HOME_POSITION altitude is the EKF's estimate (measured 0.5 m above
  SIH's ground on this build), so where the autopilot has ``SIH_LOC_H0`` (SIH's ground altitude, read with
  PARAM_REQUEST_READ) that is the ground; elsewhere (the mock, whose home is the truth) HOME_POSITION's.

Frames. The scenario's world (target, spheres) is placed so that home — the vehicle's start on the ground —
is the scenario's start (x, y) on the ground, as ``runtime.MockRuntime`` places it for the mock: home in the
scenario frame is ``(start_x, start_y, -gear_height_m)`` (the camera's resting point), and the camera's
scenario position is home plus the vehicle's NED offset from home. Time: ``VehicleState.time_s`` is the
autopilot's boot clock in seconds (the base of its ``time_boot_ms``), which stamps the frames.

Bad input: a non-finite value or a quaternion whose norm is off by more than ``QUAT_NORM_TOLERANCE`` is refused
(``BadStateError``); the side-car counts it and drops it (it never reaches the renderer nor the landing judge).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace

from sitl_mock.geodesy import GeoOrigin
from sitl_mock.geometry import Quat, Vec3, is_finite, quat_integrate, quat_normalize
from sitl_mock.scenario import Scenario
from sitl_mock.vehicle import StepEvent, VehicleState

QUAT_NORM_TOLERANCE = 0.1  # |‖q‖ − 1| beyond this is not an attitude (the mock's setpoint rule too)
CLOCK_WINDOW_S = 5.0  # local seconds of time_boot_ms samples the clock offset is the best of
REBOOT_JUMP_US = 1_000_000  # a boot clock that steps back by more than this: the autopilot restarted
HIL_FRESH_S = 0.5  # while HIL_STATE_QUATERNION came within this, the fallback messages are not used
PAIR_MAX_S = 0.2  # the fallback pairs an attitude with a local position at most this far apart (boot s)
MAX_PREDICT_S = 0.1  # longest extrapolation of a state to a frame's time


class BadStateError(ValueError):
    """Telemetry that is not a vehicle state (NaN, infinite, not a rotation)."""


# ----------------------------------------------------------------------------- decoded telemetry
@dataclass(frozen=True)
class AutopilotHeartbeat:
    """A HEARTBEAT: who sent it and what it says it is (MAV_AUTOPILOT, MAV_TYPE)."""

    sysid: int
    compid: int
    autopilot: int
    mav_type: int


@dataclass(frozen=True)
class HilStateQuaternion:
    """HIL_STATE_QUATERNION in MAVLink units (degE7, mm AMSL, cm/s); ``time_usec`` as sent (PX4: 0)."""

    sysid: int
    compid: int
    time_usec: int
    attitude_q: Quat
    rate_body_rad_s: Vec3
    lat_e7: int
    lon_e7: int
    alt_mm: int
    velocity_ned_cm_s: Vec3


@dataclass(frozen=True)
class AttitudeQuaternion:
    """ATTITUDE_QUATERNION: FRD→NED (w, x, y, z) and body rates (rad/s) at ``time_boot_ms``."""

    sysid: int
    compid: int
    time_boot_ms: int
    attitude_q: Quat
    rate_body_rad_s: Vec3


@dataclass(frozen=True)
class LocalPositionNed:
    """LOCAL_POSITION_NED: the EKF frame's position (m) and velocity (m/s) at ``time_boot_ms``."""

    sysid: int
    compid: int
    time_boot_ms: int
    position_ned_m: Vec3
    velocity_ned_m_s: Vec3


@dataclass(frozen=True)
class BootTime:
    """Any other message carrying ``time_boot_ms`` (ATTITUDE, SYSTEM_TIME): a boot-clock sample."""

    sysid: int
    compid: int
    name: str
    time_boot_ms: int


@dataclass(frozen=True)
class HomePosition:
    """HOME_POSITION: global (degE7, mm AMSL) and in the EKF's local frame (m)."""

    sysid: int
    compid: int
    lat_e7: int
    lon_e7: int
    alt_mm: int
    position_ned_m: Vec3


@dataclass(frozen=True)
class CommandAck:
    """COMMAND_ACK."""

    sysid: int
    compid: int
    command: int
    result: int
    target_system: int
    target_component: int


@dataclass(frozen=True)
class ParamValue:
    """PARAM_VALUE: a parameter's name and value (as the float the wire carries)."""

    sysid: int
    compid: int
    name: str
    value: float


@dataclass(frozen=True)
class OtherTelemetry:
    """A valid message the side-car does not use."""

    sysid: int
    compid: int
    name: str


Telemetry = (AutopilotHeartbeat | HilStateQuaternion | AttitudeQuaternion | LocalPositionNed | BootTime
             | HomePosition | CommandAck | ParamValue | OtherTelemetry)


# ----------------------------------------------------------------------------- the autopilot's clock
@dataclass
class BootClockMap:
    """The autopilot's boot clock as a function of the side-car's monotonic clock (both µs, same rate).

    Each message with ``time_boot_ms`` gives ``boot − local`` = offset − transport delay (− up to 1 ms of
    the millisecond's truncation); the offset is the largest such value over the last ``window_s`` of local
    time (the sample that travelled fastest). A boot clock that steps back by more than ``REBOOT_JUMP_US``
    (the autopilot restarted) starts the estimate afresh. Assumes the autopilot's clock runs at wall-clock
    rate (PX4 SITL, sitl-mock at --speed 1); at another rate the window follows it with a lag of one window.
    """

    window_s: float = CLOCK_WINDOW_S
    resets: int = 0
    _samples: deque[tuple[int, int]] = field(default_factory=deque)  # (local_us, offset_us), offsets decreasing
    _last_boot_us: int | None = None

    def observe(self, boot_us: int, local_us: int) -> None:
        """Take one sample: the autopilot said ``boot_us`` and it arrived at ``local_us``."""
        if self._last_boot_us is not None and boot_us < self._last_boot_us - REBOOT_JUMP_US:
            self._samples.clear()
            self.resets += 1
        self._last_boot_us = boot_us
        offset = boot_us - local_us
        # Sliding-window maximum: drop older samples that this one beats, then the ones out of the window.
        while self._samples and self._samples[-1][1] <= offset:
            self._samples.pop()
        self._samples.append((local_us, offset))
        horizon = local_us - round(self.window_s * 1e6)
        while self._samples[0][0] < horizon:
            self._samples.popleft()

    @property
    def offset_us(self) -> int | None:
        """boot − local (µs), None before the first sample."""
        return self._samples[0][1] if self._samples else None

    def boot_us(self, local_us: int) -> int | None:
        """The boot clock at local time ``local_us`` (None before the first sample)."""
        off = self.offset_us
        return None if off is None else local_us + off

    def local_us(self, boot_us: int) -> int | None:
        """The local time at which the boot clock reads ``boot_us``."""
        off = self.offset_us
        return None if off is None else boot_us - off


# ----------------------------------------------------------------------------- frames and conversions
@dataclass(frozen=True)
class WorldPlacement:
    """Where home (the camera's resting point at the vehicle's start) lies in the scenario frame (NED m)."""

    home_scenario_ned_m: Vec3

    @staticmethod
    def for_scenario(scenario: Scenario) -> WorldPlacement:
        """Home at the scenario start's (x, y), on the ground (the camera ``gear_height_m`` up)."""
        s = scenario.start.position_ned_m
        return WorldPlacement((s[0], s[1], -scenario.vehicle.gear_height_m))

    def to_scenario(self, offset_from_home_ned_m: Vec3) -> Vec3:
        """A NED offset from home as a scenario-frame position."""
        h = self.home_scenario_ned_m
        o = offset_from_home_ned_m
        return (h[0] + o[0], h[1] + o[1], h[2] + o[2])


def _checked_quat(q: Quat) -> Quat:
    if not is_finite(q):
        raise BadStateError(f"non-finite quaternion {q}")
    n = math.sqrt(sum(c * c for c in q))
    if abs(n - 1.0) > QUAT_NORM_TOLERANCE:
        raise BadStateError(f"quaternion of norm {n:.3f} is not a rotation")
    return quat_normalize(q)


def _checked(values: tuple[float, ...], what: str) -> None:
    if not is_finite(values):
        raise BadStateError(f"non-finite {what} {values}")


def home_origin(home: HomePosition) -> GeoOrigin:
    """HOME_POSITION's global position as the origin of a local NED frame (degrees, m AMSL)."""
    lat, lon, alt = home.lat_e7 * 1e-7, home.lon_e7 * 1e-7, home.alt_mm * 1e-3
    if not (is_finite((lat, lon, alt)) and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise BadStateError(f"HOME_POSITION out of range: {lat}, {lon}, {alt}")
    return GeoOrigin(lat, lon, alt)


def state_from_hil(msg: HilStateQuaternion, home: GeoOrigin, placement: WorldPlacement,
                   time_s: float) -> VehicleState:
    """The scenario-frame state of a HIL_STATE_QUATERNION at boot time ``time_s``; BadStateError if not one."""
    q = _checked_quat(msg.attitude_q)
    _checked(msg.rate_body_rad_s, "body rate")
    lat, lon, alt = msg.lat_e7 * 1e-7, msg.lon_e7 * 1e-7, msg.alt_mm * 1e-3
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise BadStateError(f"latitude/longitude out of range: {lat}, {lon}")
    v = (msg.velocity_ned_cm_s[0] * 0.01, msg.velocity_ned_cm_s[1] * 0.01, msg.velocity_ned_cm_s[2] * 0.01)
    _checked(v, "velocity")
    p = placement.to_scenario(home.to_local(lat, lon, alt))
    return VehicleState(time_s, p, v, q, msg.rate_body_rad_s, 0.0, False)


def state_from_local(att: AttitudeQuaternion, pos: LocalPositionNed, home: HomePosition,
                     placement: WorldPlacement) -> VehicleState:
    """The scenario-frame state at the attitude's time, the position carried there by its velocity.

    The local frame is the EKF's: home's own x/y/z in it (HOME_POSITION) is subtracted.
    """
    q = _checked_quat(att.attitude_q)
    _checked(att.rate_body_rad_s, "body rate")
    _checked((*pos.position_ned_m, *pos.velocity_ned_m_s), "local position/velocity")
    _checked(home.position_ned_m, "home local position")
    dt = (att.time_boot_ms - pos.time_boot_ms) * 1e-3
    p, v, h = pos.position_ned_m, pos.velocity_ned_m_s, home.position_ned_m
    rel = (p[0] + v[0] * dt - h[0], p[1] + v[1] * dt - h[1], p[2] + v[2] * dt - h[2])
    return VehicleState(att.time_boot_ms * 1e-3, placement.to_scenario(rel), v, q, att.rate_body_rad_s, 0.0, False)


def predict(state: VehicleState, time_s: float, max_dt_s: float = MAX_PREDICT_S) -> VehicleState:
    """The state carried to ``time_s`` at constant velocity and body rate (at most ``max_dt_s`` forward; never
    backward). Frames fall between telemetry samples; this keeps each frame's picture at its own stamp."""
    dt = min(max(time_s - state.time_s, 0.0), max_dt_s)
    if dt == 0.0:
        return replace(state, time_s=time_s)
    p, v = state.position_ned_m, state.velocity_ned_m_s
    return replace(state, time_s=time_s, position_ned_m=(p[0] + v[0] * dt, p[1] + v[1] * dt, p[2] + v[2] * dt),
                   attitude_q=quat_integrate(state.attitude_q, state.rate_body_rad_s, dt))


# ----------------------------------------------------------------------------- ground contact
CONTACT_HEIGHT_M = 0.05  # camera within this of its resting height ...
CONTACT_SPEED_M_S = 0.05  # ... and moving slower than this vertically: on the ground
LIFTOFF_HEIGHT_M = 0.20  # above its resting height by this: in the air


@dataclass
class ContactTracker:
    """Touchdown and liftoff from a sequence of rebuilt states (the side-car has no physics step to tell it).

    PX4 SIH's "fake ground" and the mock's inelastic contact both stop the vehicle at its resting height, so a
    state within ``CONTACT_HEIGHT_M`` of it moving slower than ``CONTACT_SPEED_M_S`` vertically is on the
    ground; the touchdown velocity is the last airborne state's (the velocity just before contact, as the
    mock's ``StepEvent``). Leaving the band by ``LIFTOFF_HEIGHT_M`` is a liftoff.
    """

    gear_height_m: float
    on_ground: bool | None = None
    _last_air: VehicleState | None = None

    def observe(self, state: VehicleState) -> tuple[VehicleState, StepEvent | None, bool]:
        """(the state with ``on_ground`` set, the touchdown event if one happened, whether it lifted off)."""
        above = state.height_m - self.gear_height_m
        resting = above <= CONTACT_HEIGHT_M and abs(state.velocity_ned_m_s[2]) <= CONTACT_SPEED_M_S
        event: StepEvent | None = None
        lifted = False
        if self.on_ground is None:
            self.on_ground = resting
            lifted = not resting
        elif self.on_ground:
            if above > LIFTOFF_HEIGHT_M:
                self.on_ground, lifted = False, True
        elif resting:
            self.on_ground = True
            before = self._last_air if self._last_air is not None else state
            event = StepEvent(before.velocity_ned_m_s)
        if not self.on_ground:
            self._last_air = state
        return replace(state, on_ground=bool(self.on_ground)), event, lifted


# ----------------------------------------------------------------------------- asking for the streams
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MSG_HIL_STATE_QUATERNION = 115
MSG_ATTITUDE_QUATERNION = 31
MSG_LOCAL_POSITION_NED = 32
MSG_HOME_POSITION = 242
STATE_INTERVAL_US = 20000  # 50 Hz, what PX4 SIH's ground truth was measured to give
ACK_TIMEOUT_S = 0.5  # a request unanswered this long is taken as lost and may be sent again
RETRY_S = 1.0  # a missing message is asked for at most this often
MISSING_S = 1.0  # a stream not heard for this long is missing
_REFUSALS = frozenset({2, 3, 4})  # MAV_RESULT DENIED, UNSUPPORTED, FAILED


GROUND_PARAM = "SIH_LOC_H0"  # PX4 SIH's ground altitude (m AMSL): where its fake ground and its start are
GROUND_PARAM_TRIES = 3  # PARAM_REQUEST_READs before concluding the autopilot has no such parameter
GROUND_PARAM_RETRY_S = 0.3  # between them (PX4 answers within milliseconds on loopback)


@dataclass(frozen=True)
class Request:
    """One message the side-car should send: a COMMAND_LONG (``command``, ``params`` 1..7) or, when
    ``param_name`` is set, a PARAM_REQUEST_READ of that name."""

    command: int = 0
    params: tuple[float, ...] = ()
    param_name: str = ""


@dataclass
class StreamRequests:
    """Which SET_MESSAGE_INTERVAL / REQUEST_MESSAGE / PARAM_REQUEST_READ to send next, one command in flight at a
    time (so each ACK is known to answer it).

    HIL_STATE_QUATERNION (``rate_set``) is asked for at ``interval_us`` until ACCEPTED even when it is already heard
    (PX4's SIH display link sends it at 25 Hz by default). The other streams are requested only when missing (on
    the mock they serve its other clients at their own rates). A refused one is never asked again
    (HIL_STATE_QUATERNION on an autopilot without it: the state then comes from ATTITUDE_QUATERNION +
    LOCAL_POSITION_NED). HOME_POSITION is asked for until one arrives; ``GROUND_PARAM``
    up to ``GROUND_PARAM_TRIES`` times (an autopilot without it, like the mock, stays silent, as PX4 does).
    """

    streams: tuple[int, ...] = (MSG_HIL_STATE_QUATERNION, MSG_ATTITUDE_QUATERNION, MSG_LOCAL_POSITION_NED)
    rate_set: tuple[int, ...] = (MSG_HIL_STATE_QUATERNION,)
    interval_us: int = STATE_INTERVAL_US
    refused: set[int] = field(default_factory=set)
    accepted: set[int] = field(default_factory=set)
    ground_param_tries: int = 0
    ground_param_answered: bool = False
    _ground_param_gave_up: bool = False
    _heard: dict[int, float] = field(default_factory=dict)
    _asked: dict[int, float] = field(default_factory=dict)
    _param_asked: float = -math.inf
    _pending: tuple[int, int, float] | None = None  # (command, message id, sent at)

    def heard(self, msg_id: int, t_s: float) -> None:
        """A message of this id arrived at local time ``t_s``."""
        self._heard[msg_id] = t_s

    @property
    def ground_param_settled(self) -> bool:
        """The ground parameter was answered, or asked for in vain ``GROUND_PARAM_TRIES`` times (the last one
        ``GROUND_PARAM_RETRY_S`` ago)."""
        return self.ground_param_answered or self._ground_param_gave_up

    def on_ack(self, command: int, result: int) -> None:
        """A COMMAND_ACK arrived."""
        if self._pending is None or self._pending[0] != command:
            return
        msg_id = self._pending[1]
        self._pending = None
        if result in _REFUSALS:
            self.refused.add(msg_id)
        elif result == 0:
            self.accepted.add(msg_id)

    def next_request(self, t_s: float) -> Request | None:
        """The next message to send at local time ``t_s``, or None."""
        if not self.ground_param_settled and t_s - self._param_asked >= GROUND_PARAM_RETRY_S:
            if self.ground_param_tries >= GROUND_PARAM_TRIES:
                self._ground_param_gave_up = True
            else:
                self._param_asked = t_s
                self.ground_param_tries += 1
                return Request(param_name=GROUND_PARAM)
        if self._pending is not None and t_s - self._pending[2] < ACK_TIMEOUT_S:
            return None
        self._pending = None
        for msg_id in (*self.streams, MSG_HOME_POSITION):
            if msg_id in self.refused or t_s - self._asked.get(msg_id, -math.inf) < RETRY_S:
                continue
            last = self._heard.get(msg_id)
            if msg_id == MSG_HOME_POSITION:
                if last is not None:
                    continue
                cmd, params = MAV_CMD_REQUEST_MESSAGE, (float(msg_id), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            else:
                wanted_rate = msg_id in self.rate_set and msg_id not in self.accepted
                if not wanted_rate and last is not None and t_s - last < MISSING_S:
                    continue
                cmd = MAV_CMD_SET_MESSAGE_INTERVAL
                params = (float(msg_id), float(self.interval_us), 0.0, 0.0, 0.0, 0.0, 0.0)
            self._asked[msg_id] = t_s
            self._pending = (cmd, msg_id, t_s)
            return Request(cmd, params)
        return None


# ----------------------------------------------------------------------------- putting it together
@dataclass
class ReconstructorStats:
    """What the reconstructor made of its input."""

    states_hil: int = 0
    states_local: int = 0
    bad_states: int = 0
    last_bad: str = ""
    not_from_autopilot: int = 0
    waiting_for_home: int = 0
    waiting_for_clock: int = 0
    home_moves: int = 0  # later HOME_POSITIONs that differ from the locked one (ignored)


class StateReconstructor:
    """Turns the autopilot's telemetry into scenario-frame ``VehicleState``s stamped on its boot clock.

    ``on_message(msg, local_us)`` returns the new state a message completes (or None). Only messages from the
    autopilot count: the first HEARTBEAT from a component 1 that is not a ground station fixes its system id.
    """

    def __init__(self, placement: WorldPlacement) -> None:
        self.placement = placement
        self.clock = BootClockMap()
        self.stats = ReconstructorStats()
        self.sysid: int | None = None
        self.home: HomePosition | None = None
        self.ground_alt_m: float | None = None  # the true ground's altitude (GROUND_PARAM), when known
        self.ground_settled = False  # True once the shell knows whether ground_alt_m will come
        self._home_origin: GeoOrigin | None = None
        self._att: AttitudeQuaternion | None = None
        self._pos: LocalPositionNed | None = None
        self._last_hil_local_us: int | None = None
        self.source = ""  # "hil" or "local": where the last state came from

    def _from_autopilot(self, msg: Telemetry) -> bool:
        if isinstance(msg, AutopilotHeartbeat) and self.sysid is None and msg.compid == 1 and msg.mav_type != 6:
            self.sysid = msg.sysid  # MAV_TYPE_GCS (6) is not an autopilot
        ok = self.sysid is not None and msg.sysid == self.sysid and msg.compid == 1
        if not ok:
            self.stats.not_from_autopilot += 1
        return ok

    def _lock_home(self, msg: HomePosition) -> None:
        try:
            origin = self._origin(msg)
            _checked(msg.position_ned_m, "home local position")
        except BadStateError as exc:
            self._bad(exc)
            return
        if self.home is None:
            self.home, self._home_origin = msg, origin
        elif (abs(msg.lat_e7 - self.home.lat_e7) > 10 or abs(msg.lon_e7 - self.home.lon_e7) > 10
              or abs(msg.alt_mm - self.home.alt_mm) > 100):
            self.stats.home_moves += 1

    def set_ground_altitude(self, alt_m: float | None) -> None:
        """The true ground's altitude (m AMSL) where the autopilot has one (PX4 SIH's ``SIH_LOC_H0``), or None:
        then HOME_POSITION's altitude is taken as the ground (the mock's is). Settles the reference."""
        if alt_m is not None and not math.isfinite(alt_m):
            self._bad(BadStateError(f"non-finite ground altitude {alt_m}"))
            alt_m = None
        self.ground_alt_m = alt_m
        self.ground_settled = True
        self._home_origin = None if self.home is None else self._origin(self.home)

    def _origin(self, home: HomePosition) -> GeoOrigin:
        o = home_origin(home)
        return o if self.ground_alt_m is None else GeoOrigin(o.lat_deg, o.lon_deg, self.ground_alt_m)

    @property
    def ready(self) -> bool:
        """Home is locked and the ground reference settled: states can be made."""
        return self.home is not None and self.ground_settled

    def _bad(self, exc: Exception) -> None:
        self.stats.bad_states += 1
        self.stats.last_bad = str(exc)

    def on_message(self, msg: Telemetry, local_us: int) -> VehicleState | None:
        """Take one decoded message received at local time ``local_us``; the new state, if it makes one."""
        if not self._from_autopilot(msg):
            return None
        if isinstance(msg, AttitudeQuaternion | LocalPositionNed | BootTime):
            self.clock.observe(msg.time_boot_ms * 1000, local_us)
        if isinstance(msg, HomePosition):
            self._lock_home(msg)
            return None
        if isinstance(msg, HilStateQuaternion):
            self._last_hil_local_us = local_us
            return self._hil(msg, local_us)
        if isinstance(msg, LocalPositionNed):
            self._pos = msg
            return None
        if isinstance(msg, AttitudeQuaternion):
            self._att = msg
            hil_fresh = (self._last_hil_local_us is not None
                         and local_us - self._last_hil_local_us < HIL_FRESH_S * 1e6)
            return None if hil_fresh else self._local()
        return None

    def _hil(self, msg: HilStateQuaternion, local_us: int) -> VehicleState | None:
        if self._home_origin is None or not self.ground_settled:
            self.stats.waiting_for_home += 1
            return None
        boot = self.clock.boot_us(local_us)
        if boot is None:
            self.stats.waiting_for_clock += 1
            return None
        try:
            state = state_from_hil(msg, self._home_origin, self.placement, boot * 1e-6)
        except BadStateError as exc:
            self._bad(exc)
            return None
        self.stats.states_hil += 1
        self.source = "hil"
        return state

    def _local(self) -> VehicleState | None:
        att, pos = self._att, self._pos
        if att is None or pos is None or abs(att.time_boot_ms - pos.time_boot_ms) > PAIR_MAX_S * 1e3:
            return None
        if not self.ready:
            self.stats.waiting_for_home += 1
            return None
        assert self.home is not None
        try:
            state = state_from_local(att, pos, self.home, self.placement)
        except BadStateError as exc:
            self._bad(exc)
            return None
        self.stats.states_local += 1
        self.source = "local"
        return state
