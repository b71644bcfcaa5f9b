"""Attitude at a frame's timestamp, from a history of timestamped attitude samples (telemetry).

Quaternions are (w, x, y, z), rotating body FRD vectors into NED, as MAVLink's ATTITUDE_QUATERNION. Between
samples the attitude is slerped by time; after the newest sample (telemetry lags the frame) it is extrapolated
with the newest gyro rate for at most ``max_extrapolation_s``; outside the history, None (the caller treats
the frame as unusable rather than guessing).
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]

MAX_EXTRAPOLATION_S = 0.05  # how far past the newest sample the gyro may carry the attitude
HISTORY_S = 2.0  # samples older than this (relative to the newest) are dropped


def _mul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _normalize(q: Quat) -> Quat:
    n = math.sqrt(sum(c * c for c in q))
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def slerp(a: Quat, b: Quat, f: float) -> Quat:
    """Spherical interpolation from a (f = 0) to b (f = 1) along the shorter arc."""
    d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
    if d < 0.0:
        b, d = (-b[0], -b[1], -b[2], -b[3]), -d
    if d > 0.9995:
        return _normalize(tuple(x + f * (y - x) for x, y in zip(a, b, strict=True)))  # type: ignore[arg-type]
    th = math.acos(d)
    s = math.sin(th)
    wa, wb = math.sin((1.0 - f) * th) / s, math.sin(f * th) / s
    return (wa * a[0] + wb * b[0], wa * a[1] + wb * b[1], wa * a[2] + wb * b[2], wa * a[3] + wb * b[3])


def integrate(q: Quat, rate_body_rad_s: Vec3, dt_s: float) -> Quat:
    """q advanced by a constant body rate over dt_s (q ⊗ exp(ω dt / 2))."""
    wx, wy, wz = rate_body_rad_s
    ang = math.sqrt(wx * wx + wy * wy + wz * wz) * dt_s
    if ang < 1e-12:
        return q
    s = math.sin(ang / 2.0) * dt_s / ang
    return _normalize(_mul(q, (math.cos(ang / 2.0), wx * s, wy * s, wz * s)))


def matrix(q: Quat) -> NDArray[np.float64]:
    """Rotation matrix R(q) (body → NED)."""
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@dataclass
class AttitudeHistory:
    """Timestamped attitude samples (s, autopilot clock) plus the latest gyro rate (body FRD, rad/s)."""

    max_extrapolation_s: float = MAX_EXTRAPOLATION_S
    history_s: float = HISTORY_S

    def __post_init__(self) -> None:
        self._t: deque[float] = deque()
        self._q: deque[Quat] = deque()
        self._rate: Vec3 = (0.0, 0.0, 0.0)

    def add(self, time_s: float, attitude_q: Quat, rate_body_rad_s: Vec3 | None = None) -> None:
        """Append a sample; out-of-order or non-finite samples are ignored (telemetry can repeat)."""
        if not all(math.isfinite(c) for c in (time_s, *attitude_q)):
            return
        if self._t and time_s <= self._t[-1]:
            return
        self._t.append(time_s)
        self._q.append(_normalize(attitude_q))
        if rate_body_rad_s is not None and all(math.isfinite(c) for c in rate_body_rad_s):
            self._rate = rate_body_rad_s
        while self._t and self._t[-1] - self._t[0] > self.history_s:
            self._t.popleft()
            self._q.popleft()

    def set_rate(self, rate_body_rad_s: Vec3) -> None:
        """The latest gyro sample (used to extrapolate past the newest attitude)."""
        if all(math.isfinite(c) for c in rate_body_rad_s):
            self._rate = rate_body_rad_s

    def at(self, time_s: float) -> Quat | None:
        """The attitude at time_s, or None when the history does not cover it."""
        if not self._t:
            return None
        t = self._t
        if time_s >= t[-1]:
            dt = time_s - t[-1]
            return integrate(self._q[-1], self._rate, dt) if dt <= self.max_extrapolation_s else None
        if time_s < t[0]:
            return None
        i = bisect.bisect_right(t, time_s)  # t[i-1] <= time_s < t[i]
        t0, t1 = t[i - 1], t[i]
        return slerp(self._q[i - 1], self._q[i], (time_s - t0) / (t1 - t0))
