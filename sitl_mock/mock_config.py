"""configs/mock.yaml: the mock autopilot's geodetic origin, physics rate, fidelity, vehicle overrides,
telemetry rates (one table per fidelity), parameter overrides and default links, read strictly (unknown or
missing keys are a ConfigError naming file and key)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sitl_mock.config import STRICT, ConfigError, config_dir, merged, parse_as, read_yaml
from sitl_mock.fidelity import Fidelity
from sitl_mock.geodesy import GeoOrigin
from sitl_mock.mavlink_io import parse_link_url
from sitl_mock.px4_params import ParamError, ParamStore
from sitl_mock.scenario import Scenario, default_vehicle_data, parse_scenario, vehicle_params_from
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
    fidelity: str
    vehicle: dict[str, Any]
    telemetry_rates_hz: dict[str, float]
    ideal_telemetry_rates_hz: dict[str, float]
    px4_params: dict[str, float]
    links: tuple[str, ...]


@dataclass(frozen=True)
class MockConfig:
    """The validated settings (see configs/mock.yaml for meanings and units).

    ``telemetry_rates_hz`` is the stream table of ``Fidelity.PX4``, ``ideal_telemetry_rates_hz`` that of
    ``Fidelity.IDEAL`` (``rates_for`` picks one). ``vehicle`` overrides configs/vehicle.yaml for the mock.
    """

    origin: GeoOrigin
    physics_rate_hz: float
    telemetry_rates_hz: dict[str, float]
    px4_params: dict[str, float]
    links: tuple[str, ...]
    fidelity: Fidelity = Fidelity.PX4
    vehicle: dict[str, Any] | None = None
    ideal_telemetry_rates_hz: dict[str, float] | None = None

    def rates_for(self, fidelity: Fidelity) -> dict[str, float]:
        """The default stream rates at a fidelity."""
        if fidelity is Fidelity.IDEAL and self.ideal_telemetry_rates_hz is not None:
            return self.ideal_telemetry_rates_hz
        return self.telemetry_rates_hz

    def vehicle_defaults(self) -> dict[str, Any]:
        """configs/vehicle.yaml with this file's vehicle overrides: the defaults of a mock scenario."""
        return merged(default_vehicle_data(), self.vehicle or {})


def parse_mock_config(data: object, source: str) -> MockConfig:
    """Validate a mock.yaml document."""
    raw = parse_as(_MockFile, data, source)
    if not -90.0 <= raw.origin.lat_deg <= 90.0 or not -180.0 <= raw.origin.lon_deg <= 180.0:
        raise ConfigError(f"{source}: origin: latitude/longitude out of range")
    if not 50.0 <= raw.physics_rate_hz <= 2000.0:
        raise ConfigError(f"{source}: physics_rate_hz: must be in [50, 2000], got {raw.physics_rate_hz}")
    try:
        fidelity = Fidelity.parse(raw.fidelity)
    except ValueError as exc:
        raise ConfigError(f"{source}: fidelity: {exc}") from None
    base = default_vehicle_data()
    unknown = sorted(set(raw.vehicle) - set(base))
    if unknown:
        raise ConfigError(f"{source}: vehicle.{unknown[0]}: unknown key")
    vehicle_params_from(merged(base, raw.vehicle), source, "vehicle")
    for key, table in (("telemetry_rates_hz", raw.telemetry_rates_hz),
                       ("ideal_telemetry_rates_hz", raw.ideal_telemetry_rates_hz)):
        try:
            TelemetrySchedule(table)
        except ValueError as exc:
            raise ConfigError(f"{source}: {key}: {exc}") from None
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
                      dict(raw.telemetry_rates_hz), dict(raw.px4_params), raw.links, fidelity,
                      dict(raw.vehicle), dict(raw.ideal_telemetry_rates_hz))


def load_mock_config(path: Path | None = None) -> MockConfig:
    """Read configs/mock.yaml (or ``path``)."""
    p = path if path is not None else config_dir() / "mock.yaml"
    return parse_mock_config(read_yaml(p), str(p))


def mock_scenario(data: Any, source: str, config: MockConfig | None = None) -> Scenario:
    """A scenario document parsed for the mock: its vehicle is configs/vehicle.yaml with mock.yaml's
    ``vehicle`` overrides (PX4 SIH's quadrotor), under the scenario's own ``vehicle_params``."""
    cfg = config if config is not None else load_mock_config()
    return parse_scenario(data, source, cfg.vehicle_defaults())


def load_mock_scenario(path: Path, config: MockConfig | None = None) -> Scenario:
    """Read a scenario file for the mock (see ``mock_scenario``)."""
    return mock_scenario(read_yaml(path), str(path), config)
