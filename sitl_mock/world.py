"""The world around the vehicle: the ground plane z = 0, the landing target, sphere obstacles and wind."""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl_mock.geometry import Vec3


@dataclass(frozen=True)
class Sphere:
    """A spherical obstacle; the paper requires it clear of the ground (centre height > radius)."""

    center_ned_m: Vec3
    radius_m: float


@dataclass(frozen=True)
class Wind:
    """Steady wind plus an optional sinusoidal gust along the steady direction (or north if calm)."""

    velocity_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
    gust_amplitude_m_s: float = 0.0
    gust_period_s: float = 4.0

    def at(self, time_s: float) -> Vec3:
        """Wind velocity (NED, m/s) at a simulation time."""
        if self.gust_amplitude_m_s == 0.0:
            return self.velocity_ned_m_s
        vx, vy, vz = self.velocity_ned_m_s
        ux, uy, uz = self.gust_direction()
        g = self.gust_amplitude_m_s * math.sin(2.0 * math.pi * time_s / self.gust_period_s)
        return (vx + g * ux, vy + g * uy, vz + g * uz)

    def gust_direction(self) -> Vec3:
        """Unit vector along which the gust blows: the steady wind's direction, north when calm."""
        vx, vy, vz = self.velocity_ned_m_s
        n = math.sqrt(vx * vx + vy * vy + vz * vz)
        return (vx / n, vy / n, vz / n) if n > 0.0 else (1.0, 0.0, 0.0)


def surface_distance_m(position_ned_m: Vec3, sphere: Sphere) -> float:
    """Distance from a point to the sphere's surface (negative inside)."""
    c = sphere.center_ned_m
    dx, dy, dz = c[0] - position_ned_m[0], c[1] - position_ned_m[1], c[2] - position_ned_m[2]
    return math.sqrt(dx * dx + dy * dy + dz * dz) - sphere.radius_m


def clearance_m(position_ned_m: Vec3, obstacles: tuple[Sphere, ...], vehicle_radius_m: float) -> float | None:
    """Smallest gap between the vehicle's sphere and any obstacle surface; None without obstacles.

    Negative means the vehicle overlaps an obstacle: a collision.
    """
    if not obstacles:
        return None
    return min(surface_distance_m(position_ned_m, s) for s in obstacles) - vehicle_radius_m
