"""Small-vector and quaternion helpers on plain float tuples.

Vectors are ``(x, y, z)`` tuples and quaternions ``(w, x, y, z)`` tuples (MAVLink order, Hamilton product,
rotating body FRD vectors into NED). Plain floats instead of numpy arrays: at this size numpy's per-call
overhead is ten times the arithmetic, and the lockstep simulator calls these a million times a sweep.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

IDENTITY_Q: Quat = (1.0, 0.0, 0.0, 0.0)


def norm(v: Vec3) -> float:
    """Euclidean length."""
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def quat_mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product a ⊗ b."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_normalize(q: Quat) -> Quat:
    """Unit quaternion with non-negative w (the same rotation)."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0.0:
        n = -n
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def rotate(q: Quat, v: Vec3) -> Vec3:
    """Rotate body vector v into the world frame: R(q) v."""
    w, x, y, z = q
    # v' = v + 2w (u × v) + 2 u × (u × v), u = (x, y, z)
    cx = y * v[2] - z * v[1]
    cy = z * v[0] - x * v[2]
    cz = x * v[1] - y * v[0]
    return (
        v[0] + 2.0 * (w * cx + y * cz - z * cy),
        v[1] + 2.0 * (w * cy + z * cx - x * cz),
        v[2] + 2.0 * (w * cz + x * cy - y * cx),
    )


def rotate_inverse(q: Quat, v: Vec3) -> Vec3:
    """Rotate world vector v into the body frame: R(q)ᵀ v."""
    return rotate((q[0], -q[1], -q[2], -q[3]), v)


def body_z_ned(q: Quat) -> Vec3:
    """The body z axis (FRD: down through the belly) expressed in NED: R(q) e3."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quat:
    """Quaternion of the ZYX (yaw, then pitch, then roll) Euler angles PX4 and MAVLink use."""
    cr, sr = math.cos(roll_rad / 2.0), math.sin(roll_rad / 2.0)
    cp, sp = math.cos(pitch_rad / 2.0), math.sin(pitch_rad / 2.0)
    cy, sy = math.cos(yaw_rad / 2.0), math.sin(yaw_rad / 2.0)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_from_quat(q: Quat) -> Vec3:
    """(roll, pitch, yaw) in radians, ZYX convention; pitch is clamped to ±90° at the singularity."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(s)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (roll, pitch, yaw)


def quat_integrate(q: Quat, rate_body_rad_s: Vec3, dt_s: float) -> Quat:
    """Advance q by a constant body rate over dt (exact for a constant rate)."""
    wx, wy, wz = rate_body_rad_s
    angle = math.sqrt(wx * wx + wy * wy + wz * wz) * dt_s
    if angle < 1e-12:
        return q
    s = math.sin(angle / 2.0) * dt_s / angle
    dq = (math.cos(angle / 2.0), wx * s, wy * s, wz * s)
    return quat_normalize(quat_mul(q, dq))


def is_finite(values: tuple[float, ...]) -> bool:
    """True when every element is a finite float."""
    # A sum of finite floats is finite unless it overflows; NaN or ±inf anywhere makes it non-finite. The
    # sum is one C call; only a non-finite sum needs the element-wise look (called every physics step).
    return math.isfinite(sum(values)) or all(math.isfinite(v) for v in values)
