"""From a desired acceleration to the attitude and normalized thrust PX4 offboard mode takes.

The paper's force u = m (a − g e3) is, per unit mass, the specific force f = a − g e3 the rotors must
produce (NED; hovering, f = (0, 0, −g): up). The body z axis (FRD, down through the belly) is −f/|f| and
the thrust magnitude |f|. PX4 normalizes thrust by its hover thrust: thrust = |f| · hover_thrust / g.

Limits, applied in this order so that vertical authority comes first:
1. f_z is clamped so that the vertical thrust lies within [min_thrust, max_thrust];
2. the horizontal part is scaled down to the tilt limit, |f_xy| ≤ |f_z| tan(max_tilt);
3. and again so that |f| ≤ the max thrust.
The attitude is the one with that body z axis and the requested yaw (PX4's bodyz-to-attitude
construction), given as a quaternion (w, x, y, z, FRD→NED) and as ZYX Euler angles in degrees (roll
positive right side down, pitch positive nose up, yaw from north towards east).
Any non-finite input raises SetpointError; a finite input always yields a finite, limited setpoint.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from offboard.vec import Vec3, cross, finite, unit


class SetpointError(ValueError):
    """A setpoint could not be formed from the inputs (NaN or inf among them)."""


@dataclass(frozen=True)
class ThrustLimits:
    """Thrust and tilt limits. Thrusts are normalized 0..1 like PX4's; hover_thrust like MPC_THR_HOVER."""

    hover_thrust: float = 0.5
    min_thrust: float = 0.08
    max_thrust: float = 0.95
    max_tilt_deg: float = 35.0
    gravity_m_s2: float = 9.80665

    def validate(self) -> None:
        """Raise ValueError when the limits contradict each other."""
        if not 0.0 < self.hover_thrust < 1.0:
            raise ValueError(f"hover_thrust must be in (0, 1), got {self.hover_thrust}")
        # min_thrust > 0 keeps a thrust direction (and so an attitude) defined for every command.
        if not 0.0 < self.min_thrust < self.hover_thrust < self.max_thrust <= 1.0:
            raise ValueError(f"need 0 < min_thrust < hover_thrust < max_thrust <= 1, got {self.min_thrust}, "
                             f"{self.hover_thrust}, {self.max_thrust}")
        if not 0.0 < self.max_tilt_deg < 90.0:
            raise ValueError(f"max_tilt_deg must be in (0, 90), got {self.max_tilt_deg}")
        if not self.gravity_m_s2 > 0.0:
            raise ValueError("gravity_m_s2 must be > 0")


@dataclass(frozen=True, slots=True)
class AttitudeSetpoint:
    """An attitude/thrust setpoint as SET_ATTITUDE_TARGET (and MAVSDK's Attitude) carry it."""

    q_wxyz: tuple[float, float, float, float]
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    thrust: float  # normalized, 0..1
    saturated: bool  # a limit changed the requested force


def specific_force(accel_ned_m_s2: Vec3, limits: ThrustLimits) -> tuple[Vec3, bool]:
    """The limited specific force f (NED, m/s²) for a desired acceleration, and whether a limit acted."""
    g = limits.gravity_m_s2
    f_per_thrust = g / limits.hover_thrust  # m/s² of specific force per unit normalized thrust
    f_min, f_max = limits.min_thrust * f_per_thrust, limits.max_thrust * f_per_thrust
    fx, fy, fz = accel_ned_m_s2[0], accel_ned_m_s2[1], accel_ned_m_s2[2] - g
    saturated = False
    # 1. vertical first: upward specific force within the thrust range.
    up = -fz
    if up < f_min or up > f_max:
        up = min(f_max, max(f_min, up))
        saturated = True
    # 2. tilt, 3. total thrust: scale the horizontal part.
    horiz = math.hypot(fx, fy)
    horiz_max = min(up * math.tan(math.radians(limits.max_tilt_deg)), math.sqrt(max(0.0, f_max**2 - up**2)))
    if horiz > horiz_max:
        s = horiz_max / horiz
        fx, fy = fx * s, fy * s
        saturated = True
    return (fx, fy, -up), saturated


def attitude_from_body_z(body_z_ned: Vec3, yaw_rad: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) whose body z axis is ``body_z_ned`` (unit) and whose heading is yaw."""
    z = body_z_ned
    y_c = (-math.sin(yaw_rad), math.cos(yaw_rad), 0.0)
    x = cross(y_c, z)
    if math.hypot(*x) < 1e-9:
        # Body z horizontal and along the yaw's y axis: fall back to a heading-free x axis.
        x = (0.0, 0.0, 1.0) if abs(z[2]) < 0.9 else (1.0, 0.0, 0.0)
        x = cross(cross(z, x), z)
    x = unit(x)
    y = cross(z, x)
    # Rotation matrix columns x, y, z → quaternion (Shepperd's method).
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
    if q[0] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    return q


def euler_deg(q: tuple[float, float, float, float]) -> Vec3:
    """ZYX Euler angles (roll, pitch, yaw) in degrees of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (math.degrees(roll), math.degrees(pitch), math.degrees(yaw))


def acceleration_to_setpoint(accel_ned_m_s2: Vec3, yaw_deg: float, limits: ThrustLimits) -> AttitudeSetpoint:
    """The attitude/thrust setpoint that produces (as nearly as the limits allow) a desired acceleration.

    ``accel_ned_m_s2`` excludes gravity (the law's a); ``yaw_deg`` is the heading to hold.

    This runs every control tick of every flight, so it is ``acceleration_to_setpoint_reference`` (the
    helpers: specific_force, attitude_from_body_z, euler_deg) written out: the limits' constants computed
    once per ``ThrustLimits``, the heading's trigonometry once per heading, builtin min/max spelled as
    comparisons that pick the same operand, and the arithmetic after the vertical clamp in
    ``attitude_kernel`` (which a simulator may compile: ``compile_kernel``) — the same floating-point
    operations in the same order (tests/unit/test_setpoint.py and tests/scale/test_speed.py check the two
    bit for bit).
    """
    a0, a1, a2 = accel_ned_m_s2
    if not _isfinite(a0 + a1 + a2 + yaw_deg):
        # The sum is not finite for any NaN or ±inf, and (rarely) for finite values that overflow it.
        return acceleration_to_setpoint_reference(accel_ned_m_s2, yaw_deg, limits)
    last_limits, k = _last_constants
    if last_limits is not limits:
        k = _constants(limits)
    g, f_min, f_max, f_max2, tan_tilt, hover_thrust = k
    # specific_force, 1.: min(b, max(a, x)) written out: max(a, x) is x if x > a else a, min(b, y) is y if
    # y < b else b (the operand builtin min/max return, ties included).
    up = -(a2 - g)
    clamped = False
    if up < f_min or up > f_max:
        up = up if up > f_min else f_min
        up = up if up < f_max else f_max
        clamped = True
    # The heading's y axis, kept for the same float object (exactly the same value, signed zero included):
    # a pipeline passes its one heading every tick.
    global _last_yaw
    last = _last_yaw
    if last[0] is yaw_deg:
        _, yaw_rad, c0, c1 = last
    else:
        yaw_rad = _radians(yaw_deg)
        c0, c1 = -_sin(yaw_rad), _cos(yaw_rad)  # y_c = (c0, c1, 0)
        _last_yaw = (yaw_deg, yaw_rad, c0, c1)
    # up**2 (pow) and hypot here, in CPython's own functions: numba's x**2 is x*x and its hypot is the C
    # library's, either of which could round otherwise.
    ok, qw, qx, qy, qz, roll, pitch, yaw, thrust, scaled = _attitude(
        a0, a1, up, _hypot(a0, a1), f_max2 - up**2, c0, c1, tan_tilt, hover_thrust, g)
    if not ok:
        # Body z (nearly) along the heading's y axis: the reference's fallback x axis decides.
        return acceleration_to_setpoint_reference(accel_ned_m_s2, yaw_deg, limits)
    # AttitudeSetpoint(...) without the frozen dataclass's __init__ (its per-field object.__setattr__ is a
    # tenth of the conversion): the same object, field for field.
    sp = _new(AttitudeSetpoint)
    s0, s1, s2, s3, s4, s5 = _SET
    s0(sp, (qw, qx, qy, qz))
    s1(sp, roll)
    s2(sp, pitch)
    s3(sp, yaw)
    s4(sp, thrust)
    s5(sp, clamped or scaled)
    return sp


def attitude_kernel(fx: float, fy: float, up: float, horiz: float, room2: float, c0: float, c1: float,
                    tan_tilt: float, hover_thrust: float, g: float
                    ) -> tuple[bool, float, float, float, float, float, float, float, float, bool]:
    """``acceleration_to_setpoint``'s arithmetic after the vertical clamp, on floats only (in the subset of
    Python numba compiles; ``compile_kernel``).

    In: the horizontal specific force (fx, fy, m/s²), the clamped upward one ``up``, |(fx, fy)| as
    ``math.hypot`` gives it, f_max² − up² (``room2``), the heading's y axis (c0, c1, 0), tan(max tilt), the hover
    thrust and g. Out: (ok, q w, x, y, z, roll, pitch, yaw in degrees, normalized thrust, whether the tilt or
    total-thrust limit scaled the horizontal part); ok False when the body z axis is within 2e-9 (sine) of the
    heading's y axis, where the reference's hypot test (1e-9) decides the axis: the caller then asks it.
    """
    # specific_force, 2. and 3.
    room = math.sqrt(room2 if room2 > 0.0 else 0.0)
    horiz_max = up * tan_tilt
    horiz_max = room if room < horiz_max else horiz_max
    scaled = False
    if horiz > horiz_max:
        sc = horiz_max / horiz
        fx, fy = fx * sc, fy * sc
        scaled = True
    fz = -up
    mag = math.sqrt(fx * fx + fy * fy + fz * fz)
    z0, z1, z2 = -fx / mag, -fy / mag, -fz / mag
    # attitude_from_body_z: x = y_c × z, unit; y = z × x; the rotation matrix's columns → quaternion
    # (Shepperd's method), w ≥ 0.
    x0, x1, x2 = c1 * z2 - 0.0 * z1, 0.0 * z0 - c0 * z2, c0 * z1 - c1 * z0
    xn = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if xn < 2e-9:  # hypot(x) < 1e-9 implies this: the reference decides near the threshold
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, scaled
    m00, m10, m20 = x0 / xn, x1 / xn, x2 / xn
    m01, m11, m21 = z1 * m20 - z2 * m10, z2 * m00 - z0 * m20, z0 * m10 - z1 * m00
    m02, m12, m22 = z0, z1, z2
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        qw, qx, qy, qz = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        qw, qx, qy, qz = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        qw, qx, qy, qz = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        qw, qx, qy, qz = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    if qw < 0.0:
        qw, qx, qy, qz = -qw, -qx, -qy, -qz
    # euler_deg; max(-1, min(1, x)) written out as in acceleration_to_setpoint
    sin_pitch = 2.0 * (qw * qy - qz * qx)
    sin_pitch = sin_pitch if sin_pitch < 1.0 else 1.0
    sin_pitch = sin_pitch if sin_pitch > -1.0 else -1.0
    roll = math.degrees(math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy)))
    pitch = math.degrees(math.asin(sin_pitch))
    yaw = math.degrees(math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz)))
    return True, qw, qx, qy, qz, roll, pitch, yaw, mag * hover_thrust / g, scaled


# The kernel ``acceleration_to_setpoint`` calls: the Python function, or what ``compile_kernel`` made of it.
_attitude: Callable[..., tuple[bool, float, float, float, float, float, float, float, float, bool]] = \
    attitude_kernel
# A tilted, saturating example (the import-time check of a compiled kernel against this function).
_KERNEL_EXAMPLE = (3.0, -14.0, 15.0, 14.317821063276353, 100.0, -0.5, 0.8660254037844386, 0.7, 0.5, 9.80665)


def compile_kernel(compiler: Callable[..., tuple[Callable[..., Any], bool]]) -> bool:
    """Use ``compiler(attitude_kernel, *example, direct=True)``'s function as the kernel; True if compiled.

    A simulator's composition root passes sitl_mock.jit.jit (offboard does not import sitl_mock; the live
    client never compiles it): numba's sqrt, sin, atan2, asin and multiplications are the C library's and
    IEEE's, as CPython's math module's are, so the setpoints are the same (checked on an example by the
    compiler, and against the reference by tests/scale/test_speed.py); hypot and x**2, whose numba versions
    could round differently, stay in ``acceleration_to_setpoint``.
    """
    global _attitude
    fn, compiled = compiler(attitude_kernel, *_KERNEL_EXAMPLE, direct=True)
    _attitude = fn
    return compiled


_isfinite, _hypot, _sin, _cos, _radians = math.isfinite, math.hypot, math.sin, math.cos, math.radians
_new = object.__new__
_SET = tuple(AttitudeSetpoint.__dict__[f].__set__
             for f in ("q_wxyz", "roll_deg", "pitch_deg", "yaw_deg", "thrust", "saturated"))


_last_yaw: tuple[float, float, float, float] = (math.nan, math.nan, math.nan, math.nan)


_last_constants: tuple[ThrustLimits | None, tuple[float, float, float, float, float, float]] = (None, (0.0,) * 6)


def _constants(limits: ThrustLimits) -> tuple[float, float, float, float, float, float]:
    """(g, f_min, f_max, f_max², tan(max tilt), hover_thrust) of a ThrustLimits, as specific_force computes
    them; kept for the last limits object (a pipeline passes the same one every tick)."""
    global _last_constants
    g = limits.gravity_m_s2
    f_per_thrust = g / limits.hover_thrust
    f_min, f_max = limits.min_thrust * f_per_thrust, limits.max_thrust * f_per_thrust
    k = (g, f_min, f_max, f_max**2, math.tan(math.radians(limits.max_tilt_deg)), limits.hover_thrust)
    _last_constants = (limits, k)
    return k


def acceleration_to_setpoint_reference(accel_ned_m_s2: Vec3, yaw_deg: float, limits: ThrustLimits
                                       ) -> AttitudeSetpoint:
    """``acceleration_to_setpoint`` with the helpers: the readable definition, and the one that raises."""
    if not (finite(accel_ned_m_s2) and math.isfinite(yaw_deg)):
        raise SetpointError(f"non-finite setpoint input: accel={accel_ned_m_s2}, yaw_deg={yaw_deg}")
    f, saturated = specific_force(accel_ned_m_s2, limits)
    mag = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    body_z = (-f[0] / mag, -f[1] / mag, -f[2] / mag)
    q = attitude_from_body_z(body_z, math.radians(yaw_deg))
    roll, pitch, yaw = euler_deg(q)
    thrust = mag * limits.hover_thrust / limits.gravity_m_s2
    return AttitudeSetpoint(q, roll, pitch, yaw, thrust, saturated)
