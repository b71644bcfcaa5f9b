"""Offboard setpoints as they arrive (SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED) and their checks.

Pure. ``validate_attitude`` and ``validate_position`` honour the MAVLink type_mask and return either what the
autopilot may track (``ValidAttitude``, or a ``poscontrol.PosTarget`` in local NED) or ``Rejected`` with the
reason. Rejected: NaN/inf in any used field, a zero or non-unit quaternion (|‖q‖ − 1| > 0.1; a near-unit one
is normalized), thrust outside 0..1, nothing to track, force setpoints, frames other than LOCAL_NED and
BODY_NED. A rejected setpoint never reaches the physics and never refreshes the offboard timer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl_mock.geometry import Quat, Vec3, euler_from_quat, is_finite, quat_from_euler, rotate
from sitl_mock.poscontrol import OptVec3, PosTarget
from sitl_mock.vehicle import VehicleState

QUAT_NORM_TOLERANCE = 0.1


@dataclass(frozen=True)
class AttitudeTarget:
    """SET_ATTITUDE_TARGET: ``q`` w,x,y,z FRD→NED; ``body_rate_rad_s`` FRD; thrust 0..1; MAVLink type_mask."""

    type_mask: int
    q: Quat
    body_rate_rad_s: Vec3
    thrust: float


@dataclass(frozen=True)
class PositionTarget:
    """SET_POSITION_TARGET_LOCAL_NED: MAV_FRAME, MAVLink type_mask, NED (or body-NED) m, m/s, m/s², rad."""

    frame: int
    type_mask: int
    position_m: Vec3
    velocity_m_s: Vec3
    acceleration_m_s2: Vec3
    yaw_rad: float
    yaw_rate_rad_s: float


# type_mask bits (MAVLink ATTITUDE_TARGET_TYPEMASK and POSITION_TARGET_TYPEMASK).
ATT_IGNORE_ROLL_RATE = 1
ATT_IGNORE_PITCH_RATE = 2
ATT_IGNORE_YAW_RATE = 4
ATT_IGNORE_THRUST = 64
ATT_IGNORE_ATTITUDE = 128
POS_IGNORE_X, POS_IGNORE_Y, POS_IGNORE_Z = 1, 2, 4
POS_IGNORE_VX, POS_IGNORE_VY, POS_IGNORE_VZ = 8, 16, 32
POS_IGNORE_AX, POS_IGNORE_AY, POS_IGNORE_AZ = 64, 128, 256
POS_FORCE_SET = 512
POS_IGNORE_YAW = 1024
POS_IGNORE_YAW_RATE = 2048
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_NED = 8


@dataclass(frozen=True)
class ValidAttitude:
    """An accepted attitude setpoint: thrust 0..1 and exactly one of a unit quaternion or body rates (rad/s)."""

    thrust: float
    attitude_q: Quat | None
    rate_body_rad_s: Vec3 | None


@dataclass(frozen=True)
class Rejected:
    """Why a setpoint was refused (the autopilot counts it by this reason)."""

    reason: str


def validate_attitude(sp: AttitudeTarget, thrust_if_ignored: float) -> ValidAttitude | Rejected:
    """Check a SET_ATTITUDE_TARGET; with the thrust bit ignored, ``thrust_if_ignored`` is used."""
    m = sp.type_mask
    use_att = not m & ATT_IGNORE_ATTITUDE
    rate_bits = (ATT_IGNORE_ROLL_RATE, ATT_IGNORE_PITCH_RATE, ATT_IGNORE_YAW_RATE)
    use_rates = not use_att and not all(m & b for b in rate_bits)
    if not use_att and not use_rates:
        return Rejected("attitude target with nothing to track")
    thrust = thrust_if_ignored
    if not m & ATT_IGNORE_THRUST:
        thrust = sp.thrust
        if not math.isfinite(thrust) or not 0.0 <= thrust <= 1.0:
            return Rejected("thrust not finite or outside 0..1")
    if use_att:
        if not is_finite(sp.q):
            return Rejected("quaternion not finite")
        n = math.sqrt(sum(c * c for c in sp.q))
        if abs(n - 1.0) > QUAT_NORM_TOLERANCE:
            return Rejected("quaternion not of unit norm")
        return ValidAttitude(thrust, (sp.q[0] / n, sp.q[1] / n, sp.q[2] / n, sp.q[3] / n), None)
    r = sp.body_rate_rad_s
    rates = (0.0 if m & rate_bits[0] else r[0], 0.0 if m & rate_bits[1] else r[1], 0.0 if m & rate_bits[2] else r[2])
    if not is_finite(rates):
        return Rejected("body rate not finite")
    return ValidAttitude(thrust, None, rates)


def _pick(values: Vec3, mask: int, bits: tuple[int, int, int]) -> OptVec3:
    return (None if mask & bits[0] else values[0], None if mask & bits[1] else values[1],
            None if mask & bits[2] else values[2])


def validate_position(sp: PositionTarget, vehicle: VehicleState,
                      local_origin_ned_m: Vec3 = (0.0, 0.0, 0.0)) -> PosTarget | Rejected:
    """Check a SET_POSITION_TARGET_LOCAL_NED and express it in the true NED frame the vehicle flies in.

    LOCAL_NED positions are relative to ``local_origin_ned_m`` (the mock's home, where LOCAL_POSITION_NED
    reads zero, like PX4's EKF origin); velocities and accelerations need no shift. BODY_NED (what MAVSDK's
    velocity-body setpoints use): x forward, y right along the current heading, z down; positions relative
    to the vehicle, yaw relative to its heading.
    """
    m = sp.type_mask
    if sp.frame not in (MAV_FRAME_LOCAL_NED, MAV_FRAME_BODY_NED):
        return Rejected("unsupported frame")
    if m & POS_FORCE_SET:
        return Rejected("force setpoints unsupported")
    pos = _pick(sp.position_m, m, (POS_IGNORE_X, POS_IGNORE_Y, POS_IGNORE_Z))
    vel = _pick(sp.velocity_m_s, m, (POS_IGNORE_VX, POS_IGNORE_VY, POS_IGNORE_VZ))
    acc = _pick(sp.acceleration_m_s2, m, (POS_IGNORE_AX, POS_IGNORE_AY, POS_IGNORE_AZ))
    used = tuple(c for c in (*pos, *vel, *acc) if c is not None)
    yaw = None if m & POS_IGNORE_YAW else sp.yaw_rad
    yaw_rate = None if m & POS_IGNORE_YAW_RATE else sp.yaw_rate_rad_s
    if not used:
        return Rejected("position target with nothing to track")
    if not is_finite(used) or any(c is not None and not math.isfinite(c) for c in (yaw, yaw_rate)):
        return Rejected("position target not finite")
    if sp.frame == MAV_FRAME_BODY_NED:
        _, _, yaw_now = euler_from_quat(vehicle.attitude_q)
        heading = quat_from_euler(0.0, 0.0, yaw_now)

        def turn(v: OptVec3) -> OptVec3:
            if v[0] is None or v[1] is None:
                return v
            r = rotate(heading, (v[0], v[1], 0.0))
            return (r[0], r[1], v[2])

        p = vehicle.position_ned_m
        rp = turn(pos)
        pos = tuple(None if c is None else c + p[i] for i, c in enumerate(rp))  # type: ignore[assignment]
        vel, acc = turn(vel), turn(acc)
        if yaw is not None:
            yaw = yaw_now + yaw
    else:
        o = local_origin_ned_m
        pos = tuple(None if c is None else c + o[i] for i, c in enumerate(pos))  # type: ignore[assignment]
    return PosTarget(position_ned_m=pos, velocity_ned_m_s=vel,
                     acceleration_ned_m_s2=(acc[0] or 0.0, acc[1] or 0.0, acc[2] or 0.0),
                     yaw_rad=yaw, yaw_rate_rad_s=yaw_rate)
