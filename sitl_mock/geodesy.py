"""Local NED ↔ WGS-84 latitude/longitude around the mock's origin (flat-earth, like PX4's map projection).

The local frame's origin (NED 0, 0, 0: the ground point under the scenario's origin) sits at the configured
latitude, longitude and altitude (AMSL, m). An azimuthal-equidistant projection on a sphere of PX4's radius
is used; over the few hundred metres a landing covers its error is far below a millimetre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl_mock.geometry import Vec3

EARTH_RADIUS_M = 6371000.0  # PX4's CONSTANTS_RADIUS_OF_EARTH


@dataclass(frozen=True)
class GeoOrigin:
    """Where local NED (0, 0, 0) is on the Earth: degrees and metres above mean sea level."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float

    def to_global(self, ned_m: Vec3) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) of a local NED point."""
        lat0 = math.radians(self.lat_deg)
        lon0 = math.radians(self.lon_deg)
        x = ned_m[0] / EARTH_RADIUS_M
        y = ned_m[1] / EARTH_RADIUS_M
        c = math.hypot(x, y)
        if c < 1e-15:
            return self.lat_deg, self.lon_deg, self.alt_amsl_m - ned_m[2]
        sin_c, cos_c = math.sin(c), math.cos(c)
        lat = math.asin(cos_c * math.sin(lat0) + x * sin_c * math.cos(lat0) / c)
        lon = lon0 + math.atan2(y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c)
        return math.degrees(lat), math.degrees(lon), self.alt_amsl_m - ned_m[2]

    def to_local(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> Vec3:
        """Local NED (m) of a global point (inverse of ``to_global``)."""
        lat0 = math.radians(self.lat_deg)
        lat = math.radians(lat_deg)
        dlon = math.radians(lon_deg - self.lon_deg)
        cos_c = math.sin(lat0) * math.sin(lat) + math.cos(lat0) * math.cos(lat) * math.cos(dlon)
        cos_c = max(-1.0, min(1.0, cos_c))
        c = math.acos(cos_c)
        k = 1.0 if c < 1e-15 else c / math.sin(c)
        x = k * (math.cos(lat0) * math.sin(lat) - math.sin(lat0) * math.cos(lat) * math.cos(dlon))
        y = k * math.cos(lat) * math.sin(dlon)
        return (x * EARTH_RADIUS_M, y * EARTH_RADIUS_M, self.alt_amsl_m - alt_amsl_m)
