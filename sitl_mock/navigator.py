"""The mock autopilot's navigator: what the automatic modes fly — Takeoff, Hold (and DO_REPOSITION), Land,
Return and Mission — as PX4's navigator does, and each mode's entry (where it takes off to, lands, returns).

Given the mode the commander set, ``fly`` turns the vehicle's true state into a ``PosTarget`` for each tick and
runs it through the flight control; a finished takeoff and a mission's return item ask the commander for the
next mode (``ModeSwitch``), as PX4's navigator reports to its commander. Behaviour imitated (PX4's navigator,
FlightTaskAuto and mc_pos_control, re-implemented):
- Takeoff to param7 AMSL, NaN = MIS_TAKEOFF_ALT above the vehicle, one below it clamped to it ("Already higher
  than takeoff altitude": done at once, Hold); climbs at MPC_TKO_SPEED, then Hold (``Fidelity.PX4``: the
  spool-up, thrust ramp and jerk-limited climb of ``sitl_mock.auto_profiles``);
- Land descends at MPC_Z_V_AUTO_DN above MPC_LAND_ALT1, at MPC_LAND_SPEED below MPC_LAND_ALT2 (linear between;
  ``Fidelity.PX4``: PX4's land speed and crawl, jerk-limited);
- Return climbs to PX4's cone-limited return altitude, flies home at MPC_XY_CRUISE and lands;
- Hold brakes and holds where it stops (DO_REPOSITION: flies to the point); on the ground it idles;
- Mission flies the uploaded items (``sitl_mock.mission``) in order, reporting the current and reached ones.
Positions are NED metres from the mock's origin, yaw in radians. Pure: no sockets, no clocks.
"""

from __future__ import annotations

import math
from dataclasses import replace
from enum import Enum
from typing import Protocol

from sitl_mock import auto_profiles
from sitl_mock.auto_profiles import Axis1D
from sitl_mock.autopilot_types import MissionCurrent, MissionReached, SharedStatus
from sitl_mock.fidelity import Fidelity
from sitl_mock.flight_control import CLIMB_DEMAND_M, FlightControl
from sitl_mock.geometry import Vec3, euler_from_quat, is_finite
from sitl_mock.land_detector import LandStage
from sitl_mock.mission import (
    DO_CHANGE_SPEED,
    NAV_COMMANDS,
    NAV_DELAY,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    RELATIVE_FRAMES,
    MissionItem,
)
from sitl_mock.poscontrol import PosControlState, PosTarget
from sitl_mock.px4_enums import FlightMode, LandedState, MavResult, Severity
from sitl_mock.vehicle import VehicleCommand, VehicleState

TAKEOFF_ACCEPT_M = 0.3  # takeoff is complete within this height of its target
RTL_LAND_RADIUS_M = 0.5  # return's horizontal leg is done this close to home


class ModeSwitch(Protocol):
    """The commander's mode switch; ``user``: the user chose the mode (a command, not a failsafe or a landing)."""

    def __call__(self, mode: FlightMode, reason: str, user: bool = False) -> None: ...


class _RtlPhase(Enum):
    CLIMB = "climb"
    RETURN = "return"
    LAND = "land"


class Navigator:
    """The automatic modes' targets and flight; one per autopilot."""

    def __init__(self, shared: SharedStatus, control: FlightControl, initial: VehicleState,
                 set_mode: ModeSwitch) -> None:
        self._s = shared
        self._ctl = control
        self._set_mode = set_mode
        self._hold_target: Vec3 = initial.position_ned_m
        self._hold_yaw: float | None = euler_from_quat(initial.attitude_q)[2]
        self._hold_speed_m_s: float | None = None
        self._takeoff_target: Vec3 = initial.position_ned_m
        self._land_xy: tuple[float, float] = (initial.position_ned_m[0], initial.position_ned_m[1])
        self._rtl_phase = _RtlPhase.CLIMB
        self._takeoff_alt_z: float = math.nan  # requested takeoff altitude (NED z), NaN: MIS_TAKEOFF_ALT
        self._rtl_z = initial.position_ned_m[2]
        # The mission (set_mission) and where the flight is in it.
        self.mission: tuple[MissionItem, ...] = ()
        self.mission_seq = 0
        self._mission_finished = False
        self._mis_hold_until_us: int | None = None
        self._mis_speed_m_s: float | None = None
        self._mis_climb_first = False
        # Fidelity.PX4 profiles: takeoff ramp, vertical trajectory, land descent rate.
        self._tko_progress = 0.0
        self._ztraj: Axis1D | None = None
        self._vz_sp: Axis1D | None = None
        self._profile_mode = shared.mode

    # ----------------------------------------------------------------- status for telemetry
    @property
    def landed_state(self) -> LandedState:
        """EXTENDED_SYS_STATE.landed_state."""
        if self._s.detector.landed:
            return LandedState.ON_GROUND
        if self._s.mode is FlightMode.TAKEOFF:
            return LandedState.TAKEOFF
        rtl_landing = self._s.mode is FlightMode.RTL and self._rtl_phase is _RtlPhase.LAND
        item = self._current_item_command() if self._s.mode is FlightMode.MISSION else None
        if self._s.mode is FlightMode.LAND or rtl_landing or item == NAV_LAND:
            return LandedState.LANDING
        if item == NAV_TAKEOFF:
            return LandedState.TAKEOFF
        return LandedState.IN_AIR

    @property
    def mission_finished(self) -> bool:
        """True once the last mission item was done (until the mission restarts or changes)."""
        return self._mission_finished

    # ----------------------------------------------------------------- mode entry
    def ned_z_of(self, alt_m: float, frame: int | None) -> float:
        """NED z of an altitude given in ``frame``: relative to home, or AMSL (COMMAND_LONG: AMSL)."""
        if frame in RELATIVE_FRAMES:
            return self._s.config.home_ned_m[2] - alt_m
        return self._s.config.origin.alt_amsl_m - alt_m

    def start_takeoff(self, target_z_ned_m: float) -> MavResult:
        """Takeoff mode, armed or not (PX4 accepts it disarmed and takes off once armed).

        ``target_z_ned_m``: the requested altitude as NED z (NaN: MIS_TAKEOFF_ALT above the vehicle, as PX4's
        navigator takes it when no altitude is given).
        """
        self._takeoff_alt_z = target_z_ned_m
        self._set_mode(FlightMode.TAKEOFF, "takeoff", user=True)
        if self._s.armed:
            self.plan_takeoff()
        return MavResult.ACCEPTED

    def plan_takeoff(self) -> None:
        """Fix the takeoff target from the request and the vehicle's position now (PX4's set_takeoff_position)."""
        p = self._s.vehicle.position_ned_m
        home_z = self._s.config.home_ned_m[2]
        z = self._takeoff_alt_z
        if not math.isfinite(z):
            tko = self._s.params.get("MIS_TAKEOFF_ALT")
            z = p[2] - tko
            self._s.say(Severity.INFO, f"Using default takeoff altitude: {tko:.1f} m")
        if z > p[2]:
            # PX4: a requested altitude below the vehicle is not flown down to; it takes off to where it is.
            z = p[2]
            self._s.say(Severity.CRITICAL, "Already higher than takeoff altitude")
        self._takeoff_target = (p[0], p[1], z)
        amsl = self._s.config.origin.alt_amsl_m - z
        self._s.say(Severity.INFO, f"Takeoff to {home_z - z:.1f} m above home ({amsl:.1f} m AMSL)")

    def start_land(self, xy: tuple[float, float] | None, reason: str = "land") -> None:
        """Land mode at ``xy`` (NED m; None: where the vehicle is)."""
        p = self._s.vehicle.position_ned_m
        self._land_xy = xy if xy is not None else (p[0], p[1])
        self._set_mode(FlightMode.LAND, reason)

    def start_rtl(self, reason: str = "return") -> MavResult:
        """Return mode. On the ground (or disarmed) PX4 accepts it and does nothing: the vehicle stays put."""
        self._rtl_z = self._return_z()
        landed = not self._s.armed or self._s.detector.landed
        self._rtl_phase = _RtlPhase.LAND if landed else _RtlPhase.CLIMB
        self._set_mode(FlightMode.RTL, reason)
        return MavResult.ACCEPTED

    def _return_z(self) -> float:
        """The return altitude (NED z), fixed when Return starts: PX4's cone rule (RTL_CONE_ANG, RTL_MIN_DIST)
        lowers RTL_RETURN_ALT near home, never below where the vehicle is, never above home + RTL_RETURN_ALT."""
        home, p = self._s.config.home_ned_m, self._s.vehicle.position_ned_m
        g = self._s.params.get
        dist = math.hypot(p[0] - home[0], p[1] - home[1])
        max_h = g("RTL_RETURN_ALT")
        acc = g("NAV_ACC_RAD")
        cone = self._s.params.get_int("RTL_CONE_ANG")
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

    def start_hold(self, target: Vec3 | None, reason: str, yaw: float | None = None,
                   speed: float | None = None, user: bool = False) -> None:
        """Hold at ``target`` (NED m; None: where the vehicle stops), heading ``yaw`` (rad; None: the current
        one), at ``speed`` (m/s; None: MPC_XY_CRUISE)."""
        v = self._s.vehicle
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
        self._s.events.append(MissionCurrent(seq))
        if self._s.mode is FlightMode.MISSION and self._s.armed:
            self.begin_item()

    def _current_item_command(self) -> int | None:
        if self._mission_finished or not 0 <= self.mission_seq < len(self.mission):
            return None
        return self.mission[self.mission_seq].command

    def mission_flyable(self) -> bool:
        """PX4 needs a valid mission to enter or arm in Mission: here, one with a navigation item."""
        return any(it.command in NAV_COMMANDS for it in self.mission)

    def start_mission(self) -> None:
        """Mission mode: after a finished mission it restarts at item 0; armed, the current item starts now."""
        if self._mission_finished:
            self.mission_seq = 0
            self._mission_finished = False
            self._s.events.append(MissionCurrent(0))
        self._set_mode(FlightMode.MISSION, "mission", user=True)
        if self._s.armed:
            self.begin_item()

    def begin_item(self) -> None:
        """Start flying the current item (its hold timer and, on the ground, the climb before it)."""
        self._mis_hold_until_us = None
        self._mis_climb_first = False
        if self.mission_seq < len(self.mission):
            it = self.mission[self.mission_seq]
            self._mis_climb_first = self._s.detector.landed and it.command in (NAV_WAYPOINT, NAV_LOITER_TIME,
                                                                               NAV_LOITER_UNLIM)
            if it.command == NAV_LAND:
                p = self._s.vehicle.position_ned_m
                self._land_xy = self._item_xy(it) or (p[0], p[1])

    def _item_xy(self, it: MissionItem) -> tuple[float, float] | None:
        if not is_finite((it.lat_deg, it.lon_deg)) or (it.lat_deg == 0.0 and it.lon_deg == 0.0):
            return None
        ned = self._s.config.origin.to_local(it.lat_deg, it.lon_deg, self._s.config.origin.alt_amsl_m)
        return ned[0], ned[1]

    def _item_z(self, it: MissionItem) -> float | None:
        if not math.isfinite(it.alt_m):
            return None
        return self.ned_z_of(it.alt_m, 3 if it.frame in RELATIVE_FRAMES else 0)

    def _advance(self) -> None:
        """The current item is done: report it and go on to the next (or finish)."""
        self._s.events.append(MissionReached(self.mission_seq))
        if self.mission_seq + 1 < len(self.mission):
            self.mission_seq += 1
            self._s.events.append(MissionCurrent(self.mission_seq))
            self.begin_item()
        else:
            self._mission_finished = True
            self._s.say(Severity.INFO, "Mission finished, loitering")

    def _fly_mission(self, v: VehicleState, yaw: float, dt_s: float) -> VehicleCommand:
        """AUTO.MISSION: take off, fly to waypoints, loiter, land or return, in order; reached items are
        reported. After the last item the vehicle holds where it is (on the ground it idles)."""
        stage = self._s.detector.stage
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
            return self._ctl.run_pos(v, target, dt_s, allow_idle=False)
        it = self.mission[self.mission_seq]
        if it.command == NAV_RETURN_TO_LAUNCH:
            self._advance()
            self.start_rtl("mission: return")
            return self._ctl.run_pos(v, self._rtl_target(v), dt_s, allow_idle=True)
        if it.command == NAV_LAND:
            if stage is LandStage.LANDED:
                self._advance()
                return self._idle(yaw)
            return self._ctl.run_pos(v, self._land_target(v, self._land_xy), dt_s, allow_idle=True)
        xy = self._item_xy(it) or (p[0], p[1])
        z = self._item_z(it)
        if z is None:
            z = p[2]
        alt_rad = self._s.params.get("NAV_MC_ALT_RAD")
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
        acc_rad = it.params[1] if it.command == NAV_WAYPOINT and it.params[1] > 0.0 else self._s.params.get(
            "NAV_ACC_RAD")
        dist = math.hypot(p[0] - xy[0], p[1] - xy[1])
        there = dist <= acc_rad and abs(p[2] - z) <= alt_rad and not v.on_ground
        if it.command == NAV_TAKEOFF:
            there = abs(p[2] - z) <= alt_rad and (not v.on_ground or z >= p[2])
        if there and it.command != NAV_LOITER_UNLIM:
            hold_s = it.params[0] if it.command in (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_DELAY) else 0.0
            if not math.isfinite(hold_s) or hold_s < 0.0:
                hold_s = 0.0
            if self._mis_hold_until_us is None:
                self._mis_hold_until_us = self._s.now_us + round(hold_s * 1e6)
            if self._s.now_us >= self._mis_hold_until_us:
                self._advance()
        speed = self._mis_speed_m_s or self._s.params.get("MPC_XY_CRUISE")
        up = self._s.params.get("MPC_TKO_SPEED") if (it.command == NAV_TAKEOFF or self._mis_climb_first) else None
        target = PosTarget(position_ned_m=(xy[0], xy[1], z), yaw_rad=self._hold_yaw, max_speed_xy_m_s=speed,
                           max_speed_up_m_s=up)
        if stage is LandStage.LANDED and z >= p[2] - CLIMB_DEMAND_M:
            return self._idle(yaw)
        return self._ctl.run_pos(v, target, dt_s, allow_idle=False)

    # ----------------------------------------------------------------- the tick
    def fly(self, v: VehicleState, yaw: float, dt_s: float) -> VehicleCommand:
        """The command for an armed vehicle in an automatic mode (Takeoff, Mission, Land, Return, Hold)."""
        px4 = self._s.config.fidelity is Fidelity.PX4
        stage = self._s.detector.stage
        if self._s.mode is FlightMode.TAKEOFF and px4:
            return self._takeoff_px4(v, dt_s)
        if self._s.mode is FlightMode.TAKEOFF:
            tko = self._s.params.get("MPC_TKO_SPEED")
            target = PosTarget(position_ned_m=self._takeoff_target, yaw_rad=self._hold_yaw,
                               max_speed_up_m_s=tko)
            if self._takeoff_reached(v):
                self._complete_takeoff()
                if stage is LandStage.LANDED:
                    return self._idle(yaw)
            return self._ctl.run_pos(v, target, dt_s, allow_idle=False)
        if self._s.mode is FlightMode.MISSION:
            return self._fly_mission(v, yaw, dt_s)
        if self._s.mode is FlightMode.LAND:
            return self._ctl.run_pos(v, self._land_target(v, self._land_xy), dt_s, allow_idle=True)
        if self._s.mode is FlightMode.RTL:
            return self._ctl.run_pos(v, self._rtl_target(v), dt_s, allow_idle=True)
        # HOLD: on the ground an armed vehicle idles (it takes off only when told to).
        if stage is LandStage.LANDED:
            return self._idle(yaw)
        speed = self._hold_speed_m_s or self._s.params.get("MPC_XY_CRUISE")
        target = PosTarget(position_ned_m=self._hold_target, yaw_rad=self._hold_yaw, max_speed_xy_m_s=speed)
        if px4 and self._ztraj is not None:  # after a takeoff the climb's smooth trajectory carries on
            self._ztraj = auto_profiles.track_position(self._ztraj, self._hold_target[2], self._jerk_limits(),
                                                       dt_s)
            t = self._ztraj
            target = PosTarget(position_ned_m=(self._hold_target[0], self._hold_target[1], t.position),
                               velocity_ned_m_s=(None, None, t.velocity), acceleration_ned_m_s2=(0.0, 0.0, 0.0),
                               yaw_rad=self._hold_yaw, max_speed_xy_m_s=speed)
        return self._ctl.run_pos(v, target, dt_s, allow_idle=False)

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
        """Armed on the ground, not asked to climb: motors at idle (zero thrust), holding the mode's heading."""
        return self._ctl.idle(yaw, self._hold_yaw)

    def _land_target(self, v: VehicleState, xy: tuple[float, float]) -> PosTarget:
        if self._s.config.fidelity is Fidelity.PX4:
            return self._land_target_px4(v, xy)
        h = self._s.config.home_ned_m[2] - v.position_ned_m[2]
        alt1, alt2 = self._s.params.get("MPC_LAND_ALT1"), self._s.params.get("MPC_LAND_ALT2")
        fast, slow = self._s.params.get("MPC_Z_V_AUTO_DN"), self._s.params.get("MPC_LAND_SPEED")
        if h >= alt1:
            speed = fast
        elif h <= alt2 or alt1 <= alt2:
            speed = slow
        else:
            speed = slow + (fast - slow) * (h - alt2) / (alt1 - alt2)
        return PosTarget(position_ned_m=(xy[0], xy[1], None), velocity_ned_m_s=(None, None, speed),
                         yaw_rad=self._hold_yaw, max_speed_down_m_s=max(speed, fast))

    def _rtl_target(self, v: VehicleState) -> PosTarget:
        home = self._s.config.home_ned_m
        p = v.position_ned_m
        return_z = self._rtl_z
        cruise = self._s.params.get("MPC_XY_CRUISE")
        if self._rtl_phase is _RtlPhase.CLIMB:
            if p[2] <= return_z + TAKEOFF_ACCEPT_M:
                self._rtl_phase = _RtlPhase.RETURN
                self._s.say(Severity.INFO, "RTL: return at %.0f m" % (home[2] - return_z))
            return PosTarget(position_ned_m=(p[0], p[1], return_z), yaw_rad=self._hold_yaw)
        if self._rtl_phase is _RtlPhase.RETURN:
            z = return_z
            if math.hypot(p[0] - home[0], p[1] - home[1]) < RTL_LAND_RADIUS_M:
                self._rtl_phase = _RtlPhase.LAND
                self._s.say(Severity.INFO, "RTL: landing at home")
            return PosTarget(position_ned_m=(home[0], home[1], z), yaw_rad=self._hold_yaw,
                             max_speed_xy_m_s=cruise)
        return self._land_target(v, (home[0], home[1]))

    # ----------------------------------------------------------------- PX4 profiles (Fidelity.PX4)
    def reset_profiles_on_mode_change(self) -> None:
        """A new mode starts its profiles afresh; the Hold after a Takeoff keeps the climb's trajectory."""
        if self._s.mode is self._profile_mode:
            return
        keep_traj = self._profile_mode is FlightMode.TAKEOFF and self._s.mode is FlightMode.HOLD
        self._profile_mode = self._s.mode
        self._tko_progress = 0.0
        self._vz_sp = None
        if not keep_traj:
            self._ztraj = None

    def _jerk_limits(self) -> auto_profiles.JerkLimits:
        g = self._s.params.get
        return auto_profiles.JerkLimits(g("MPC_TKO_SPEED"), g("MPC_Z_VEL_MAX_DN"), g("MPC_ACC_UP_MAX"),
                                        g("MPC_ACC_DOWN_MAX"), g("MPC_JERK_AUTO"))

    def _takeoff_px4(self, v: VehicleState, dt_s: float) -> VehicleCommand:
        """PX4's takeoff: idle through the spool-up after arming, then the thrust ramp, then the jerk-limited
        climb to the takeoff altitude (sitl_mock/auto_profiles.py)."""
        g = self._s.params.get
        tp = auto_profiles.TakeoffParams(g("COM_SPOOLUP_TIME"), g("MPC_TKO_RAMP_T"), g("MPC_TKO_SPEED"),
                                         g("MPC_Z_VEL_P_ACC"), self._s.config.vehicle.gravity_m_s2)
        armed_s = (self._s.now_us - (self._s.armed_us if self._s.armed_us is not None else self._s.now_us)) / 1e6
        yaw = self._hold_yaw if self._hold_yaw is not None else euler_from_quat(v.attitude_q)[2]
        if self._takeoff_reached(v) and self._s.detector.stage is LandStage.LANDED:
            # The target was clamped to the landed vehicle ("Already higher than takeoff altitude"): complete
            # at once, before any spool-up or ramp, and the vehicle idles on the ground in Hold.
            self._complete_takeoff()
            self._ztraj = None
            return self._idle(yaw)
        if v.on_ground and armed_s < tp.spoolup_s:
            return self._ctl.idle(yaw, yaw)
        self._tko_progress = auto_profiles.advance_ramp(tp, self._tko_progress, dt_s)
        up = auto_profiles.takeoff_up_limit(tp, self._tko_progress)
        tgt = self._takeoff_target
        if self._ztraj is None:
            self._ztraj = Axis1D(v.position_ned_m[2])
        lim = self._jerk_limits()
        if self._s.config.home_ned_m[2] - v.position_ned_m[2] < g("MPC_LAND_ALT1"):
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
            self._ctl.pc = PosControlState((0.0, 0.0, 0.0), yaw)
        if self._takeoff_reached(v):
            self._complete_takeoff()
            self._profile_mode = FlightMode.TAKEOFF  # so the Hold that follows keeps the trajectory
        target = PosTarget(position_ned_m=(tgt[0], tgt[1], t.position), velocity_ned_m_s=(None, None, t.velocity),
                           yaw_rad=self._hold_yaw, max_speed_up_m_s=up)
        return self._ctl.run_pos(v, target, dt_s, allow_idle=False)

    def _land_target_px4(self, v: VehicleState, xy: tuple[float, float]) -> PosTarget:
        """PX4's landing descent: MPC_LAND_SPEED, MPC_LAND_CRWL below MPC_LAND_ALT3 on the distance sensor
        (SIH's reads the height of the vehicle's resting point above the ground), changed jerk-limited."""
        g = self._s.params.get
        lp = auto_profiles.LandParams(g("MPC_LAND_ALT1"), g("MPC_LAND_ALT2"), g("MPC_LAND_ALT3"),
                                      g("MPC_Z_VEL_MAX_DN"), g("MPC_LAND_SPEED"), g("MPC_LAND_CRWL"))
        h = self._s.config.home_ned_m[2] - v.position_ned_m[2]
        speed = auto_profiles.land_speed(lp, h, auto_profiles.distance_sensor_m(self._s.config.vehicle, v))
        if self._vz_sp is None:
            self._vz_sp = Axis1D(0.0, v.velocity_ned_m_s[2])
        self._vz_sp = auto_profiles.track_velocity(self._vz_sp, speed, self._jerk_limits(), self._s.tick_s)
        s = self._vz_sp
        return PosTarget(position_ned_m=(xy[0], xy[1], None), velocity_ned_m_s=(None, None, s.velocity),
                         acceleration_ned_m_s2=(0.0, 0.0, s.acceleration), yaw_rad=self._hold_yaw,
                         max_speed_down_m_s=max(speed, s.velocity, lp.fast_m_s))

