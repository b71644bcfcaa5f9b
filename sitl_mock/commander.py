"""The mock autopilot's commander: arming and disarming, mode switching, the failsafes, and what it announces.

It answers the commands (a MAV_RESULT for COMMAND_ACK), takes in the offboard setpoints and watches their
stream, runs the offboard-loss failsafe and auto-disarm, and alone writes the mode and arming state. What the
automatic modes fly is the navigator's (``sitl_mock.navigator``): the commander tells it which mode starts
and where to (a takeoff altitude, a land or reposition point). Behaviour imitated (PX4's commander,
re-implemented):
- boots disarmed in Hold (AUTO_LOITER); arming only on the ground, in Hold, Takeoff, Mission (with a mission)
  or Offboard (with a live stream), unless forced with param2 = 21196; disarming only when landed, unless
  forced;
- Takeoff is accepted armed or not (disarmed it waits for the arm); a landed vehicle whose takeoff was done at
  once ("Already higher than takeoff altitude") stays down and COM_DISARM_PRFLT disarms it;
- a mode whose requirement is missing (Offboard without a live stream, stick modes without RC, Mission
  without a mission) is ACCEPTED and not entered, with "Switching to X is currently not available" (PX4
  SITL measured);
- the offboard stream is checked at commander's 10 Hz (``HEALTH_CHECK_PERIOD_S``); once it has stopped for
  COM_OF_LOSS_T the COM_OBL_RC_ACT action runs at once: 3 Return, 4 Land, 5 Hold, 6/7 disarm, and 0/1/2
  (and out-of-range values) Return — PX4's fallback chain without RC. The failsafe acts only while armed;
- auto-disarm COM_DISARM_LAND after landing (COM_DISARM_PRFLT after an arm without takeoff);
- after any disarm the mode reverts to the last mode the user chose that does not prevent arming (Hold,
  Mission or Offboard; Land, Return and Takeoff are never kept), as PX4's ``UserModeIntention::onDisarm``
  does: a vehicle that landed in Offboard stays in Offboard;
- location commands (takeoff, land, reposition) take a global frame only: other COMMAND_INT frames are
  DENIED, as are latitudes/longitudes out of range (PX4 main answers COMMAND_UNSUPPORTED_MAV_FRAME for the
  frames, a result pymavlink 2.4.50's common.xml does not have);
- HEARTBEAT.base_mode from PX4's control-mode flags (``base_mode``), system_status from the failsafe state.
Attitude setpoints with bad numbers are applied as PX4 applies them (``sitl_mock.setpoints``: saturated
thrust, no attitude torque for a NaN attitude), counted in ``counters.bad_setpoints`` and reported in a
STATUSTEXT; only what PX4 also ignores is rejected (it neither reaches the physics nor refreshes the timer).
Times are µs of the mock's boot clock. Pure: no sockets, no clocks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from sitl_mock.autopilot_types import CommandRequest, ModeChange, SharedStatus
from sitl_mock.geometry import is_finite
from sitl_mock.land_detector import LandStage
from sitl_mock.mission import GLOBAL_FRAMES
from sitl_mock.navigator import Navigator
from sitl_mock.poscontrol import PosTarget
from sitl_mock.px4_enums import AUTO_MODES, FORCE_MAGIC, PX4_MODE_NAMES, FlightMode, MavCmd, MavResult, Severity
from sitl_mock.setpoints import (
    AttitudeTarget,
    PositionTarget,
    Rejected,
    ValidAttitude,
    validate_attitude,
    validate_position,
)
from sitl_mock.vehicle import VehicleState

# PX4's commander runs its health checks (which notice a lost offboard stream) every 100 ms; the failsafe acts
# on the next commander cycle. 0 checks every tick (``Autopilot.health_check_period_s`` overrides it).
HEALTH_CHECK_PERIOD_S = 0.1
# A STATUSTEXT about bad-but-applied offboard setpoints goes out at the first one and then at most this often.
BAD_SETPOINT_REPORT_PERIOD_S = 5.0

# The modes PX4 arms in (with their own checks), and the stick modes, which need RC the mock does not have.
_ARMABLE = frozenset({FlightMode.HOLD, FlightMode.TAKEOFF, FlightMode.OFFBOARD, FlightMode.MISSION})
_NEEDS_PILOT = frozenset({FlightMode.MANUAL, FlightMode.ALTCTL, FlightMode.POSCTL, FlightMode.ACRO,
                          FlightMode.STABILIZED})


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


class Commander:
    """Arming, modes, commands, the offboard stream and the failsafes; one per autopilot."""

    def __init__(self, shared: SharedStatus, navigator: Navigator, initial: VehicleState, time_us: int) -> None:
        self._s = shared
        self._nav = navigator
        self.counters = Counters()
        self.mode_log: list[ModeChange] = []
        self._offboard_sp: ValidAttitude | PosTarget | None = None
        self._last_sp_us: int | None = None
        self.last_failsafe_us: int | None = None
        self._landed_since_us: int | None = None
        self._taken_off = shared.armed and not initial.on_ground
        # PX4's UserModeIntention: the last user-chosen mode that allows arming, restored on disarm.
        self._mode_after_disarm = FlightMode.HOLD
        self._next_health_check_us = time_us
        self.health_check_period_s = HEALTH_CHECK_PERIOD_S  # per instance, for a fidelity switch or a test
        self._offboard_lost = False
        self.failsafe_active = False  # PX4's vehicle_status.failsafe: set by a failsafe action, cleared by
        # the user's next mode change or a disarm
        self._bad_reported_us: int | None = None
        self._bad_reported_count = 0
        self._log(ModeChange(time_us, shared.mode, shared.armed, "boot"))

    # ----------------------------------------------------------------- status for telemetry
    @property
    def base_mode(self) -> int:
        """HEARTBEAT.base_mode as PX4's HEARTBEAT stream builds it from vehicle_control_mode.

        CUSTOM_MODE_ENABLED (1) always; SAFETY_ARMED (128) when armed; the automatic modes (Takeoff, Hold,
        Mission, Return, Land) add AUTO (4) | GUIDED (8) | STABILIZE (16): 29 disarmed, 157 armed; Offboard adds
        STABILIZE when its setpoints control attitude or more (not for body rates); the stick modes add
        MANUAL_INPUT (64), and STABILIZE except in Acro.
        """
        flags = 1 | (128 if self._s.armed else 0)
        if self._s.mode in AUTO_MODES:
            flags |= 4 | 8 | 16
        elif self._s.mode is FlightMode.OFFBOARD:
            sp = self._offboard_sp
            if isinstance(sp, PosTarget) or (isinstance(sp, ValidAttitude) and sp.uses_attitude):
                flags |= 16
        elif self._s.mode is FlightMode.ACRO:
            flags |= 64
        else:
            flags |= 64 | 16
        return flags

    @property
    def system_status(self) -> int:
        """MAV_STATE as PX4's heartbeat: CRITICAL (5) when armed with a failsafe action running, ACTIVE (4)
        when armed, STANDBY (3) otherwise."""
        if self._s.armed:
            return 5 if self.failsafe_active else 4
        return 3

    @property
    def last_setpoint_us(self) -> int | None:
        """Boot time of the last valid offboard setpoint."""
        return self._last_sp_us

    @property
    def offboard_setpoint(self) -> ValidAttitude | PosTarget | None:
        """The last accepted offboard setpoint (None before the first)."""
        return self._offboard_sp

    # ----------------------------------------------------------------- commands
    def handle_command(self, req: CommandRequest, now_us: int) -> MavResult:
        """Execute one command; the result goes into COMMAND_ACK. Unknown commands are UNSUPPORTED."""
        self._s.now_us = now_us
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
            if self._s.armed:
                return MavResult.ACCEPTED
            if not force:
                if not self._s.detector.landed:
                    return self._refuse("Arming denied: vehicle not landed")
                if self._s.mode not in _ARMABLE:
                    return self._refuse(f"Arming denied: not possible in {self._s.mode.name}")
                if self._s.mode is FlightMode.OFFBOARD and not self._stream_live():
                    return self._refuse("Arming denied: no offboard signal")
                if self._s.mode is FlightMode.MISSION and not self._nav.mission_flyable():
                    return self._refuse("Arming denied: no valid mission available")
            self._set_armed(True, "arm command" + (" (forced)" if force else ""))
            return MavResult.ACCEPTED
        if arm == 0.0:
            if not self._s.armed:
                return MavResult.ACCEPTED
            if not force and not self._s.detector.landed:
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
        if mode is self._s.mode:
            self.failsafe_active = False  # the user chose it: a takeover, as PX4 counts a mode selection
            return MavResult.ACCEPTED
        # Modes whose requirement is missing: PX4 SITL (measured) ACKs ACCEPTED and stays in the mode it is in,
        # saying so; the mock does the same rather than TEMPORARILY_REJECTED.
        reason = None
        if mode in _NEEDS_PILOT:
            reason = "no manual control input"
        elif mode is FlightMode.OFFBOARD and not self._stream_live():
            reason = "no offboard signal"
        elif mode is FlightMode.MISSION and not self._nav.mission_flyable():
            reason = "no valid mission available"
        elif mode is FlightMode.READY:
            reason = "not a selectable mode"
        if reason is not None:
            self._s.say(Severity.CRITICAL, f"Switching to {PX4_MODE_NAMES[mode]} is currently not available: {reason}")
            return MavResult.ACCEPTED
        if mode is FlightMode.OFFBOARD:
            self.set_mode(mode, "offboard requested", user=True)
            return MavResult.ACCEPTED
        if mode is FlightMode.TAKEOFF:
            return self._nav.start_takeoff(math.nan)
        if mode is FlightMode.LAND:
            self._nav.start_land(None)
            return MavResult.ACCEPTED
        if mode is FlightMode.RTL:
            return self._nav.start_rtl()
        if mode is FlightMode.MISSION:
            self._nav.start_mission()
            return MavResult.ACCEPTED
        self._nav.start_hold(None, "hold requested", user=True)
        return MavResult.ACCEPTED

    def _location_refused(self, req: CommandRequest, name: str) -> MavResult | None:
        """DENIED (with a STATUSTEXT) for a frame or a latitude/longitude the command cannot use, else None."""
        if req.frame is not None and req.frame not in GLOBAL_FRAMES:
            return self._deny(f"{name} denied: frame {req.frame} not supported (global frames only)")
        lat, lon = req.params[4], req.params[5]
        if (math.isfinite(lat) and abs(lat) > 90.0) or (math.isfinite(lon) and abs(lon) > 180.0):
            return self._deny(f"{name} denied: latitude/longitude out of range")
        return None

    def _cmd_takeoff(self, req: CommandRequest) -> MavResult:
        refused = self._location_refused(req, "Takeoff")
        if refused is not None:
            return refused
        alt = req.params[6]
        return self._nav.start_takeoff(self._nav.ned_z_of(alt, req.frame) if math.isfinite(alt) else math.nan)

    def _cmd_land(self, req: CommandRequest) -> MavResult:
        refused = self._location_refused(req, "Land")
        if refused is not None:
            return refused
        lat, lon = req.params[4], req.params[5]
        xy = None
        if is_finite((lat, lon)):
            ned = self._s.config.origin.to_local(lat, lon, self._s.config.origin.alt_amsl_m)
            xy = (ned[0], ned[1])
        self._nav.start_land(xy)
        return MavResult.ACCEPTED

    def _cmd_rtl(self, req: CommandRequest) -> MavResult:
        return self._nav.start_rtl()

    def _cmd_reposition(self, req: CommandRequest) -> MavResult:
        refused = self._location_refused(req, "Reposition")
        if refused is not None:
            return refused
        if not self._s.armed or self._s.detector.landed:
            return self._refuse("Reposition denied: not flying")
        speed, _flags, _, yaw_deg, lat, lon, alt = req.params
        p = self._s.vehicle.position_ned_m
        origin = self._s.config.origin
        if is_finite((lat, lon)):
            ned = origin.to_local(lat, lon, origin.alt_amsl_m)
            nx, ny = ned[0], ned[1]
        else:  # not set (NaN, or COMMAND_INT's INT32_MAX marker): keep the current position
            nx, ny = p[0], p[1]
        nz = self._nav.ned_z_of(alt, req.frame) if math.isfinite(alt) else p[2]
        if not is_finite((nx, ny, nz)):
            return self._deny("Reposition denied: target not finite")
        yaw = math.radians(yaw_deg) if math.isfinite(yaw_deg) else None
        self._nav.start_hold((nx, ny, nz), "reposition", yaw=yaw,
                         speed=speed if math.isfinite(speed) and speed > 0.0 else None, user=True)
        return MavResult.ACCEPTED

    def crash(self, reason: str, now_us: int) -> None:
        """The vehicle hit something: motors stop (a forced disarm), as a real crash would end the flight."""
        self._s.now_us = now_us
        self._s.say(Severity.CRITICAL, f"Crash: {reason}")
        self._set_armed(False, "crash")

    # ----------------------------------------------------------------- offboard setpoints
    def offer_attitude_target(self, sp: AttitudeTarget, now_us: int) -> bool:
        """Validate and store a SET_ATTITUDE_TARGET; True when accepted (refreshes the offboard timer)."""
        last = self._offboard_sp.thrust if isinstance(self._offboard_sp, ValidAttitude) else None
        valid = validate_attitude(sp, last if last is not None else self._s.params.get("MPC_THR_HOVER"))
        return self._accept(valid, now_us)

    def offer_position_target(self, sp: PositionTarget, now_us: int) -> bool:
        """Validate and store a SET_POSITION_TARGET_LOCAL_NED; True when accepted."""
        return self._accept(validate_position(sp, self._s.vehicle, self._s.config.home_ned_m), now_us)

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
        self._s.say(Severity.WARNING, f"Offboard: {c.bad_setpoints} bad setpoints applied as PX4 would ({worst})")

    def _stream_live(self) -> bool:
        if self._last_sp_us is None or self._offboard_sp is None:
            return False
        return self._s.now_us - self._last_sp_us <= self._s.params.get("COM_OF_LOSS_T") * 1e6

    # ----------------------------------------------------------------- the tick
    def update(self, was: LandStage, stage: LandStage, now_us: int) -> None:
        """Commander's cycle, after the land detector went from ``was`` to ``stage``: announce a takeoff or a
        landing, check the offboard stream and run its failsafe, auto-disarm."""
        if self._s.armed:
            if was is LandStage.LANDED and stage is not LandStage.LANDED:
                self._taken_off = True
                self._s.say(Severity.INFO, "Takeoff detected")
            elif was is not LandStage.LANDED and stage is LandStage.LANDED:
                self._s.say(Severity.INFO, "Landing detected")
        if self._health_check_due(now_us):
            # Commander's health check (10 Hz) notices the lost stream; the failsafe acts on it at once.
            self._offboard_lost = not self._stream_live()
        self._check_offboard_loss()
        self._check_auto_disarm()

    def _health_check_due(self, now_us: int) -> bool:
        if now_us < self._next_health_check_us:
            return False
        period_us = round(self.health_check_period_s * 1e6)
        self._next_health_check_us = now_us + period_us if period_us > 0 else now_us
        return True

    def _check_offboard_loss(self) -> None:
        # PX4's failsafes act only on an armed vehicle: a disarmed one sitting in Offboard (after landing
        # there) just cannot arm until the stream is back.
        if not self._s.armed or self._s.mode is not FlightMode.OFFBOARD or not self._offboard_lost:
            return
        # PX4 switches on the value as stored, so an out-of-range one takes the switch's default: Position.
        action = self._s.params.get_raw_int("COM_OBL_RC_ACT")
        self.last_failsafe_us = self._s.now_us
        self.failsafe_active = True
        if action in (6, 7):
            self._s.say(Severity.CRITICAL, "Failsafe activated: no offboard signal, "
                        + ("flight termination" if action == 6 else "disarming"))
            # The mode then reverts like after any disarm (the mock has no termination state).
            self._set_armed(False, "offboard lost: " + ("terminate" if action == 6 else "disarm"))
        elif action == 4:
            self._s.say(Severity.CRITICAL, "Failsafe activated: no offboard signal, switching to Land")
            self._nav.start_land(None, "offboard lost")
        elif action == 5:
            self._s.say(Severity.CRITICAL, "Failsafe activated: no offboard signal, switching to Hold")
            self._nav.start_hold(None, "offboard lost")
        else:
            # 3 Return; 0 Position, 1 Altitude, 2 Stabilized and any other value: without RC PX4's mode
            # fallback chain (Position → Altitude → Stabilized, none can run without sticks) ends in Return.
            self._s.say(Severity.CRITICAL, "Failsafe activated: no offboard signal, switching to Return")
            self._nav.start_rtl("offboard lost")

    def _check_auto_disarm(self) -> None:
        if not self._s.armed:
            self._landed_since_us = None
            return
        if not self._s.detector.landed:
            self._landed_since_us = None
            return
        if self._landed_since_us is None:
            self._landed_since_us = self._s.now_us
        limit = self._s.params.get("COM_DISARM_LAND" if self._taken_off else "COM_DISARM_PRFLT")
        if limit <= 0.0:
            return
        if self._s.now_us - self._landed_since_us >= limit * 1e6:
            self._set_armed(False, "landing" if self._taken_off else "auto-disarm: no takeoff after arming")

    # ----------------------------------------------------------------- mode and arming state
    def set_mode(self, mode: FlightMode, reason: str, user: bool = False) -> None:
        """Switch modes; ``user``: the user chose it (a command, not a failsafe or a landing)."""
        if user:
            self.failsafe_active = False
        if user and mode in (FlightMode.HOLD, FlightMode.OFFBOARD, FlightMode.MISSION):
            self._mode_after_disarm = mode
        if mode is self._s.mode:
            return
        self._s.mode = mode
        self._log(ModeChange(self._s.now_us, mode, self._s.armed, reason))
        self._s.say(Severity.INFO, f"Mode {mode.name} ({reason})")

    def _set_armed(self, armed: bool, reason: str) -> None:
        if armed == self._s.armed:
            return
        self._s.armed = armed
        self._s.armed_us = self._s.now_us if armed else None
        if armed:
            self._taken_off = False
            self._landed_since_us = None
            self._s.say(Severity.INFO, f"Armed by {reason}")
        else:
            self._s.say(Severity.INFO, f"Disarmed by {reason}")
            self.failsafe_active = False
        self._log(ModeChange(self._s.now_us, self._s.mode, armed, reason))
        if armed and self._s.mode is FlightMode.TAKEOFF:
            self._nav.plan_takeoff()
        if armed and self._s.mode is FlightMode.MISSION:
            self._nav.begin_item()
        if not armed:
            # PX4 (UserModeIntention::onDisarm) returns to the last armable mode the user chose.
            if self._mode_after_disarm is FlightMode.HOLD:
                self._nav.start_hold(None, "disarmed")
            else:
                self.set_mode(self._mode_after_disarm, "disarmed")

    def _log(self, change: ModeChange) -> None:
        self.mode_log.append(change)
        self._s.events.append(change)

    def _refuse(self, text: str) -> MavResult:
        self._s.say(Severity.WARNING, text)
        return MavResult.TEMPORARILY_REJECTED

    def _deny(self, text: str) -> MavResult:
        self._s.say(Severity.WARNING, text)
        return MavResult.DENIED
