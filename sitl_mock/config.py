"""Strict reading of YAML configuration into frozen dataclasses.

Every loader rejects a missing key, an unknown key, a wrong type or a non-finite number with one
``ConfigError`` that names the file and the key path (``scenario.yaml: obstacles.0.radius_m: …``).
Validation is pydantic's (strict mode over the JSON form of the document, so YAML lists become tuples and
``"1.0"`` is not a number); the dataclasses themselves stay plain.
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar, cast

import yaml
from pydantic import ConfigDict, TypeAdapter, ValidationError

T = TypeVar("T")

STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
"""The pydantic config every dataclass read from a file carries as ``__pydantic_config__``."""

CONFIG_DIR_ENV = "OFLOW_CONFIG_DIR"

# libyaml's safe loader where PyYAML was built with it (same documents, ~8x faster: set-up reads several
# files per flight), else the pure-Python one.
_YAML_LOADER: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class ConfigError(ValueError):
    """A configuration or scenario file that cannot be used; the message names the file and the key."""


def config_dir() -> Path:
    """The configs/ directory: $OFLOW_CONFIG_DIR, else the one beside this package in the checkout."""
    env = os.environ.get(CONFIG_DIR_ENV)
    return Path(env) if env else Path(__file__).resolve().parent.parent / "configs"


def read_yaml(path: Path) -> Any:
    """Parse a YAML file; unreadable or malformed files raise ConfigError naming the file."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    try:
        return yaml.load(text, Loader=_YAML_LOADER)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}".replace("\n", " ")) from exc


def _format_error(source: str, err: Mapping[str, Any], prefix: str) -> str:
    loc = ".".join(str(p) for p in err.get("loc", ()))
    key = f"{prefix}.{loc}" if prefix and loc else (prefix or loc or "(top level)")
    msg = str(err.get("msg", "invalid"))
    if err.get("type") == "unexpected_keyword_argument":
        msg = "unknown key"
    elif err.get("type") == "missing":
        msg = "missing key"
    return f"{source}: {key}: {msg}"


def _to_json(data: Any, source: str) -> str:
    try:
        return json.dumps(data, allow_nan=True)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{source}: value that is not plain data: {exc}") from exc


@functools.lru_cache(maxsize=64)
def _adapter(kind: Any) -> TypeAdapter[Any]:
    """pydantic's validator for a type, built once (building one costs milliseconds; a campaign parses
    thousands of scenarios)."""
    return TypeAdapter(kind)


def parse_as(kind: type[T], data: Any, source: str, prefix: str = "") -> T:
    """Validate plain data (as YAML gives it) into ``kind``; raise ConfigError on the first problem."""
    if data is None:
        data = {}
    try:
        adapter: Any = _adapter(cast(Any, kind))
        value: T = adapter.validate_json(_to_json(data, source))
        return value
    except ValidationError as exc:
        raise ConfigError(_format_error(source, exc.errors()[0], prefix)) from None


def merged(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A shallow merge: overrides replace base keys."""
    out = dict(base)
    out.update(overrides)
    return out

