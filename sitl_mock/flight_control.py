"""The mock autopilot's flight control: turns a mode's target into the ``VehicleCommand`` for the physics.

It runs PX4's position controller (``sitl_mock.poscontrol``, gains from the MPC_* parameters) on a
``PosTarget`` from the navigator or an offboard position setpoint, with PX4's idle-on-the-ground rules (no
thrust once the land detector sees ground contact or more, unless the target asks to climb); passes offboard
attitude and body-rate setpoints through; and gives the outputs for a disarmed vehicle and one idling on the
ground. It keeps the controller state the land detector reads back: whether the vertical axis is in
climb-rate control and the last descent setpoint (NED m/s, down positive). Pure: no sockets, no clocks.
"""

from __future__ import annotations

import math

from sitl_mock import poscontrol
from sitl_mock.autopilot_types import SharedStatus
from sitl_mock.fidelity import Fidelity
from sitl_mock.geometry import quat_from_euler
from sitl_mock.land_detector import LandStage
from sitl_mock.poscontrol import PosControlState, PosGains, PosTarget
from sitl_mock.setpoints import ValidAttitude
from sitl_mock.vehicle import VehicleCommand, VehicleState

CLIMB_DEMAND_M = 0.3  # a setpoint this far above, or climbing this fast (m/s), lifts a landed vehicle


def demands_climb(v: VehicleState, target: PosTarget) -> bool:
    """True when the target asks a vehicle on the ground to go up (PX4's takeoff trigger)."""
    z = target.position_ned_m[2]
    vz = target.velocity_ned_m_s[2]
    above = z is not None and z < v.position_ned_m[2] - CLIMB_DEMAND_M
    return above or (vz is not None and vz < -CLIMB_DEMAND_M)


class FlightControl:
    """The position controller's state and the outputs built on it; one per autopilot."""

    def __init__(self, shared: SharedStatus) -> None:
        self._s = shared
        self.pc = PosControlState()
        self.climb_rate_control = True  # the land detector's "vertical axis in climb-rate control"
        self.last_vsp_down: float | None = None  # the last descent setpoint, NED m/s (None: none tracked)

    def disarmed(self, yaw: float) -> VehicleCommand:
        """Disarmed: no thrust, the controller reset."""
        self.pc = PosControlState()
        self.climb_rate_control = True
        self.last_vsp_down = None
        return VehicleCommand(thrust=0.0, attitude_q=quat_from_euler(0.0, 0.0, yaw))

    def idle(self, yaw: float, hold_yaw: float | None) -> VehicleCommand:
        """Armed on the ground, not asked to climb: motors at idle (zero thrust); the controller restarts
        holding ``hold_yaw``."""
        self.climb_rate_control = True
        self.last_vsp_down = None
        self.pc = PosControlState((0.0, 0.0, 0.0), hold_yaw)
        return VehicleCommand(thrust=0.0, attitude_q=quat_from_euler(0.0, 0.0, yaw))

    def offboard(self, v: VehicleState, sp: ValidAttitude | PosTarget | None, dt_s: float) -> VehicleCommand:
        """Offboard: an attitude or body-rate setpoint as given, a position/velocity one through the controller."""
        if isinstance(sp, ValidAttitude):
            self.climb_rate_control = False
            self.last_vsp_down = None
            self.pc = PosControlState()
            if sp.attitude_q is not None:
                return VehicleCommand(thrust=sp.thrust, attitude_q=sp.attitude_q)
            if sp.rate_body_rad_s is None:
                # No attitude torque (PX4 with a NaN setpoint): the body rates stay where they are.
                return VehicleCommand(thrust=sp.thrust, rate_body_rad_s=v.rate_body_rad_s)
            return VehicleCommand(thrust=sp.thrust, rate_body_rad_s=sp.rate_body_rad_s)
        assert isinstance(sp, PosTarget)
        return self.run_pos(v, sp, dt_s, allow_idle=True)

    def run_pos(self, v: VehicleState, target: PosTarget, dt_s: float, allow_idle: bool) -> VehicleCommand:
        """One position-controller step towards ``target``; ``allow_idle``: cut the thrust on the ground."""
        fidelity = self._s.config.fidelity
        stage = self._s.detector.stage
        climb = demands_climb(v, target)
        idle_stages: tuple[LandStage, ...] = (LandStage.MAYBE_LANDED, LandStage.LANDED)
        if fidelity is Fidelity.PX4:
            # PX4 (mc_pos_control) cuts the thrust already at ground contact ("flying but ground contact").
            idle_stages = (LandStage.GROUND_CONTACT, *idle_stages)
        idle = allow_idle and not climb and stage in idle_stages
        freeze = allow_idle and not climb and stage is LandStage.GROUND_CONTACT
        out = poscontrol.update(self._gains(), self.pc, v, target, dt_s, idle=idle, freeze_xy=freeze)
        self.pc = out.state
        self.climb_rate_control = True
        self.last_vsp_down = out.velocity_sp_ned_m_s[2]
        if idle and fidelity is Fidelity.PX4 and target.velocity_ned_m_s[2] is not None:
            # PX4's land detector sees the flight task's descent setpoint, not the idle override after it.
            self.last_vsp_down = target.velocity_ned_m_s[2]
        return out.command

    def _gains(self) -> PosGains:
        g = self._s.params.get
        return PosGains(
            xy_p=g("MPC_XY_P"), z_p=g("MPC_Z_P"),
            xy_vel_p=g("MPC_XY_VEL_P_ACC"), xy_vel_i=g("MPC_XY_VEL_I_ACC"),
            z_vel_p=g("MPC_Z_VEL_P_ACC"), z_vel_i=g("MPC_Z_VEL_I_ACC"),
            xy_vel_max_m_s=g("MPC_XY_VEL_MAX"),
            z_vel_max_up_m_s=g("MPC_Z_VEL_MAX_UP"), z_vel_max_dn_m_s=g("MPC_Z_VEL_MAX_DN"),
            tilt_max_rad=math.radians(g("MPC_TILTMAX_AIR")),
            thr_min=g("MPC_THR_MIN"), thr_max=g("MPC_THR_MAX"), thr_hover=g("MPC_THR_HOVER"),
            gravity_m_s2=self._s.config.vehicle.gravity_m_s2,
        )
