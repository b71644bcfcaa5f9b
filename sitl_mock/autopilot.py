"""The mock autopilot's state machine: modes, arming, offboard and its loss failsafe, missions, auto-disarm.

Pure: it takes decoded requests and the vehicle's true state with a time stamp (µs of the mock's boot
clock) and returns values — a MAV_RESULT for a command, accepted/rejected for a setpoint, a
``VehicleCommand`` for the physics each tick — and queues ``StatusText``, ``ModeChange``, ``MissionCurrent``
and ``MissionReached`` events for the I/O shell to send. No sockets, no clocks.

PX4 behaviour imitated (from PX4's commander/navigator/mavlink sources, re-implemented):
- boots disarmed in Hold (AUTO_LOITER); arming only on the ground, in Hold, Takeoff, Mission (with a
  mission) or Offboard (with a live stream), unless forced with param2 = 21196; disarming only when landed,
  unless forced;
- Takeoff is accepted armed or not (disarmed it waits for the arm); its altitude is param7 AMSL, NaN =
  MIS_TAKEOFF_ALT above the vehicle, one below the vehicle is clamped to it ("Already higher than takeoff
  altitude": done at once, Hold, a landed vehicle stays down and COM_DISARM_PRFLT disarms it); climbs at
  MPC_TKO_SPEED, then Hold. Land descends at MPC_Z_V_AUTO_DN above MPC_LAND_ALT1, at MPC_LAND_SPEED below
  MPC_LAND_ALT2 (linear between); Return climbs to PX4's cone-limited return altitude, flies home at
  MPC_XY_CRUISE and lands; DO_REPOSITION flies to the point in Hold; Mission flies the uploaded items;
- a mode whose requirement is missing (Offboard without a live stream, stick modes without RC, Mission
  without a mission) is ACCEPTED and not entered, with "Switching to X is currently not available" (PX4
  SITL measured);
- the offboard stream is checked at commander's 10 Hz (``HEALTH_CHECK_PERIOD_S``); once it has stopped for
  COM_OF_LOSS_T the COM_OBL_RC_ACT action runs at once: 3 Return, 4 Land, 5 Hold, 6/7 disarm, and 0/1/2
  (and out-of-range values) Return — PX4's fallback chain without RC;
- the three-stage land detector (``land_detector``) and auto-disarm COM_DISARM_LAND after landing
  (COM_DISARM_PRFLT after an arm without takeoff);
- after any disarm the mode reverts to the last mode the user chose that does not prevent arming (Hold,
  Mission or Offboard; Land, Return and Takeoff are never kept), as PX4's ``UserModeIntention::onDisarm``
  does: a vehicle that landed in Offboard stays in Offboard. The offboard-loss failsafe acts only while armed;
- location commands (takeoff, land, reposition) take a global frame only: other COMMAND_INT frames are
  DENIED, as are latitudes/longitudes out of range (PX4 main answers COMMAND_UNSUPPORTED_MAV_FRAME for the
  frames, a result pymavlink 2.4.50's common.xml does not have);
- HEARTBEAT.base_mode from PX4's control-mode flags (``base_mode``).
Attitude setpoints with bad numbers are applied as PX4 applies them (``sitl_mock.setpoints``: saturated
thrust, no attitude torque for a NaN attitude), counted in ``counters.bad_setpoints`` and reported in a
STATUSTEXT; only what PX4 also ignores is rejected (it neither reaches the physics nor refreshes the timer).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum, IntEnum

from sitl_mock import auto_profiles, poscontrol
from sitl_mock.auto_profiles import Axis1D
from sitl_mock.fidelity import Fidelity
from sitl_mock.geodesy import GeoOrigin
from sitl_mock.geometry import Vec3, euler_from_quat, is_finite, quat_from_euler
from sitl_mock.land_detector import LandDetector, LandDetectorInput, LandDetectorParams, LandStage
from sitl_mock.mission import (
    DO_CHANGE_SPEED,
    NAV_COMMANDS,
    NAV_DELAY,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    RELATIVE_FRAMES,
    MissionItem,
)
from sitl_mock.poscontrol import PosControlState, PosGains, PosTarget
from sitl_mock.px4_params import ParamStore
from sitl_mock.setpoints import (
    AttitudeTarget,
    PositionTarget,
    Rejected,
    ValidAttitude,
    validate_attitude,
    validate_position,
)
from sitl_mock.vehicle import VehicleCommand, VehicleParams, VehicleState

FORCE_MAGIC = 21196.0  # MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming/disarming
TAKEOFF_ACCEPT_M = 0.3  # takeoff is complete within this height of its target
RTL_LAND_RADIUS_M = 0.5  # return's horizontal leg is done this close to home
# PX4's commander runs its health checks (which notice a lost offboard stream) every 100 ms; the failsafe acts
# on the next commander cycle. 0 checks every tick (``Autopilot.health_check_period_s`` overrides it).
HEALTH_CHECK_PERIOD_S = 0.1
# A STATUSTEXT about bad-but-applied offboard setpoints goes out at the first one and then at most this often.
BAD_SETPOINT_REPORT_PERIOD_S = 5.0


class MavResult(IntEnum):
    """MAV_RESULT values used in COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class Severity(IntEnum):
    """MAV_SEVERITY values used in STATUSTEXT."""

    CRITICAL = 2
    WARNING = 4
    NOTICE = 5
    INFO = 6


class MavCmd(IntEnum):
    """The MAV_CMD ids the state machine handles."""

    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    DO_SET_MODE = 176
    DO_REPOSITION = 192
    COMPONENT_ARM_DISARM = 400


class LandedState(IntEnum):
    """MAV_LANDED_STATE as EXTENDED_SYS_STATE reports it."""

    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class FlightMode(Enum):
    """PX4 flight modes as (main mode, sub mode); ``custom_mode`` is HEARTBEAT's encoding."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    READY = (4, 1)
    TAKEOFF = (4, 2)
    HOLD = (4, 3)
    MISSION = (4, 4)
    RTL = (4, 5)
    LAND = (4, 6)
    ACRO = (5, 0)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)

    @property
    def custom_mode(self) -> int:
        """main << 16 | sub << 24, as PX4 puts it in HEARTBEAT.custom_mode."""
        main, sub = self.value
        return (main << 16) | (sub << 24)

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> FlightMode | None:
        """The mode for DO_SET_MODE's param2/param3 (AUTO with sub 0 means Hold), None if unknown."""
        if main == 4 and sub == 0:
            return cls.HOLD
        if main != 4:
            sub = 0
        for m in cls:
            if m.value == (main, sub):
                return m
        return None


_ARMABLE = frozenset({FlightMode.HOLD, FlightMode.TAKEOFF, FlightMode.OFFBOARD, FlightMode.MISSION})
_AUTO = frozenset({FlightMode.TAKEOFF, FlightMode.HOLD, FlightMode.MISSION, FlightMode.RTL, FlightMode.LAND,
                   FlightMode.READY})
_PX4_NAMES = {FlightMode.MANUAL: "Manual", FlightMode.ALTCTL: "Altitude", FlightMode.POSCTL: "Position",
              FlightMode.READY: "Ready", FlightMode.TAKEOFF: "Takeoff", FlightMode.HOLD: "Hold",
              FlightMode.MISSION: "Mission", FlightMode.RTL: "Return", FlightMode.LAND: "Land",
              FlightMode.ACRO: "Acro", FlightMode.OFFBOARD: "Offboard", FlightMode.STABILIZED: "Stabilized"}
_NEEDS_PILOT = frozenset({FlightMode.MANUAL, FlightMode.ALTCTL, FlightMode.POSCTL, FlightMode.ACRO,
                          FlightMode.STABILIZED})


@dataclass(frozen=True)
class CommandRequest:
    """A COMMAND_LONG or COMMAND_INT, decoded. ``params`` are param1..param7 (NaN where unused).

    ``params[4]``/``params[5]`` are latitude/longitude in degrees (NaN = not set) for both messages: the
    codec has already scaled COMMAND_INT's x/y (degE7) and mapped its INT32_MAX marker to NaN. ``frame`` is
    COMMAND_INT's MAV_FRAME, None for COMMAND_LONG (whose positions PX4 takes as global, altitude AMSL).
    """

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int | None = None


MAV_FRAME_GLOBAL = 0
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
# The frames a location command may use here: altitude AMSL, or relative to home.
_AMSL_FRAMES = frozenset({MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT})
_RELATIVE_FRAMES = frozenset({MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})


@dataclass(frozen=True)
class StatusText:
    """A STATUSTEXT to send."""

    severity: Severity
    text: str


@dataclass(frozen=True)
class ModeChange:
    """The mode or arming state changed at ``time_us`` (boot clock); the next HEARTBEAT carries it (PX4 sends
    no extra heartbeat on a change)."""

    time_us: int
    mode: FlightMode
    armed: bool
    reason: str


@dataclass(frozen=True)
class MissionCurrent:
    """The current mission item changed (the shell sends MISSION_CURRENT)."""

    seq: int


@dataclass(frozen=True)
class MissionReached:
    """A mission item was reached (the shell sends MISSION_ITEM_REACHED)."""

    seq: int


Event = StatusText | ModeChange | MissionCurrent | MissionReached


@dataclass(frozen=True)
class AutopilotConfig:
    """What the state machine is told at boot: the vehicle (for g), the geodetic origin, the home point."""

    vehicle: VehicleParams
    origin: GeoOrigin
    home_ned_m: Vec3
    fidelity: Fidelity = Fidelity.IDEAL  # PX4: PX4's takeoff and landing profiles (sitl_mock/auto_profiles)


@dataclass
class Counters:
    """Inputs refused by the state machine (they never reached the physics), and offboard setpoints that were
    applied the way PX4 applies them although something in them was wrong (``bad_setpoints``)."""

    rejected_setpoints: int = 0
    rejected_commands: int = 0
    reasons: dict[str, int] = field(default_factory=dict)
    bad_setpoints: int = 0
    bad_reasons: dict[str, int] = field(default_factory=dict)

    def count(self, reason: str) -> None:
        self.rejected_setpoints += 1
        self.reasons[reason] = self.reasons.get(reason, 0) + 1

    def count_bad(self, anomalies: tuple[str, ...]) -> None:
        self.bad_setpoints += 1
        for a in anomalies:
            self.bad_reasons[a] = self.bad_reasons.get(a, 0) + 1

    def summary(self) -> dict[str, object]:
        """For the report: counts and reasons (empty when nothing was wrong)."""
        out: dict[str, object] = {}
        if self.bad_setpoints:
            out["bad_setpoints_applied"] = self.bad_setpoints
            out["bad_setpoint_reasons"] = dict(self.bad_reasons)
        if self.rejected_setpoints:
            out["setpoints_rejected"] = self.rejected_setpoints
            out["setpoint_rejection_reasons"] = dict(self.reasons)
        return out


_CLIMB_DEMAND_M = 0.3  # a setpoint this far above, or climbing this fast (m/s), lifts a landed vehicle
NAV_WAYPOINT_CMD = 16


def _demands_climb(v: VehicleState, target: PosTarget) -> bool:
    """True when the target asks a vehicle on the ground to go up (PX4's takeoff trigger)."""
    z = target.position_ned_m[2]
    vz = target.velocity_ned_m_s[2]
    above = z is not None and z < v.position_ned_m[2] - _CLIMB_DEMAND_M
    return above or (vz is not None and vz < -_CLIMB_DEMAND_M)


class _RtlPhase(Enum):
    CLIMB = "climb"
    RETURN = "return"
    LAND = "land"


class Autopilot:
    """The state machine. Call ``update`` once per physics tick; the other methods as messages arrive."""

    def __init__(self, config: AutopilotConfig, params: ParamStore, initial: VehicleState,
                 armed: bool = False, time_us: int = 0) -> None:
        self.config = config
        self.params = params
        self.counters = Counters()
        self._events: list[Event] = []
        self.mode_log: list[ModeChange] = []
        self._vehicle = initial
        self._now_us = time_us
        self.mode = FlightMode.HOLD
        self.armed = armed
        self._detector = LandDetector(self._land_params(), landed=initial.on_ground or not armed)
        self._pc = PosControlState()
        self._hold_target: Vec3 = initial.position_ned_m
        self._hold_yaw: float | None = euler_from_quat(initial.attitude_q)[2]
        self._hold_speed_m_s: float | None = None
        self._takeoff_target: Vec3 = initial.position_ned_m
        self._land_xy: tuple[float, float] = (initial.position_ned_m[0], initial.position_ned_m[1])
        self._rtl_phase = _RtlPhase.CLIMB
        self._offboard_sp: ValidAttitude | PosTarget | None = None
        self._last_sp_us: int | None = None
        self.last_failsafe_us: int | None = None
        self._last_thrust = initial.thrust_n / config.vehicle.max_thrust_n
        self._landed_since_us: int | None = None
        self._taken_off = armed and not initial.on_ground
        self._last_vsp_down: float | None = None
        self._climb_rate_control = True
        # PX4's UserModeIntention: the last user-chosen mode that allows arming, restored on disarm.
        self._mode_after_disarm = FlightMode.HOLD
        self._takeoff_alt_z: float = math.nan  # requested takeoff altitude (NED z), NaN: MIS_TAKEOFF_ALT
        self._next_health_check_us = time_us
        self.health_check_period_s = HEALTH_CHECK_PERIOD_S  # per instance, for a fidelity switch or a test
        self._offboard_lost = False
        self.failsafe_active = False  # PX4's vehicle_status.failsafe: set by a failsafe action, cleared by
        # the user's next mode change or a disarm
        self._bad_reported_us: int | None = None
        self._bad_reported_count = 0
        self._rtl_z = initial.position_ned_m[2]
        # The mission (set_mission) and where the flight is in it.
        self.mission: tuple[MissionItem, ...] = ()
        self.mission_seq = 0
        self._mission_finished = False
        self._mis_hold_until_us: int | None = None
        self._mis_speed_m_s: float | None = None
        self._mis_climb_first = False
        # Fidelity.PX4 profiles: arming time (spool-up), takeoff ramp, vertical trajectory, land descent rate.
        self._armed_us: int | None = time_us if armed else None
        self._tko_progress = 0.0
        self._ztraj: Axis1D | None = None
        self._vz_sp: Axis1D | None = None
        self._profile_mode = self.mode
        self._tick_s = 0.004
        self._log(ModeChange(time_us, self.mode, armed, "boot"))

    # ----------------------------------------------------------------- status for telemetry
    @property
    def land_stage(self) -> LandStage:
        """The land detector's stage."""
        return self._detector.stage

    @property
    def landed(self) -> bool:
        """True when the land detector says landed."""
        return self._detector.landed

    @property
    def landed_state(self) -> LandedState:
        """EXTENDED_SYS_STATE.landed_state."""
        if self._detector.landed:
            return LandedState.ON_GROUND
        if self.mode is FlightMode.TAKEOFF:
            return LandedState.TAKEOFF
        rtl_landing = self.mode is FlightMode.RTL and self._rtl_phase is _RtlPhase.LAND
        item = self._current_item_command() if self.mode is FlightMode.MISSION else None
        if self.mode is FlightMode.LAND or rtl_landing or item == NAV_LAND:
            return LandedState.LANDING
        if item == NAV_TAKEOFF:
            return LandedState.TAKEOFF
        return LandedState.IN_AIR

    @property
    def base_mode(self) -> int:
        """HEARTBEAT.base_mode as PX4's HEARTBEAT stream builds it from vehicle_control_mode.

        CUSTOM_MODE_ENABLED (1) always; SAFETY_ARMED (128) when armed; the automatic modes (Takeoff, Hold,
        Mission, Return, Land) add AUTO (4) | GUIDED (8) | STABILIZE (16): 29 disarmed, 157 armed; Offboard adds
        STABILIZE when its setpoints control attitude or more (not for body rates); the stick modes add
        MANUAL_INPUT (64), and STABILIZE except in Acro.
        """
        flags = 1 | (128 if self.armed else 0)
        if self.mode in _AUTO:
            flags |= 4 | 8 | 16
        elif self.mode is FlightMode.OFFBOARD:
            sp = self._offboard_sp
            if isinstance(sp, PosTarget) or (isinstance(sp, ValidAttitude) and sp.uses_attitude):
                flags |= 16
        elif self.mode is FlightMode.ACRO:
            flags |= 64
        else:
            flags |= 64 | 16
        return flags

    @property
    def system_status(self) -> int:
        """MAV_STATE as PX4's heartbeat: CRITICAL (5) when armed with a failsafe action running, ACTIVE (4)
        when armed, STANDBY (3) otherwise."""
        if self.armed:
            return 5 if self.failsafe_active else 4
        return 3

    @property
    def mission_finished(self) -> bool:
        """True once the last mission item was done (until the mission restarts or changes)."""
        return self._mission_finished

    @property
    def last_setpoint_us(self) -> int | None:
        """Boot time of the last valid offboard setpoint."""
        return self._last_sp_us

    def take_events(self) -> list[Event]:
        """Return and clear the queued events, oldest first."""
        out, self._events = self._events, []
        return out

    # ----------------------------------------------------------------- commands
    def handle_command(self, req: CommandRequest, now_us: int) -> MavResult:
        """Execute one command; the result goes into COMMAND_ACK. Unknown commands are UNSUPPORTED."""
        self._now_us = now_us
        handlers = {
            MavCmd.COMPONENT_ARM_DISARM: self._cmd_arm,
            MavCmd.DO_SET_MODE: self._cmd_set_mode,
            MavCmd.NAV_TAKEOFF: self._cmd_takeoff,
            MavCmd.NAV_LAND: self._cmd_land,
            MavCmd.NAV_RETURN_TO_LAUNCH: self._cmd_rtl,
            MavCmd.DO_REPOSITION: self._cmd_reposition,
        }
        try:
            handler = handlers[MavCmd(req.command)]
        except ValueError:
            self.counters.rejected_commands += 1
            return MavResult.UNSUPPORTED
        result = handler(req)
        if result is not MavResult.ACCEPTED:
            self.counters.rejected_commands += 1
        return result

    def _cmd_arm(self, req: CommandRequest) -> MavResult:
        arm = req.params[0]
        force = req.params[1] == FORCE_MAGIC
        if arm == 1.0:
            if self.armed:
                return MavResult.ACCEPTED
            if not force:
                if not self._detector.landed:
                    return self._refuse("Arming denied: vehicle not landed")
                if self.mode not in _ARMABLE:
                    return self._refuse(f"Arming denied: not possible in {self.mode.name}")
                if self.mode is FlightMode.OFFBOARD and not self._stream_live():
                    return self._refuse("Arming denied: no offboard signal")
                if self.mode is FlightMode.MISSION and not self._mission_flyable():
                    return self._refuse("Arming denied: no valid mission available")
            self._set_armed(True, "arm command" + (" (forced)" if force else ""))
            return MavResult.ACCEPTED
        if arm == 0.0:
            if not self.armed:
                return MavResult.ACCEPTED
            if not force and not self._detector.landed:
                return self._refuse("Disarming denied: not landed")
            self._set_armed(False, "disarm command" + (" (forced)" if force else ""))
            return MavResult.ACCEPTED
        return MavResult.DENIED

    def _cmd_set_mode(self, req: CommandRequest) -> MavResult:
        base, main, sub = req.params[0], req.params[1], req.params[2]
        if not (is_finite((base, main)) and int(base) & 1):
            return MavResult.DENIED
        mode = FlightMode.from_main_sub(int(main), int(sub) if math.isfinite(sub) else 0)
        if mode is None:
            return MavResult.UNSUPPORTED
        return self._request_mode(mode)

    def _request_mode(self, mode: FlightMode) -> MavResult:
        if mode is self.mode:
            self.failsafe_active = False  # the user chose it: a takeover, as PX4 counts a mode selection
            return MavResult.ACCEPTED
        # Modes whose requirement is missing: PX4 SITL (measured) ACKs ACCEPTED and stays in the mode it is in,
        # saying so; the mock does the same rather than TEMPORARILY_REJECTED.
        reason = None
        if mode in _NEEDS_PILOT:
            reason = "no manual control input"
        elif mode is FlightMode.OFFBOARD and not self._stream_live():
            reason = "no offboard signal"
        elif mode is FlightMode.MISSION and not self._mission_flyable():
            reason = "no valid mission available"
        elif mode is FlightMode.READY:
            reason = "not a selectable mode"
        if reason is not None:
            self._say(Severity.CRITICAL, f"Switching to {_PX4_NAMES[mode]} is currently not available: {reason}")
            return MavResult.ACCEPTED
        if mode is FlightMode.OFFBOARD:
            self._set_mode(mode, "offboard requested", user=True)
            return MavResult.ACCEPTED
        if mode is FlightMode.TAKEOFF:
            return self._start_takeoff(math.nan)
        if mode is FlightMode.LAND:
            self._start_land(None)
            return MavResult.ACCEPTED
        if mode is FlightMode.RTL:
            return self._start_rtl()
        if mode is FlightMode.MISSION:
            self._start_mission()
            return MavResult.ACCEPTED
        self._start_hold(None, "hold requested", user=True)
        return MavResult.ACCEPTED

    def _location_refused(self, req: CommandRequest, name: str) -> MavResult | None:
        """DENIED (with a STATUSTEXT) for a frame or a latitude/longitude the command cannot use, else None."""
        if req.frame is not None and req.frame not in _AMSL_FRAMES | _RELATIVE_FRAMES:
            return self._deny(f"{name} denied: frame {req.frame} not supported (global frames only)")
        lat, lon = req.params[4], req.params[5]
        if (math.isfinite(lat) and abs(lat) > 90.0) or (math.isfinite(lon) and abs(lon) > 180.0):
            return self._deny(f"{name} denied: latitude/longitude out of range")
        return None

    def _ned_z_of(self, alt_m: float, frame: int | None) -> float:
        """NED z of an altitude given in ``frame``: relative to home, or AMSL (COMMAND_LONG: AMSL)."""
        if frame in _RELATIVE_FRAMES:
            return self.config.home_ned_m[2] - alt_m
        return self.config.origin.alt_amsl_m - alt_m

    def _cmd_takeoff(self, req: CommandRequest) -> MavResult:
        refused = self._location_refused(req, "Takeoff")
        if refused is not None:
            return refused
        alt = req.params[6]
        return self._start_takeoff(self._ned_z_of(alt, req.frame) if math.isfinite(alt) else math.nan)

    def _start_takeoff(self, target_z_ned_m: float) -> MavResult:
        """Takeoff mode, armed or not (PX4 accepts it disarmed and takes off once armed).

        ``target_z_ned_m``: the requested altitude as NED z (NaN: MIS_TAKEOFF_ALT above the vehicle, as PX4's
        navigator takes it when no altitude is given).
        """
        self._takeoff_alt_z = target_z_ned_m
        self._set_mode(FlightMode.TAKEOFF, "takeoff", user=True)
        if self.armed:
            self._plan_takeoff()
        return MavResult.ACCEPTED

    def _plan_takeoff(self) -> None:
        """Fix the takeoff target from the request and the vehicle's position now (PX4's set_takeoff_position)."""
        p = self._vehicle.position_ned_m
        home_z = self.config.home_ned_m[2]
        z = self._takeoff_alt_z
        if not math.isfinite(z):
            tko = self.params.get("MIS_TAKEOFF_ALT")
            z = p[2] - tko
            self._say(Severity.INFO, f"Using default takeoff altitude: {tko:.1f} m")
        if z > p[2]:
            # PX4: a requested altitude below the vehicle is not flown down to; it takes off to where it is.
            z = p[2]
            self._say(Severity.CRITICAL, "Already higher than takeoff altitude")
        self._takeoff_target = (p[0], p[1], z)
        amsl = self.config.origin.alt_amsl_m - z
        self._say(Severity.INFO, f"Takeoff to {home_z - z:.1f} m above home ({amsl:.1f} m AMSL)")

    def _cmd_land(self, req: CommandRequest) -> MavResult:
        refused = self._location_refused(req, "Land")
        if refused is not None:
            return refused
        lat, lon = req.params[4], req.params[5]
        xy = None
        if is_finite((lat, lon)):
            ned = self.config.origin.to_local(lat, lon, self.config.origin.alt_amsl_m)
            xy = (ned[0], ned[1])
        self._start_land(xy)
        return MavResult.ACCEPTED

    def _start_land(self, xy: tuple[float, float] | None, reason: str = "land") -> None:
        p = self._vehicle.position_ned_m
        self._land_xy = xy if xy is not None else (p[0], p[1])
        self._set_mode(FlightMode.LAND, reason)

    def _cmd_rtl(self, req: CommandRequest) -> MavResult:
        return self._start_rtl()

    def _start_rtl(self, reason: str = "return") -> MavResult:
        """Return mode. On the ground (or disarmed) PX4 accepts it and does nothing: the vehicle stays put."""
        self._rtl_z = self._return_z()
        landed = not self.armed or self._detector.landed
        self._rtl_phase = _RtlPhase.LAND if landed else _RtlPhase.CLIMB
        self._set_mode(FlightMode.RTL, reason)
        return MavResult.ACCEPTED

    def _return_z(self) -> float:
        """The return altitude (NED z), fixed when Return starts: PX4's cone rule (RTL_CONE_ANG, RTL_MIN_DIST)
        lowers RTL_RETURN_ALT near home, never below where the vehicle is, never above home + RTL_RETURN_ALT."""
        home, p = self.config.home_ned_m, self._vehicle.position_ned_m
        g = self.params.get
        dist = math.hypot(p[0] - home[0], p[1] - home[1])
        max_h = g("RTL_RETURN_ALT")
        acc = g("NAV_ACC_RAD")
        cone = self.params.get_int("RTL_CONE_ANG")
        h = max_h
        if cone > 0:
            if dist <= acc:
                h = 2.0 * dist
            else:
                if dist <= g("RTL_MIN_DIST"):
                    h = min(dist / math.tan(math.radians(min(max(cone, 1), 89))), h)
                h = max(h, 2.0 * acc)
        now_h = home[2] - p[2]
        h = min(max(h, now_h), max(max_h, now_h))
        return home[2] - h

    def _cmd_reposition(self, req: CommandRequest) -> MavResult:
        refused = self._location_refused(req, "Reposition")
        if refused is not None:
            return refused
        if not self.armed or self._detector.landed:
            return self._refuse("Reposition denied: not flying")
        speed, _flags, _, yaw_deg, lat, lon, alt = req.params
        p = self._vehicle.position_ned_m
        origin = self.config.origin
        if is_finite((lat, lon)):
            ned = origin.to_local(lat, lon, origin.alt_amsl_m)
            nx, ny = ned[0], ned[1]
        else:  # not set (NaN, or COMMAND_INT's INT32_MAX marker): keep the current position
            nx, ny = p[0], p[1]
        nz = self._ned_z_of(alt, req.frame) if math.isfinite(alt) else p[2]
        if not is_finite((nx, ny, nz)):
            return self._deny("Reposition denied: target not finite")
        yaw = math.radians(yaw_deg) if math.isfinite(yaw_deg) else None
        self._start_hold((nx, ny, nz), "reposition", yaw=yaw,
                         speed=speed if math.isfinite(speed) and speed > 0.0 else None, user=True)
        return MavResult.ACCEPTED

    def _start_hold(self, target: Vec3 | None, reason: str, yaw: float | None = None,
                    speed: float | None = None, user: bool = False) -> None:
        v = self._vehicle
        if target is None:
            # PX4 brakes and holds where it stops; a short look-ahead of the current velocity imitates it.
            p, vel = v.position_ned_m, v.velocity_ned_m_s
            brake_s = 0.5
            target = (p[0] + vel[0] * brake_s, p[1] + vel[1] * brake_s, p[2] + vel[2] * brake_s)
            if v.on_ground:
                target = p
        self._hold_target = target
        self._hold_yaw = yaw if yaw is not None else euler_from_quat(v.attitude_q)[2]
        self._hold_speed_m_s = speed
        self._set_mode(FlightMode.HOLD, reason, user=user)

    # ----------------------------------------------------------------- mission
    def set_mission(self, items: tuple[MissionItem, ...], current_seq: int = 0) -> None:
        """A new mission (from the mission protocol); flying restarts at ``current_seq``."""
        self.mission = items
        self._mis_speed_m_s = None
        self.set_mission_current(current_seq)

    def set_mission_current(self, seq: int) -> None:
        """Jump to item ``seq`` (MISSION_SET_CURRENT, DO_SET_MISSION_CURRENT); out-of-range values are ignored."""
        if self.mission and not 0 <= seq < len(self.mission):
            return
        self.mission_seq = seq
        self._mission_finished = False
        self._events.append(MissionCurrent(seq))
        if self.mode is FlightMode.MISSION and self.armed:
            self._begin_item()

    def _current_item_command(self) -> int | None:
        if self._mission_finished or not 0 <= self.mission_seq < len(self.mission):
            return None
        return self.mission[self.mission_seq].command

    def _mission_flyable(self) -> bool:
        """PX4 needs a valid mission to enter or arm in Mission: here, one with a navigation item."""
        return any(it.command in NAV_COMMANDS for it in self.mission)

    def _start_mission(self) -> None:
        if self._mission_finished:
            self.mission_seq = 0
            self._mission_finished = False
            self._events.append(MissionCurrent(0))
        self._set_mode(FlightMode.MISSION, "mission", user=True)
        if self.armed:
            self._begin_item()

    def _begin_item(self) -> None:
        """Start flying the current item (its hold timer and, on the ground, the climb before it)."""
        self._mis_hold_until_us = None
        self._mis_climb_first = False
        if self.mission_seq < len(self.mission):
            it = self.mission[self.mission_seq]
            self._mis_climb_first = self._detector.landed and it.command in (NAV_WAYPOINT_CMD, NAV_LOITER_TIME,
                                                                             NAV_LOITER_UNLIM)
            if it.command == NAV_LAND:
                p = self._vehicle.position_ned_m
                self._land_xy = self._item_xy(it) or (p[0], p[1])

    def _item_xy(self, it: MissionItem) -> tuple[float, float] | None:
        if not is_finite((it.lat_deg, it.lon_deg)) or (it.lat_deg == 0.0 and it.lon_deg == 0.0):
            return None
        ned = self.config.origin.to_local(it.lat_deg, it.lon_deg, self.config.origin.alt_amsl_m)
        return ned[0], ned[1]

    def _item_z(self, it: MissionItem) -> float | None:
        if not math.isfinite(it.alt_m):
            return None
        return self._ned_z_of(it.alt_m, 3 if it.frame in RELATIVE_FRAMES else 0)

    def _advance(self) -> None:
        """The current item is done: report it and go on to the next (or finish)."""
        self._events.append(MissionReached(self.mission_seq))
        if self.mission_seq + 1 < len(self.mission):
            self.mission_seq += 1
            self._events.append(MissionCurrent(self.mission_seq))
            self._begin_item()
        else:
            self._mission_finished = True
            self._say(Severity.INFO, "Mission finished, loitering")

    def _fly_mission(self, v: VehicleState, yaw: float, dt_s: float) -> VehicleCommand:
        """AUTO.MISSION: take off, fly to waypoints, loiter, land or return, in order; reached items are
        reported. After the last item the vehicle holds where it is (on the ground it idles)."""
        stage = self._detector.stage
        p = v.position_ned_m
        # Items that do not move the vehicle pass at once (speed changes apply).
        while not self._mission_finished and self.mission_seq < len(self.mission):
            it = self.mission[self.mission_seq]
            if it.command in NAV_COMMANDS:
                break
            if it.command == DO_CHANGE_SPEED and math.isfinite(it.params[1]) and it.params[1] > 0.0:
                self._mis_speed_m_s = it.params[1]
            self._advance()
        if self._mission_finished or self.mission_seq >= len(self.mission):
            self._mission_finished = True
            if stage is LandStage.LANDED:
                return self._idle(yaw)
            target = PosTarget(position_ned_m=self._hold_target, yaw_rad=self._hold_yaw)
            return self._run_pos(v, target, dt_s, allow_idle=False)
        it = self.mission[self.mission_seq]
        if it.command == NAV_RETURN_TO_LAUNCH:
            self._advance()
            self._start_rtl("mission: return")
            return self._run_pos(v, self._rtl_target(v), dt_s, allow_idle=True)
        if it.command == NAV_LAND:
            if stage is LandStage.LANDED:
                self._advance()
                return self._idle(yaw)
            return self._run_pos(v, self._land_target(v, self._land_xy), dt_s, allow_idle=True)
        xy = self._item_xy(it) or (p[0], p[1])
        z = self._item_z(it)
        if z is None:
            z = p[2]
        alt_rad = self.params.get("NAV_MC_ALT_RAD")
        if it.command == NAV_TAKEOFF:
            xy = (p[0], p[1])
            z = min(z, p[2])
        elif self._mis_climb_first:
            # Started on the ground: PX4 takes off to the item's altitude before flying to it.
            if p[2] > z + alt_rad:
                xy = (p[0], p[1])
            else:
                self._mis_climb_first = False
        self._hold_target = (xy[0], xy[1], z)
        acc_rad = it.params[1] if it.command == NAV_WAYPOINT_CMD and it.params[1] > 0.0 else self.params.get(
            "NAV_ACC_RAD")
        dist = math.hypot(p[0] - xy[0], p[1] - xy[1])
        there = dist <= acc_rad and abs(p[2] - z) <= alt_rad and not v.on_ground
        if it.command == NAV_TAKEOFF:
            there = abs(p[2] - z) <= alt_rad and (not v.on_ground or z >= p[2])
        if there and it.command != NAV_LOITER_UNLIM:
            hold_s = it.params[0] if it.command in (NAV_WAYPOINT_CMD, NAV_LOITER_TIME, NAV_DELAY) else 0.0
            if not math.isfinite(hold_s) or hold_s < 0.0:
                hold_s = 0.0
            if self._mis_hold_until_us is None:
                self._mis_hold_until_us = self._now_us + round(hold_s * 1e6)
            if self._now_us >= self._mis_hold_until_us:
                self._advance()
        speed = self._mis_speed_m_s or self.params.get("MPC_XY_CRUISE")
        up = self.params.get("MPC_TKO_SPEED") if (it.command == NAV_TAKEOFF or self._mis_climb_first) else None
        target = PosTarget(position_ned_m=(xy[0], xy[1], z), yaw_rad=self._hold_yaw, max_speed_xy_m_s=speed,
                           max_speed_up_m_s=up)
        if stage is LandStage.LANDED and z >= p[2] - _CLIMB_DEMAND_M:
            return self._idle(yaw)
        return self._run_pos(v, target, dt_s, allow_idle=False)

    def crash(self, reason: str, now_us: int) -> None:
        """The vehicle hit something: motors stop (a forced disarm), as a real crash would end the flight."""
        self._now_us = now_us
        self._say(Severity.CRITICAL, f"Crash: {reason}")
        self._set_armed(False, "crash")

    # ----------------------------------------------------------------- offboard setpoints
    def offer_attitude_target(self, sp: AttitudeTarget, now_us: int) -> bool:
        """Validate and store a SET_ATTITUDE_TARGET; True when accepted (refreshes the offboard timer)."""
        last = self._offboard_sp.thrust if isinstance(self._offboard_sp, ValidAttitude) else None
        valid = validate_attitude(sp, last if last is not None else self.params.get("MPC_THR_HOVER"))
        return self._accept(valid, now_us)

    def offer_position_target(self, sp: PositionTarget, now_us: int) -> bool:
        """Validate and store a SET_POSITION_TARGET_LOCAL_NED; True when accepted."""
        return self._accept(validate_position(sp, self._vehicle, self.config.home_ned_m), now_us)

    def _accept(self, valid: ValidAttitude | PosTarget | Rejected, now_us: int) -> bool:
        if isinstance(valid, Rejected):
            self.counters.count(valid.reason)
            return False
        if isinstance(valid, ValidAttitude) and valid.anomalies:
            self.counters.count_bad(valid.anomalies)
            self._report_bad(now_us)
        self._offboard_sp = valid
        self._last_sp_us = now_us
        self._offboard_lost = False  # PX4 re-runs its checks at once when a setpoint arrives
        return True

    def _report_bad(self, now_us: int) -> None:
        """A STATUSTEXT at the first bad-but-applied setpoint, then at most every BAD_SETPOINT_REPORT_PERIOD_S."""
        c = self.counters
        due = self._bad_reported_us is None or now_us - self._bad_reported_us >= BAD_SETPOINT_REPORT_PERIOD_S * 1e6
        if not due or c.bad_setpoints == self._bad_reported_count:
            return
        self._bad_reported_us = now_us
        self._bad_reported_count = c.bad_setpoints
        worst = max(c.bad_reasons, key=lambda k: c.bad_reasons[k])
        self._say(Severity.WARNING, f"Offboard: {c.bad_setpoints} bad setpoints applied as PX4 would ({worst})")

    def _stream_live(self) -> bool:
        if self._last_sp_us is None or self._offboard_sp is None:
            return False
        return self._now_us - self._last_sp_us <= self.params.get("COM_OF_LOSS_T") * 1e6

    # ----------------------------------------------------------------- the tick
    def update(self, vehicle: VehicleState, now_us: int, dt_s: float) -> VehicleCommand:
        """Advance to ``now_us`` with the vehicle's true state; return the command for the physics."""
        self._vehicle = vehicle
        self._now_us = now_us
        self._tick_s = dt_s
        self._detector.params = self._land_params()
        was = self._detector.stage
        stage = self._detector.update(LandDetectorInput(
            time_us=now_us,
            armed=self.armed,
            velocity_ned_m_s=vehicle.velocity_ned_m_s,
            rate_body_rad_s=vehicle.rate_body_rad_s,
            thrust=self._last_thrust,
            climb_rate_control=self._climb_rate_control,
            velocity_sp_down_m_s=self._last_vsp_down,
        ))
        if self.armed:
            if was is LandStage.LANDED and stage is not LandStage.LANDED:
                self._taken_off = True
                self._say(Severity.INFO, "Takeoff detected")
            elif was is not LandStage.LANDED and stage is LandStage.LANDED:
                self._say(Severity.INFO, "Landing detected")
        if self._health_check_due(now_us):
            # Commander's health check (10 Hz) notices the lost stream; the failsafe acts on it at once.
            self._offboard_lost = not self._stream_live()
        self._check_offboard_loss()
        self._check_auto_disarm()
        cmd = self._control(vehicle, dt_s)
        self._last_thrust = cmd.thrust
        return cmd

    def _health_check_due(self, now_us: int) -> bool:
        if now_us < self._next_health_check_us:
            return False
        period_us = round(self.health_check_period_s * 1e6)
        self._next_health_check_us = now_us + period_us if period_us > 0 else now_us
        return True

    def _check_offboard_loss(self) -> None:
        # PX4's failsafes act only on an armed vehicle: a disarmed one sitting in Offboard (after landing
        # there) just cannot arm until the stream is back.
        if not self.armed or self.mode is not FlightMode.OFFBOARD or not self._offboard_lost:
            return
        # PX4 switches on the value as stored, so an out-of-range one takes the switch's default: Position.
        action = self.params.get_raw_int("COM_OBL_RC_ACT")
        self.last_failsafe_us = self._now_us
        self.failsafe_active = True
        if action in (6, 7):
            self._say(Severity.CRITICAL, "Failsafe activated: no offboard signal, "
                      + ("flight termination" if action == 6 else "disarming"))
            # The mode then reverts like after any disarm (the mock has no termination state).
            self._set_armed(False, "offboard lost: " + ("terminate" if action == 6 else "disarm"))
        elif action == 4:
            self._say(Severity.CRITICAL, "Failsafe activated: no offboard signal, switching to Land")
            self._start_land(None, "offboard lost")
        elif action == 5:
            self._say(Severity.CRITICAL, "Failsafe activated: no offboard signal, switching to Hold")
            self._start_hold(None, "offboard lost")
        else:
            # 3 Return; 0 Position, 1 Altitude, 2 Stabilized and any other value: without RC PX4's mode
            # fallback chain (Position → Altitude → Stabilized, none can run without sticks) ends in Return.
            self._say(Severity.CRITICAL, "Failsafe activated: no offboard signal, switching to Return")
            self._start_rtl("offboard lost")

    def _check_auto_disarm(self) -> None:
        if not self.armed:
            self._landed_since_us = None
            return
        if not self._detector.landed:
            self._landed_since_us = None
            return
        if self._landed_since_us is None:
            self._landed_since_us = self._now_us
        limit = self.params.get("COM_DISARM_LAND" if self._taken_off else "COM_DISARM_PRFLT")
        if limit <= 0.0:
            return
        if self._now_us - self._landed_since_us >= limit * 1e6:
            self._set_armed(False, "landing" if self._taken_off else "auto-disarm: no takeoff after arming")

    def _control(self, v: VehicleState, dt_s: float) -> VehicleCommand:
        _, _, yaw = euler_from_quat(v.attitude_q)
        px4 = self.config.fidelity is Fidelity.PX4
        if px4:
            self._reset_profiles_on_mode_change()
        if not self.armed:
            self._pc = PosControlState()
            self._climb_rate_control = True
            self._last_vsp_down = None
            return VehicleCommand(thrust=0.0, attitude_q=quat_from_euler(0.0, 0.0, yaw))
        stage = self._detector.stage
        if self.mode is FlightMode.OFFBOARD:
            sp = self._offboard_sp
            if isinstance(sp, ValidAttitude):
                self._climb_rate_control = False
                self._last_vsp_down = None
                self._pc = PosControlState()
                if sp.attitude_q is not None:
                    return VehicleCommand(thrust=sp.thrust, attitude_q=sp.attitude_q)
                if sp.rate_body_rad_s is None:
                    # No attitude torque (PX4 with a NaN setpoint): the body rates stay where they are.
                    return VehicleCommand(thrust=sp.thrust, rate_body_rad_s=v.rate_body_rad_s)
                return VehicleCommand(thrust=sp.thrust, rate_body_rad_s=sp.rate_body_rad_s)
            assert isinstance(sp, PosTarget)
            return self._run_pos(v, sp, dt_s, allow_idle=True)
        if self.mode is FlightMode.TAKEOFF and px4:
            return self._takeoff_px4(v, dt_s)
        if self.mode is FlightMode.TAKEOFF:
            tko = self.params.get("MPC_TKO_SPEED")
            target = PosTarget(position_ned_m=self._takeoff_target, yaw_rad=self._hold_yaw,
                               max_speed_up_m_s=tko)
            if self._takeoff_reached(v):
                self._complete_takeoff()
                if stage is LandStage.LANDED:
                    return self._idle(yaw)
            return self._run_pos(v, target, dt_s, allow_idle=False)
        if self.mode is FlightMode.MISSION:
            return self._fly_mission(v, yaw, dt_s)
        if self.mode is FlightMode.LAND:
            return self._run_pos(v, self._land_target(v, self._land_xy), dt_s, allow_idle=True)
        if self.mode is FlightMode.RTL:
            return self._run_pos(v, self._rtl_target(v), dt_s, allow_idle=True)
        # HOLD: on the ground an armed vehicle idles (it takes off only when told to).
        if stage is LandStage.LANDED:
            return self._idle(yaw)
        speed = self._hold_speed_m_s or self.params.get("MPC_XY_CRUISE")
        target = PosTarget(position_ned_m=self._hold_target, yaw_rad=self._hold_yaw, max_speed_xy_m_s=speed)
        if px4 and self._ztraj is not None:  # after a takeoff the climb's smooth trajectory carries on
            self._ztraj = auto_profiles.track_position(self._ztraj, self._hold_target[2], self._jerk_limits(),
                                                       dt_s)
            t = self._ztraj
            target = PosTarget(position_ned_m=(self._hold_target[0], self._hold_target[1], t.position),
                               velocity_ned_m_s=(None, None, t.velocity), acceleration_ned_m_s2=(0.0, 0.0, 0.0),
                               yaw_rad=self._hold_yaw, max_speed_xy_m_s=speed)
        return self._run_pos(v, target, dt_s, allow_idle=False)

    def _takeoff_reached(self, v: VehicleState) -> bool:
        """Takeoff is complete within TAKEOFF_ACCEPT_M of its target height — at once, on the ground too, when
        the target was clamped to the vehicle's height (PX4's navigator then reports the mode complete)."""
        return abs(v.position_ned_m[2] - self._takeoff_target[2]) < TAKEOFF_ACCEPT_M

    def _complete_takeoff(self) -> None:
        """PX4's commander switches to Hold at the takeoff target when the navigator reports Takeoff done."""
        self._hold_target = self._takeoff_target
        self._hold_speed_m_s = None
        self._set_mode(FlightMode.HOLD, "takeoff complete", user=True)

    def _idle(self, yaw: float) -> VehicleCommand:
        """Armed on the ground, not asked to climb: motors at idle (zero thrust)."""
        self._climb_rate_control = True
        self._last_vsp_down = None
        self._pc = PosControlState((0.0, 0.0, 0.0), self._hold_yaw)
        return VehicleCommand(thrust=0.0, attitude_q=quat_from_euler(0.0, 0.0, yaw))

    def _land_target(self, v: VehicleState, xy: tuple[float, float]) -> PosTarget:
        if self.config.fidelity is Fidelity.PX4:
            return self._land_target_px4(v, xy)
        h = self.config.home_ned_m[2] - v.position_ned_m[2]
        alt1, alt2 = self.params.get("MPC_LAND_ALT1"), self.params.get("MPC_LAND_ALT2")
        fast, slow = self.params.get("MPC_Z_V_AUTO_DN"), self.params.get("MPC_LAND_SPEED")
        if h >= alt1:
            speed = fast
        elif h <= alt2 or alt1 <= alt2:
            speed = slow
        else:
            speed = slow + (fast - slow) * (h - alt2) / (alt1 - alt2)
        return PosTarget(position_ned_m=(xy[0], xy[1], None), velocity_ned_m_s=(None, None, speed),
                         yaw_rad=self._hold_yaw, max_speed_down_m_s=max(speed, fast))

    def _rtl_target(self, v: VehicleState) -> PosTarget:
        home = self.config.home_ned_m
        p = v.position_ned_m
        return_z = self._rtl_z
        cruise = self.params.get("MPC_XY_CRUISE")
        if self._rtl_phase is _RtlPhase.CLIMB:
            if p[2] <= return_z + TAKEOFF_ACCEPT_M:
                self._rtl_phase = _RtlPhase.RETURN
                self._say(Severity.INFO, "RTL: return at %.0f m" % (home[2] - return_z))
            return PosTarget(position_ned_m=(p[0], p[1], return_z), yaw_rad=self._hold_yaw)
        if self._rtl_phase is _RtlPhase.RETURN:
            z = return_z
            if math.hypot(p[0] - home[0], p[1] - home[1]) < RTL_LAND_RADIUS_M:
                self._rtl_phase = _RtlPhase.LAND
                self._say(Severity.INFO, "RTL: landing at home")
            return PosTarget(position_ned_m=(home[0], home[1], z), yaw_rad=self._hold_yaw,
                             max_speed_xy_m_s=cruise)
        return self._land_target(v, (home[0], home[1]))

    # ----------------------------------------------------------------- PX4 profiles (Fidelity.PX4)
    def _reset_profiles_on_mode_change(self) -> None:
        if self.mode is self._profile_mode:
            return
        keep_traj = self._profile_mode is FlightMode.TAKEOFF and self.mode is FlightMode.HOLD
        self._profile_mode = self.mode
        self._tko_progress = 0.0
        self._vz_sp = None
        if not keep_traj:
            self._ztraj = None

    def _jerk_limits(self) -> auto_profiles.JerkLimits:
        g = self.params.get
        return auto_profiles.JerkLimits(g("MPC_TKO_SPEED"), g("MPC_Z_VEL_MAX_DN"), g("MPC_ACC_UP_MAX"),
                                        g("MPC_ACC_DOWN_MAX"), g("MPC_JERK_AUTO"))

    def _takeoff_px4(self, v: VehicleState, dt_s: float) -> VehicleCommand:
        """PX4's takeoff: idle through the spool-up after arming, then the thrust ramp, then the jerk-limited
        climb to the takeoff altitude (sitl_mock/auto_profiles.py)."""
        g = self.params.get
        tp = auto_profiles.TakeoffParams(g("COM_SPOOLUP_TIME"), g("MPC_TKO_RAMP_T"), g("MPC_TKO_SPEED"),
                                         g("MPC_Z_VEL_P_ACC"), self.config.vehicle.gravity_m_s2)
        armed_s = (self._now_us - (self._armed_us if self._armed_us is not None else self._now_us)) / 1e6
        yaw = self._hold_yaw if self._hold_yaw is not None else euler_from_quat(v.attitude_q)[2]
        if self._takeoff_reached(v) and self._detector.stage is LandStage.LANDED:
            # The target was clamped to the landed vehicle ("Already higher than takeoff altitude"): complete
            # at once, before any spool-up or ramp, and the vehicle idles on the ground in Hold.
            self._complete_takeoff()
            self._ztraj = None
            return self._idle(yaw)
        if v.on_ground and armed_s < tp.spoolup_s:
            self._pc = PosControlState((0.0, 0.0, 0.0), yaw)
            self._climb_rate_control = True
            self._last_vsp_down = None
            return VehicleCommand(thrust=0.0, attitude_q=quat_from_euler(0.0, 0.0, yaw))
        self._tko_progress = auto_profiles.advance_ramp(tp, self._tko_progress, dt_s)
        up = auto_profiles.takeoff_up_limit(tp, self._tko_progress)
        tgt = self._takeoff_target
        if self._ztraj is None:
            self._ztraj = Axis1D(v.position_ned_m[2])
        lim = self._jerk_limits()
        if self.config.home_ned_m[2] - v.position_ned_m[2] < g("MPC_LAND_ALT1"):
            # PX4 (FlightTaskAuto) emulates the motor ramp near the ground: the climb's acceleration is
            # limited to MPC_TKO_SPEED / MPC_TKO_RAMP_T, and the trajectory is pinned to the vehicle's height.
            acc = min(lim.accel_up_m_s2, tp.speed_m_s / max(tp.ramp_s, 1e-3))
            lim = replace(lim, accel_up_m_s2=acc, accel_down_m_s2=acc)
            pinned = replace(self._ztraj, position=v.position_ned_m[2])
        else:
            pinned = self._ztraj
        self._ztraj = auto_profiles.track_position(pinned, tgt[2], lim, dt_s, speed_up_m_s=max(0.0, up))
        t = self._ztraj
        if v.on_ground:  # no integrator windup before liftoff (PX4 resets it until the ramp lifts the vehicle)
            self._pc = PosControlState((0.0, 0.0, 0.0), yaw)
        if self._takeoff_reached(v):
            self._complete_takeoff()
            self._profile_mode = FlightMode.TAKEOFF  # so the Hold that follows keeps the trajectory
        target = PosTarget(position_ned_m=(tgt[0], tgt[1], t.position), velocity_ned_m_s=(None, None, t.velocity),
                           yaw_rad=self._hold_yaw, max_speed_up_m_s=up)
        return self._run_pos(v, target, dt_s, allow_idle=False)

    def _land_target_px4(self, v: VehicleState, xy: tuple[float, float]) -> PosTarget:
        """PX4's landing descent: MPC_LAND_SPEED, MPC_LAND_CRWL below MPC_LAND_ALT3 on the distance sensor
        (SIH's reads the height of the vehicle's resting point above the ground), changed jerk-limited."""
        g = self.params.get
        lp = auto_profiles.LandParams(g("MPC_LAND_ALT1"), g("MPC_LAND_ALT2"), g("MPC_LAND_ALT3"),
                                      g("MPC_Z_VEL_MAX_DN"), g("MPC_LAND_SPEED"), g("MPC_LAND_CRWL"))
        h = self.config.home_ned_m[2] - v.position_ned_m[2]
        speed = auto_profiles.land_speed(lp, h, auto_profiles.distance_sensor_m(self.config.vehicle, v))
        if self._vz_sp is None:
            self._vz_sp = Axis1D(0.0, v.velocity_ned_m_s[2])
        self._vz_sp = auto_profiles.track_velocity(self._vz_sp, speed, self._jerk_limits(), self._tick_s)
        s = self._vz_sp
        return PosTarget(position_ned_m=(xy[0], xy[1], None), velocity_ned_m_s=(None, None, s.velocity),
                         acceleration_ned_m_s2=(0.0, 0.0, s.acceleration), yaw_rad=self._hold_yaw,
                         max_speed_down_m_s=max(speed, s.velocity, lp.fast_m_s))

    def _run_pos(self, v: VehicleState, target: PosTarget, dt_s: float, allow_idle: bool) -> VehicleCommand:
        stage = self._detector.stage
        climb = _demands_climb(v, target)
        idle_stages: tuple[LandStage, ...] = (LandStage.MAYBE_LANDED, LandStage.LANDED)
        if self.config.fidelity is Fidelity.PX4:
            # PX4 (mc_pos_control) cuts the thrust already at ground contact ("flying but ground contact").
            idle_stages = (LandStage.GROUND_CONTACT, *idle_stages)
        idle = allow_idle and not climb and stage in idle_stages
        freeze = allow_idle and not climb and stage is LandStage.GROUND_CONTACT
        out = poscontrol.update(self._gains(), self._pc, v, target, dt_s, idle=idle, freeze_xy=freeze)
        self._pc = out.state
        self._climb_rate_control = True
        self._last_vsp_down = out.velocity_sp_ned_m_s[2]
        if idle and self.config.fidelity is Fidelity.PX4 and target.velocity_ned_m_s[2] is not None:
            # PX4's land detector sees the flight task's descent setpoint, not the idle override after it.
            self._last_vsp_down = target.velocity_ned_m_s[2]
        return out.command

    # ----------------------------------------------------------------- helpers
    def _gains(self) -> PosGains:
        g = self.params.get
        return PosGains(
            xy_p=g("MPC_XY_P"), z_p=g("MPC_Z_P"),
            xy_vel_p=g("MPC_XY_VEL_P_ACC"), xy_vel_i=g("MPC_XY_VEL_I_ACC"),
            z_vel_p=g("MPC_Z_VEL_P_ACC"), z_vel_i=g("MPC_Z_VEL_I_ACC"),
            xy_vel_max_m_s=g("MPC_XY_VEL_MAX"),
            z_vel_max_up_m_s=g("MPC_Z_VEL_MAX_UP"), z_vel_max_dn_m_s=g("MPC_Z_VEL_MAX_DN"),
            tilt_max_rad=math.radians(g("MPC_TILTMAX_AIR")),
            thr_min=g("MPC_THR_MIN"), thr_max=g("MPC_THR_MAX"), thr_hover=g("MPC_THR_HOVER"),
            gravity_m_s2=self.config.vehicle.gravity_m_s2,
        )

    def _land_params(self) -> LandDetectorParams:
        g = self.params.get
        return LandDetectorParams(
            z_vel_max_m_s=g("LNDMC_Z_VEL_MAX"), xy_vel_max_m_s=g("LNDMC_XY_VEL_MAX"),
            rot_max_rad_s=math.radians(g("LNDMC_ROT_MAX")), trigger_time_s=g("LNDMC_TRIG_TIME"),
            thr_min=g("MPC_THR_MIN"), thr_hover=g("MPC_THR_HOVER"), man_thr_min=g("MPC_MANTHR_MIN"),
            low_thrust_share=0.6 if self.config.fidelity is Fidelity.PX4 else 0.3,
        )

    def _set_mode(self, mode: FlightMode, reason: str, user: bool = False) -> None:
        """Switch modes; ``user``: the user chose it (a command, not a failsafe or a landing)."""
        if user:
            self.failsafe_active = False
        if user and mode in (FlightMode.HOLD, FlightMode.OFFBOARD, FlightMode.MISSION):
            self._mode_after_disarm = mode
        if mode is self.mode:
            return
        self.mode = mode
        self._log(ModeChange(self._now_us, mode, self.armed, reason))
        self._say(Severity.INFO, f"Mode {mode.name} ({reason})")

    def _set_armed(self, armed: bool, reason: str) -> None:
        if armed == self.armed:
            return
        self.armed = armed
        self._armed_us = self._now_us if armed else None
        if armed:
            self._taken_off = False
            self._landed_since_us = None
            self._say(Severity.INFO, f"Armed by {reason}")
        else:
            self._say(Severity.INFO, f"Disarmed by {reason}")
            self.failsafe_active = False
        self._log(ModeChange(self._now_us, self.mode, armed, reason))
        if armed and self.mode is FlightMode.TAKEOFF:
            self._plan_takeoff()
        if armed and self.mode is FlightMode.MISSION:
            self._begin_item()
        if not armed:
            # PX4 (UserModeIntention::onDisarm) returns to the last armable mode the user chose.
            if self._mode_after_disarm is FlightMode.HOLD:
                self._start_hold(None, "disarmed")
            else:
                self._set_mode(self._mode_after_disarm, "disarmed")

    def _log(self, change: ModeChange) -> None:
        self.mode_log.append(change)
        self._events.append(change)

    def _say(self, severity: Severity, text: str) -> None:
        self._events.append(StatusText(severity, text))

    def _refuse(self, text: str) -> MavResult:
        self._say(Severity.WARNING, text)
        return MavResult.TEMPORARILY_REJECTED

    def _deny(self, text: str) -> MavResult:
        self._say(Severity.WARNING, text)
        return MavResult.DENIED
