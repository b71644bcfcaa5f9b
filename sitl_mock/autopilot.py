"""The mock autopilot's state machine, as one object: composes the commander, the navigator, the flight control
and the land detector, and is what the I/O shell (``sitl_mock.runtime``) and the tests drive.

Pure: it takes decoded requests and the vehicle's true state with a time stamp (µs of the mock's boot
clock) and returns values — a MAV_RESULT for a command, accepted/rejected for a setpoint, a
``VehicleCommand`` for the physics each tick — and queues ``StatusText``, ``ModeChange``, ``MissionCurrent``
and ``MissionReached`` events for the I/O shell to send. No sockets, no clocks.

The parts, as PX4 separates them (each module's docstring says what of PX4 it imitates):
- ``sitl_mock.commander``: arming and its checks, mode switching and its acceptance rules, the offboard
  stream and its loss failsafe (COM_OBL_RC_ACT), auto-disarm (COM_DISARM_LAND, COM_DISARM_PRFLT), HEARTBEAT's
  base_mode and system_status;
- ``sitl_mock.navigator``: what Takeoff, Hold, Land, Return and Mission fly;
- ``sitl_mock.flight_control``: the position controller run on those targets and on offboard setpoints;
- ``sitl_mock.land_detector``: PX4's three-stage land detector, fed here each tick;
- ``sitl_mock.px4_enums`` and ``sitl_mock.autopilot_types``: the enumerations and the boundary values.
Each tick runs them in PX4's order: land detector, commander (announcements, failsafes, auto-disarm), then
the mode's flight.
"""

from __future__ import annotations

import math

from sitl_mock.autopilot_types import AutopilotConfig, CommandRequest, Event, ModeChange, SharedStatus
from sitl_mock.commander import Commander, Counters
from sitl_mock.fidelity import Fidelity
from sitl_mock.flight_control import FlightControl
from sitl_mock.geometry import euler_from_quat
from sitl_mock.land_detector import LandDetector, LandDetectorInput, LandDetectorParams, LandStage
from sitl_mock.mission import MissionItem
from sitl_mock.navigator import Navigator
from sitl_mock.px4_enums import FlightMode, LandedState, MavResult
from sitl_mock.px4_params import ParamStore
from sitl_mock.setpoints import AttitudeTarget, PositionTarget
from sitl_mock.vehicle import VehicleCommand, VehicleState


class Autopilot:
    """The state machine. Call ``update`` once per physics tick; the other methods as messages arrive."""

    def __init__(self, config: AutopilotConfig, params: ParamStore, initial: VehicleState,
                 armed: bool = False, time_us: int = 0) -> None:
        detector = LandDetector(_land_params(config, params), landed=initial.on_ground or not armed)
        self._shared = SharedStatus(config, params, detector, initial, time_us, armed,
                                    armed_us=time_us if armed else None)
        self._control = FlightControl(self._shared)
        self._navigator = Navigator(self._shared, self._control, initial, self._switch_mode)
        self._commander = Commander(self._shared, self._navigator, initial, time_us)
        self._last_thrust = initial.thrust_n / config.vehicle.max_thrust_n

    def _switch_mode(self, mode: FlightMode, reason: str, user: bool = False) -> None:
        # The navigator's requests (takeoff done: Hold; a mission's return item: Return) go to the commander,
        # which alone sets the mode.
        self._commander.set_mode(mode, reason, user)

    # ----------------------------------------------------------------- configuration and state
    @property
    def config(self) -> AutopilotConfig:
        """What the state machine was told at boot (a test may replace it, e.g. to move home)."""
        return self._shared.config

    @config.setter
    def config(self, config: AutopilotConfig) -> None:
        self._shared.config = config

    @property
    def params(self) -> ParamStore:
        """The parameters every part reads (the shell's PARAM_SET changes them in place)."""
        return self._shared.params

    @property
    def mode(self) -> FlightMode:
        """The current flight mode (a test may set it directly, bypassing the commander's rules)."""
        return self._shared.mode

    @mode.setter
    def mode(self, mode: FlightMode) -> None:
        self._shared.mode = mode

    @property
    def armed(self) -> bool:
        """True when armed."""
        return self._shared.armed

    @property
    def counters(self) -> Counters:
        """Refused inputs and bad-but-applied offboard setpoints."""
        return self._commander.counters

    @property
    def mode_log(self) -> list[ModeChange]:
        """Every mode or arming change since boot, oldest first (the boot state first)."""
        return self._commander.mode_log

    @property
    def health_check_period_s(self) -> float:
        """How often the commander checks the offboard stream (``commander.HEALTH_CHECK_PERIOD_S``; 0: every tick)."""
        return self._commander.health_check_period_s

    @health_check_period_s.setter
    def health_check_period_s(self, period_s: float) -> None:
        self._commander.health_check_period_s = period_s

    @property
    def failsafe_active(self) -> bool:
        """PX4's vehicle_status.failsafe: set by a failsafe action, cleared by the user's next mode change or a
        disarm."""
        return self._commander.failsafe_active

    @property
    def last_failsafe_us(self) -> int | None:
        """Boot time of the last failsafe action (None: none yet)."""
        return self._commander.last_failsafe_us

    @property
    def mission(self) -> tuple[MissionItem, ...]:
        """The mission being flown (``set_mission``)."""
        return self._navigator.mission

    @property
    def mission_seq(self) -> int:
        """The current mission item."""
        return self._navigator.mission_seq

    # ----------------------------------------------------------------- status for telemetry
    @property
    def land_stage(self) -> LandStage:
        """The land detector's stage."""
        return self._shared.detector.stage

    @property
    def landed(self) -> bool:
        """True when the land detector says landed."""
        return self._shared.detector.landed

    @property
    def landed_state(self) -> LandedState:
        """EXTENDED_SYS_STATE.landed_state."""
        return self._navigator.landed_state

    @property
    def base_mode(self) -> int:
        """HEARTBEAT.base_mode (``Commander.base_mode``)."""
        return self._commander.base_mode

    @property
    def system_status(self) -> int:
        """HEARTBEAT.system_status (``Commander.system_status``)."""
        return self._commander.system_status

    @property
    def mission_finished(self) -> bool:
        """True once the last mission item was done (until the mission restarts or changes)."""
        return self._navigator.mission_finished

    @property
    def last_setpoint_us(self) -> int | None:
        """Boot time of the last valid offboard setpoint."""
        return self._commander.last_setpoint_us

    def take_events(self) -> list[Event]:
        """Return and clear the queued events, oldest first."""
        out, self._shared.events = self._shared.events, []
        return out

    # ----------------------------------------------------------------- messages
    def handle_command(self, req: CommandRequest, now_us: int) -> MavResult:
        """Execute one command; the result goes into COMMAND_ACK. Unknown commands are UNSUPPORTED."""
        return self._commander.handle_command(req, now_us)

    def set_mission(self, items: tuple[MissionItem, ...], current_seq: int = 0) -> None:
        """A new mission (from the mission protocol); flying restarts at ``current_seq``."""
        self._navigator.set_mission(items, current_seq)

    def set_mission_current(self, seq: int) -> None:
        """Jump to item ``seq`` (MISSION_SET_CURRENT, DO_SET_MISSION_CURRENT); out-of-range values are ignored."""
        self._navigator.set_mission_current(seq)

    def crash(self, reason: str, now_us: int) -> None:
        """The vehicle hit something: motors stop (a forced disarm), as a real crash would end the flight."""
        self._commander.crash(reason, now_us)

    def offer_attitude_target(self, sp: AttitudeTarget, now_us: int) -> bool:
        """Validate and store a SET_ATTITUDE_TARGET; True when accepted (refreshes the offboard timer)."""
        return self._commander.offer_attitude_target(sp, now_us)

    def offer_position_target(self, sp: PositionTarget, now_us: int) -> bool:
        """Validate and store a SET_POSITION_TARGET_LOCAL_NED; True when accepted."""
        return self._commander.offer_position_target(sp, now_us)

    # ----------------------------------------------------------------- the tick
    def update(self, vehicle: VehicleState, now_us: int, dt_s: float) -> VehicleCommand:
        """Advance to ``now_us`` with the vehicle's true state; return the command for the physics."""
        s = self._shared
        s.vehicle = vehicle
        s.now_us = now_us
        s.tick_s = dt_s
        s.detector.params = _land_params(s.config, s.params)
        was = s.detector.stage
        stage = s.detector.update(LandDetectorInput(
            time_us=now_us,
            armed=s.armed,
            velocity_ned_m_s=vehicle.velocity_ned_m_s,
            rate_body_rad_s=vehicle.rate_body_rad_s,
            thrust=self._last_thrust,
            climb_rate_control=self._control.climb_rate_control,
            velocity_sp_down_m_s=self._control.last_vsp_down,
        ))
        self._commander.update(was, stage, now_us)
        cmd = self._fly(vehicle, dt_s)
        self._last_thrust = cmd.thrust
        return cmd

    def _fly(self, v: VehicleState, dt_s: float) -> VehicleCommand:
        _, _, yaw = euler_from_quat(v.attitude_q)
        if self._shared.config.fidelity is Fidelity.PX4:
            self._navigator.reset_profiles_on_mode_change()
        if not self._shared.armed:
            return self._control.disarmed(yaw)
        if self._shared.mode is FlightMode.OFFBOARD:
            return self._control.offboard(v, self._commander.offboard_setpoint, dt_s)
        return self._navigator.fly(v, yaw, dt_s)


def _land_params(config: AutopilotConfig, params: ParamStore) -> LandDetectorParams:
    g = params.get
    return LandDetectorParams(
        z_vel_max_m_s=g("LNDMC_Z_VEL_MAX"), xy_vel_max_m_s=g("LNDMC_XY_VEL_MAX"),
        rot_max_rad_s=math.radians(g("LNDMC_ROT_MAX")), trigger_time_s=g("LNDMC_TRIG_TIME"),
        thr_min=g("MPC_THR_MIN"), thr_hover=g("MPC_THR_HOVER"), man_thr_min=g("MPC_MANTHR_MIN"),
        low_thrust_share=0.6 if config.fidelity is Fidelity.PX4 else 0.3,
    )
