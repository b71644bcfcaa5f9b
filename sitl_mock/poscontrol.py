"""The mock autopilot's position and velocity controller (PX4's mc_pos_control cascade, simplified).

Cascade, per axis group: position error × MPC_*_P → velocity setpoint (plus feed-forward, clamped to the
speed limits) → velocity error × MPC_*_VEL_P_ACC + integral × MPC_*_VEL_I_ACC → acceleration setpoint (plus
feed-forward) → thrust vector. With thrust along −z_body, ``-T z_b / m + g e3 = a``, so the body z axis must
point along ``g e3 − a`` and the normalized thrust is ``|g e3 − a| / g · MPC_THR_HOVER``. The tilt is
limited to MPC_TILTMAX_AIR (keeping the vertical component), the thrust to [MPC_THR_MIN, MPC_THR_MAX].
The result is an attitude quaternion (body z from the thrust direction, yaw from the setpoint) and a
thrust, i.e. a ``VehicleCommand`` for ``sitl_mock.vehicle.step``.

Pure: ``update`` takes the previous ``PosControlState`` (the integrator) and returns the next one. NED, SI.
The controller knows only MPC_THR_HOVER, not the vehicle's true hover thrust: the integrator absorbs the
difference, as on a real vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl_mock.geometry import Vec3, euler_from_quat, quat_from_euler, quat_normalize
from sitl_mock.vehicle import VehicleCommand, VehicleState

OptVec3 = tuple[float | None, float | None, float | None]
NONE3: OptVec3 = (None, None, None)
_INTEGRATOR_LIMIT_M_S2 = 5.0  # anti-windup: the integrators never add more than this acceleration


@dataclass(frozen=True)
class PosGains:
    """Gains and limits, named after the PX4 parameters they come from (SI units, tilt in rad)."""

    xy_p: float
    z_p: float
    xy_vel_p: float
    xy_vel_i: float
    z_vel_p: float
    z_vel_i: float
    xy_vel_max_m_s: float
    z_vel_max_up_m_s: float
    z_vel_max_dn_m_s: float
    tilt_max_rad: float
    thr_min: float
    thr_max: float
    thr_hover: float
    gravity_m_s2: float


@dataclass(frozen=True)
class PosTarget:
    """What to track, per axis (None = not controlled on that axis).

    An axis with a position tracks it (velocity feed-forward added when given); an axis with only a velocity
    tracks that velocity; an axis with neither holds zero velocity. ``max_speed_xy_m_s`` optionally lowers
    the horizontal speed limit (auto modes' cruise speed); ``yaw_rad`` None keeps the current heading
    unless ``yaw_rate_rad_s`` turns it.
    """

    position_ned_m: OptVec3 = NONE3
    velocity_ned_m_s: OptVec3 = NONE3
    acceleration_ned_m_s2: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None
    max_speed_xy_m_s: float | None = None
    max_speed_up_m_s: float | None = None
    max_speed_down_m_s: float | None = None


@dataclass(frozen=True)
class PosControlState:
    """The controller's memory: the velocity integrator (m/s² of acceleration) and the held heading."""

    integral_ned_m_s2: Vec3 = (0.0, 0.0, 0.0)
    yaw_hold_rad: float | None = None


@dataclass(frozen=True)
class PosControlOutput:
    """One step's command, the velocity setpoint it tracked (NED m/s) and the next state."""

    command: VehicleCommand
    velocity_sp_ned_m_s: Vec3
    state: PosControlState


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def attitude_from_thrust_dir(zb: Vec3, yaw_rad: float) -> tuple[float, float, float, float]:
    """Quaternion whose body z axis is ``zb`` (unit, NED) and whose ZYX yaw is exactly ``yaw_rad``.

    As PX4 builds it: body x is perpendicular to both ``zb`` and the horizontal direction 90° right of the
    heading, so its horizontal projection points along the heading; body y completes the right-handed frame.
    """
    yc = (-math.sin(yaw_rad), math.cos(yaw_rad), 0.0)
    # x = yc × zb
    x = (yc[1] * zb[2] - yc[2] * zb[1], yc[2] * zb[0] - yc[0] * zb[2], yc[0] * zb[1] - yc[1] * zb[0])
    n = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
    if n < 1e-9:  # thrust horizontal along the heading's right: any x in the plane will do
        x = (math.cos(yaw_rad), math.sin(yaw_rad), 0.0)
        n = 1.0
    x = (x[0] / n, x[1] / n, x[2] / n)
    # y = zb × x
    y = (zb[1] * x[2] - zb[2] * x[1], zb[2] * x[0] - zb[0] * x[2], zb[0] * x[1] - zb[1] * x[0])
    return _quat_from_columns(x, y, zb)


def _quat_from_columns(x: Vec3, y: Vec3, z: Vec3) -> tuple[float, float, float, float]:
    """Unit quaternion of the rotation matrix with columns x, y, z (body axes in NED)."""
    m00, m10, m20 = x
    m01, m11, m21 = y
    m02, m12, m22 = z
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    return quat_normalize(q)


def update(
    gains: PosGains,
    state: PosControlState,
    vehicle: VehicleState,
    target: PosTarget,
    dt_s: float,
    idle: bool = False,
    freeze_xy: bool = False,
) -> PosControlOutput:
    """One controller step.

    ``idle``: the land detector says maybe-landed or landed: command zero thrust, level, and reset the
    integrators (PX4 does the same so the detector can finish). ``freeze_xy``: ground contact: no
    horizontal correction (PX4 resets its horizontal integrators then, to avoid tipping over).
    """
    _, _, yaw_now = euler_from_quat(vehicle.attitude_q)
    yaw_hold = state.yaw_hold_rad if state.yaw_hold_rad is not None else yaw_now
    if target.yaw_rad is not None:
        yaw_sp = target.yaw_rad
    elif target.yaw_rate_rad_s is not None:
        yaw_sp = yaw_hold + target.yaw_rate_rad_s * dt_s
    else:
        yaw_sp = yaw_hold
    yaw_sp = math.atan2(math.sin(yaw_sp), math.cos(yaw_sp))

    if idle:
        return PosControlOutput(
            VehicleCommand(thrust=0.0, attitude_q=quat_from_euler(0.0, 0.0, yaw_sp)),
            (0.0, 0.0, 0.0),
            PosControlState((0.0, 0.0, 0.0), yaw_sp),
        )

    p = vehicle.position_ned_m
    v = vehicle.velocity_ned_m_s
    kp = (gains.xy_p, gains.xy_p, gains.z_p)
    vsp: list[float] = [0.0, 0.0, 0.0]
    for i in range(3):
        pos = target.position_ned_m[i]
        ff = target.velocity_ned_m_s[i]
        vsp[i] = (ff or 0.0) + (kp[i] * (pos - p[i]) if pos is not None else 0.0)
    # Speed limits: horizontal norm, vertical up/down.
    vxy_max = gains.xy_vel_max_m_s
    if target.max_speed_xy_m_s is not None:
        vxy_max = min(vxy_max, target.max_speed_xy_m_s)
    n_xy = math.hypot(vsp[0], vsp[1])
    if n_xy > vxy_max > 0.0:
        vsp[0] *= vxy_max / n_xy
        vsp[1] *= vxy_max / n_xy
    up = gains.z_vel_max_up_m_s if target.max_speed_up_m_s is None else target.max_speed_up_m_s
    down = gains.z_vel_max_dn_m_s if target.max_speed_down_m_s is None else target.max_speed_down_m_s
    # The climb limit wins over the descent limit: a negative climb limit (PX4's takeoff ramp) demands a
    # descent, i.e. less than hover thrust.
    vsp[2] = max(min(vsp[2], down), -up)
    if freeze_xy:
        vsp[0], vsp[1] = v[0], v[1]

    kv = (gains.xy_vel_p, gains.xy_vel_p, gains.z_vel_p)
    ki = (gains.xy_vel_i, gains.xy_vel_i, gains.z_vel_i)
    integ = list(state.integral_ned_m_s2)
    if freeze_xy:
        integ[0] = integ[1] = 0.0
    acc = [0.0, 0.0, 0.0]
    for i in range(3):
        err = vsp[i] - v[i]
        acc[i] = kv[i] * err + integ[i] + target.acceleration_ned_m_s2[i]
        integ[i] = _clamp(integ[i] + ki[i] * err * dt_s, -_INTEGRATOR_LIMIT_M_S2, _INTEGRATOR_LIMIT_M_S2)
    if freeze_xy:
        acc[0] = acc[1] = 0.0
        integ[0] = integ[1] = 0.0

    g = gains.gravity_m_s2
    # Specific thrust vector (points along +body-z times −1 … here along g e3 − a, i.e. body z direction).
    fx, fy, fz = -acc[0], -acc[1], g - acc[2]
    fz = max(fz, 0.1 * g)  # never ask for downward thrust: keep some lift and a defined attitude
    # Tilt limit: keep the vertical component, shorten the horizontal one.
    f_xy = math.hypot(fx, fy)
    max_xy = fz * math.tan(gains.tilt_max_rad)
    if f_xy > max_xy:
        fx *= max_xy / f_xy
        fy *= max_xy / f_xy
    f_norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    zb = (fx / f_norm, fy / f_norm, fz / f_norm)
    thrust = _clamp(f_norm / g * gains.thr_hover, gains.thr_min, gains.thr_max)
    q = attitude_from_thrust_dir(zb, yaw_sp)
    return PosControlOutput(
        VehicleCommand(thrust=thrust, attitude_q=q),
        (vsp[0], vsp[1], vsp[2]),
        PosControlState((integ[0], integ[1], integ[2]), yaw_sp),
    )
