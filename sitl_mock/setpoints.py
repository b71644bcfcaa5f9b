"""Offboard setpoints as they arrive (SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED) and their checks.

Pure. ``validate_attitude`` and ``validate_position`` honour the MAVLink type_mask and return either what the
autopilot may track (``ValidAttitude``, or a ``poscontrol.PosTarget`` in local NED) or ``Rejected`` with the
reason.

SET_ATTITUDE_TARGET follows PX4's mavlink_receiver, which checks nothing but the type_mask: a setpoint is
used (and refreshes the offboard timer) when it carries an attitude or roll and pitch rates. What PX4 then
does with bad numbers is imitated and the setpoint is flagged (``ValidAttitude.anomalies``) so the autopilot
counts and reports it: thrust above 1 or below 0 saturates at full or zero thrust (PX4's allocator clamps);
a non-finite, or zero, quaternion and non-finite body rates give no attitude torque (PX4's attitude and rate
controllers produce NaN and the allocator drops it) — the rates are held where they are — while the thrust
still applies; a non-unit quaternion is normalized; a non-finite thrust keeps the last thrust (the one case
where the mock is safer than PX4, whose motors would get NaN). Only "nothing to track" is rejected.

SET_POSITION_TARGET_LOCAL_NED is rejected for NaN/inf in any used field, nothing to track, force setpoints,
and frames other than LOCAL_NED and BODY_NED. A rejected setpoint never reaches the physics and never
refreshes the offboard timer.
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
    """An accepted attitude setpoint: thrust 0..1 and at most one of a unit quaternion or body rates (rad/s).

    Neither (``attitude_q`` and ``rate_body_rad_s`` None): no attitude torque, the body rates are held.
    ``anomalies``: what was wrong with the setpoint as sent and how it was applied (empty when nothing).
    ``uses_attitude``: the setpoint controls attitude (PX4's offboard_control_mode.attitude), not rates.
    """

    thrust: float
    attitude_q: Quat | None
    rate_body_rad_s: Vec3 | None
    anomalies: tuple[str, ...] = ()
    uses_attitude: bool = True


@dataclass(frozen=True)
class Rejected:
    """Why a setpoint was refused (the autopilot counts it by this reason)."""

    reason: str


def validate_attitude(sp: AttitudeTarget, thrust_if_ignored: float) -> ValidAttitude | Rejected:
    """Check a SET_ATTITUDE_TARGET as PX4 takes it; with the thrust bit ignored, ``thrust_if_ignored`` is used."""
    m = sp.type_mask
    use_att = not m & ATT_IGNORE_ATTITUDE
    # PX4: body rates count only when roll and pitch rates are both given (yaw may be ignored).
    use_rates = not use_att and not (m & ATT_IGNORE_ROLL_RATE) and not (m & ATT_IGNORE_PITCH_RATE)
    if not use_att and not use_rates:
        return Rejected("attitude target with nothing to track")
    anomalies: list[str] = []
    thrust = thrust_if_ignored
    if not m & ATT_IGNORE_THRUST:
        if not math.isfinite(sp.thrust):
            anomalies.append("thrust not finite: last thrust kept")
        elif sp.thrust > 1.0:
            anomalies.append("thrust above 1: full thrust")
            thrust = 1.0
        elif sp.thrust < 0.0:
            anomalies.append("thrust below 0: zero thrust")
            thrust = 0.0
        else:
            thrust = sp.thrust
    if use_att:
        n = math.sqrt(sum(c * c for c in sp.q)) if is_finite(sp.q) else math.nan
        if not math.isfinite(n) or n < 1e-6:
            anomalies.append("quaternion not finite or zero: no attitude torque")
            return ValidAttitude(thrust, None, None, tuple(anomalies), True)
        if abs(n - 1.0) > QUAT_NORM_TOLERANCE:
            anomalies.append("quaternion not of unit norm: normalized")
        return ValidAttitude(thrust, (sp.q[0] / n, sp.q[1] / n, sp.q[2] / n, sp.q[3] / n), None, tuple(anomalies))
    r = sp.body_rate_rad_s
    rates = (r[0], r[1], 0.0 if m & ATT_IGNORE_YAW_RATE else r[2])
    if not is_finite(rates):
        anomalies.append("body rate not finite: no attitude torque")
        return ValidAttitude(thrust, None, None, tuple(anomalies), False)
    return ValidAttitude(thrust, None, rates, tuple(anomalies), False)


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
