"""configs/mock.yaml: the mock autopilot's geodetic origin, physics rate, telemetry rates, parameter
overrides and default links, read strictly (unknown or missing keys are a ConfigError naming file and key)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sitl_mock.config import STRICT, ConfigError, config_dir, parse_as, read_yaml
from sitl_mock.geodesy import GeoOrigin
from sitl_mock.mavlink_io import parse_link_url
from sitl_mock.px4_params import ParamError, ParamStore
from sitl_mock.telemetry import TelemetrySchedule


@dataclass(frozen=True)
class _Origin:
    __pydantic_config__ = STRICT
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


@dataclass(frozen=True)
class _MockFile:
    __pydantic_config__ = STRICT
    origin: _Origin
    physics_rate_hz: float
    telemetry_rates_hz: dict[str, float]
    px4_params: dict[str, float]
    links: tuple[str, ...]


@dataclass(frozen=True)
class MockConfig:
    """The validated settings (see configs/mock.yaml for meanings and units)."""

    origin: GeoOrigin
    physics_rate_hz: float
    telemetry_rates_hz: dict[str, float]
    px4_params: dict[str, float]
    links: tuple[str, ...]


def parse_mock_config(data: object, source: str) -> MockConfig:
    """Validate a mock.yaml document."""
    raw = parse_as(_MockFile, data, source)
    if not -90.0 <= raw.origin.lat_deg <= 90.0 or not -180.0 <= raw.origin.lon_deg <= 180.0:
        raise ConfigError(f"{source}: origin: latitude/longitude out of range")
    if not 50.0 <= raw.physics_rate_hz <= 2000.0:
        raise ConfigError(f"{source}: physics_rate_hz: must be in [50, 2000], got {raw.physics_rate_hz}")
    try:
        TelemetrySchedule(raw.telemetry_rates_hz)
    except ValueError as exc:
        raise ConfigError(f"{source}: telemetry_rates_hz: {exc}") from None
    try:
        ParamStore(raw.px4_params)
    except ParamError as exc:
        raise ConfigError(f"{source}: px4_params: {exc}") from None
    for i, url in enumerate(raw.links):
        try:
            parse_link_url(url)
        except ValueError as exc:
            raise ConfigError(f"{source}: links.{i}: {exc}") from None
    o = raw.origin
    return MockConfig(GeoOrigin(o.lat_deg, o.lon_deg, o.alt_amsl_m), raw.physics_rate_hz,
                      dict(raw.telemetry_rates_hz), dict(raw.px4_params), raw.links)


def load_mock_config(path: Path | None = None) -> MockConfig:
    """Read configs/mock.yaml (or ``path``)."""
    p = path if path is not None else config_dir() / "mock.yaml"
    return parse_mock_config(read_yaml(p), str(p))
