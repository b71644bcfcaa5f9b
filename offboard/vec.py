"""3-vector helpers on float tuples (NED or any frame; the caller names it). See the note in sitl_mock's
geometry for why plain floats: the control law runs a million times in a sweep."""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
ZERO: Vec3 = (0.0, 0.0, 0.0)


def add(a: Vec3, b: Vec3) -> Vec3:
    """a + b."""
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def scale(s: float, a: Vec3) -> Vec3:
    """s · a."""
    return (s * a[0], s * a[1], s * a[2])


def dot(a: Vec3, b: Vec3) -> float:
    """a · b."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a: Vec3, b: Vec3) -> Vec3:
    """a × b."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def length(a: Vec3) -> float:
    """|a|."""
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def unit(a: Vec3) -> Vec3:
    """a / |a|; raises ValueError for the zero vector."""
    n = length(a)
    if not n > 0.0:
        raise ValueError("cannot normalize a zero or non-finite vector")
    return (a[0] / n, a[1] / n, a[2] / n)


def finite(a: tuple[float, ...]) -> bool:
    """Every component finite."""
    # A sum of finite floats is finite unless it overflows, and NaN or ±inf anywhere makes it non-finite: one
    # C call for the common case (the law and the setpoint test every vector every tick), the element-wise
    # look only when the sum is not finite.
    return math.isfinite(sum(a)) or all(math.isfinite(x) for x in a)
