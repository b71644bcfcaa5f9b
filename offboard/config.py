"""The client's configuration files: law presets (configs/law/*.yaml).

Strict like every loader of the project: a missing, unknown or mistyped key raises ConfigError naming the
file and the key. (sitl_mock has its own loader for the world side; the two packages share no code.)
"""

from __future__ import annotations

import functools
import json
import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, cast

import yaml
from pydantic import ConfigDict, TypeAdapter, ValidationError

from offboard.law import LawGains, LostTarget, Search, UnseenTarget
from offboard.setpoint import ThrustLimits

STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
_STRICT = STRICT
CONFIG_DIR_ENV = "OFLOW_CONFIG_DIR"

YAML_LOADER: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
"""libyaml's safe loader where PyYAML was built with it (the same documents, ~8x faster), else the pure-Python
one; every YAML file the client reads goes through it."""


class ConfigError(ValueError):
    """A client configuration that cannot be used; the message names the file and the key."""


def config_dir() -> Path:
    """$OFLOW_CONFIG_DIR, else configs/ beside the package in the checkout."""
    env = os.environ.get(CONFIG_DIR_ENV)
    return Path(env) if env else Path(__file__).resolve().parent.parent / "configs"


@dataclass(frozen=True)
class _GainsFile:
    """A preset's gains: every LawGains field, all required (the preset is the one source of the values)."""

    __pydantic_config__ = _STRICT
    k_m_s: float
    lambda_xy_1_s: float
    lambda_z_1_s: float
    k_d_m_s: float
    k_r_m_s2: float
    use_damping: bool
    use_repulsion: bool
    lost_target: LostTarget
    lost_descent_fraction: float
    unseen_target: UnseenTarget
    acquire_climb_1_s: float
    acquire_climb_s: float
    acquire_climb_max_ratio: float
    search: Search
    search_speed_1_s: float
    search_leg_h: float
    search_s: float
    k_i_m_s2: float
    k_i_track_m_s2: float
    integral_max_m_s2: float
    integral_error_max_1_s: float
    integral_settle_s: float


@dataclass(frozen=True)
class _LimitsFile:
    __pydantic_config__ = _STRICT
    min_thrust: float
    max_thrust: float
    max_tilt_deg: float


@dataclass(frozen=True)
class _LawFile:
    __pydantic_config__ = _STRICT
    name: str
    gains: _GainsFile
    limits: _LimitsFile
    description: str = ""


@dataclass(frozen=True)
class LawConfig:
    """A named law preset: gains and the setpoint limits (hover thrust comes from the vehicle)."""

    name: str
    gains: LawGains
    min_thrust: float
    max_thrust: float
    max_tilt_deg: float

    def limits(self, hover_thrust: float, gravity_m_s2: float = 9.80665) -> ThrustLimits:
        """Setpoint limits for a vehicle with this hover thrust."""
        lim = ThrustLimits(hover_thrust, self.min_thrust, self.max_thrust, self.max_tilt_deg, gravity_m_s2)
        lim.validate()
        return lim


def validate_as(kind: type[Any], data: Any, source: str, prefix: str = "") -> Any:
    """Validate plain data (as YAML gives it) into ``kind`` (a dataclass with the strict pydantic config);
    raise ConfigError naming ``source`` and the first bad key (under ``prefix``)."""
    try:
        text = json.dumps({} if data is None else data)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{source}: value that is not plain data: {exc}") from exc
    try:
        return _adapter(cast(Any, kind)).validate_json(text)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"])
        key = ".".join(x for x in (prefix, loc) if x) or "(top level)"
        msg = {"unexpected_keyword_argument": "unknown key", "missing": "missing key"}.get(err["type"], err["msg"])
        raise ConfigError(f"{source}: {key}: {msg}") from None


@functools.lru_cache(maxsize=64)
def _adapter(kind: Any) -> TypeAdapter[Any]:
    """The validator of ``kind``, built once per process (building it costs ~2 ms: three per flight of a
    campaign or a benchmark landing)."""
    return TypeAdapter(kind)


def _gains(raw: _GainsFile, source: str, prefix: str) -> LawGains:
    gains = LawGains(**{f.name: getattr(raw, f.name) for f in fields(LawGains)})
    try:
        gains.validate()
    except ValueError as exc:
        raise ConfigError(f"{source}: {prefix}: {exc}") from None
    return gains


def read_yaml(path: Path) -> Any:
    """Parse a YAML file; an unreadable or malformed file raises ConfigError naming it."""
    try:
        return yaml.load(path.read_text(encoding="utf-8"), Loader=YAML_LOADER)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}".replace("\n", " ")) from exc


def parse_law(data: Any, source: str) -> LawConfig:
    """Validate a law preset document."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: (top level): expected a mapping")
    raw: _LawFile = validate_as(_LawFile, data, source)
    law = LawConfig(raw.name, _gains(raw.gains, source, "gains"), raw.limits.min_thrust, raw.limits.max_thrust,
                    raw.limits.max_tilt_deg)
    lim = raw.limits
    # The vehicle's hover thrust, known only at flight time, must then fit between min and max as well.
    if not 0.0 < lim.min_thrust < lim.max_thrust <= 1.0:
        raise ConfigError(f"{source}: limits: need 0 < min_thrust < max_thrust <= 1")
    if not 0.0 < lim.max_tilt_deg < 90.0:
        raise ConfigError(f"{source}: limits.max_tilt_deg: must be in (0, 90)")
    return law


def load_law(name_or_path: str) -> LawConfig:
    """A law preset by name (configs/law/NAME.yaml) or by path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = config_dir() / "law" / f"{name_or_path}.yaml"
    data = read_yaml(path)
    return parse_law(data, str(path))


def with_gain_overrides(law: LawConfig, overrides: dict[str, Any], source: str) -> LawConfig:
    """The preset with a scenario's ``gains`` section applied on top (keys as in the preset's gains)."""
    if not overrides:
        return law
    base = {f.name: getattr(law.gains, f.name) for f in fields(LawGains)}
    base["lost_target"] = law.gains.lost_target.value
    base["unseen_target"] = law.gains.unseen_target.value
    base["search"] = law.gains.search.value
    base.update(overrides)
    raw: _GainsFile = validate_as(_GainsFile, base, source, "gains")
    return LawConfig(law.name, _gains(raw, source, "gains"), law.min_thrust, law.max_thrust, law.max_tilt_deg)
