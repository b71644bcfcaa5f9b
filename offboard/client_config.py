"""The live client's configuration file (configs/client.yaml), strict like every loader of the project.

A missing, unknown or mistyped key, a non-finite number or a value out of range raises ConfigError naming
the file and the key. The law preset and the camera file it names are loaded (and so validated) too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from enum import StrEnum
from pathlib import Path
from typing import Any

import cv2

from offboard.camera_model import CameraModel, load_camera
from offboard.config import STRICT, ConfigError, LawConfig, config_dir, load_law, read_yaml, validate_as
from offboard.vision.target import TargetConfig, target_config_for

DEFAULT_CLIENT_CONFIG = "client.yaml"


class FailsafeAction(StrEnum):
    """Where the client puts the vehicle when it gives up or its watchdog fires."""

    LAND = "land"  # PX4 AUTO.LAND
    HOLD = "hold"  # PX4 AUTO.LOITER


@dataclass(frozen=True)
class PadConfig:
    """A landing pad the client can look for: a pad layout (configs/pads/NAME.yaml or a path, optionally
    printed with other ``marker_ids``, one per marker of the layout) — or a single ArUco marker by
    ``dictionary`` and ``marker_id``."""

    __pydantic_config__ = STRICT
    layout: str | None = None
    marker_ids: tuple[int, ...] | None = None
    dictionary: str | None = None
    marker_id: int | None = None

    def target(self, base: TargetConfig) -> TargetConfig:
        """``base`` set to look for this pad (ConfigError/ValueError for a layout or ids that do not fit)."""
        if self.layout is not None:
            fields_ = {f.name: getattr(base, f.name) for f in fields(TargetConfig)
                       if f.name not in ("layout", "dictionary", "marker_id")}
            return target_config_for(self.layout, self.marker_ids, **fields_)
        assert self.dictionary is not None and self.marker_id is not None  # checked when the file was read
        return replace(base, layout=None, dictionary=self.dictionary, marker_id=self.marker_id)


@dataclass(frozen=True)
class Timeouts:
    """Every bound the client waits within (seconds of wall time); see configs/client.yaml."""

    __pydantic_config__ = STRICT
    connect_s: float
    frames_s: float
    telemetry_s: float
    watchdog_s: float
    mode_confirm_s: float
    acquire_s: float
    lost_s: float
    landing_s: float
    disarm_s: float


@dataclass(frozen=True)
class _ClientFile:
    __pydantic_config__ = STRICT
    law: str
    camera: str
    camera_url: str
    connect_url: str
    pads: tuple[PadConfig, ...]
    setpoint_rate_hz: float
    hover_estimation: bool
    drag_vertical_ratio: float
    timeouts: Timeouts
    failsafe_action: FailsafeAction
    offboard_loss_action: int


@dataclass(frozen=True)
class ClientConfig:
    """The client's configuration, with the law preset and camera model it names already loaded."""

    source: str
    law: LawConfig
    camera: CameraModel
    camera_name: str
    camera_url: str
    connect_url: str
    pads: tuple[PadConfig, ...]
    setpoint_rate_hz: float
    hover_estimation: bool
    drag_vertical_ratio: float  # vertical drag per unit of horizontal (offboard/drag.py); 0: not modelled
    timeouts: Timeouts
    failsafe_action: FailsafeAction
    offboard_loss_action: int

    def pad(self, number: int) -> PadConfig:
        """Pad ``number`` (1-based); ConfigError when the configuration has no such pad."""
        if not 1 <= number <= len(self.pads):
            raise ConfigError(f"{self.source}: pads: no pad {number} (the configuration has {len(self.pads)})")
        return self.pads[number - 1]

    def with_timeouts(self, **changes: float) -> ClientConfig:
        """A copy with some timeouts changed (tests shorten them)."""
        return replace(self, timeouts=replace(self.timeouts, **changes))


def _check(raw: _ClientFile, source: str) -> None:
    for f in fields(Timeouts):
        v = getattr(raw.timeouts, f.name)
        if not (math.isfinite(v) and v > 0.0):
            raise ConfigError(f"{source}: timeouts.{f.name}: must be a finite number > 0")
    if not (math.isfinite(raw.setpoint_rate_hz) and 2.0 <= raw.setpoint_rate_hz <= 500.0):
        raise ConfigError(f"{source}: setpoint_rate_hz: must be in 2..500 (PX4 needs at least 2 Hz)")
    if not (math.isfinite(raw.drag_vertical_ratio) and 0.0 <= raw.drag_vertical_ratio <= 2.0):
        raise ConfigError(f"{source}: drag_vertical_ratio: must be in 0..2 (1: isotropic drag, 0: none)")
    if not raw.pads:
        raise ConfigError(f"{source}: pads: at least one pad")
    seen: dict[tuple[str, int], int] = {}
    for i, pad in enumerate(raw.pads):
        where = f"{source}: pads.{i}"
        if pad.layout is not None:
            if pad.dictionary is not None or pad.marker_id is not None:
                raise ConfigError(f"{where}: a layout, or a dictionary and marker_id, not both")
            try:
                target = pad.target(TargetConfig())
            except (ConfigError, ValueError) as exc:
                raise ConfigError(f"{where}.layout: {exc}") from None
            assert target.layout is not None
            ids = [(target.layout.dictionary, k) for k in target.layout.ids]
        else:
            if pad.dictionary is None or pad.marker_id is None or pad.marker_ids is not None:
                raise ConfigError(f"{where}: needs a layout (with optional marker_ids), or a dictionary and "
                                  "a marker_id")
            if not pad.dictionary.startswith("DICT_") or not hasattr(cv2.aruco, pad.dictionary):
                raise ConfigError(f"{where}.dictionary: not a cv2.aruco dictionary: {pad.dictionary}")
            n = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, pad.dictionary)).bytesList.shape[0]
            if not 0 <= pad.marker_id < n:
                raise ConfigError(f"{where}.marker_id: must be in 0..{n - 1}")
            ids = [(pad.dictionary, pad.marker_id)]
        for marker in ids:
            if marker in seen:
                raise ConfigError(f"{where}: marker {marker[1]} of {marker[0]} is also on pad {seen[marker] + 1}")
            seen[marker] = i
    if raw.offboard_loss_action not in (1, 2, 3, 4, 5, 6, 7):
        raise ConfigError(f"{source}: offboard_loss_action: a COM_OBL_RC_ACT value the client may rely on "
                          "(1..7; 0 means Position, which needs a position estimate)")
    for key in ("camera_url", "connect_url"):
        if "://" not in getattr(raw, key) and not getattr(raw, key).startswith("cv:"):
            raise ConfigError(f"{source}: {key}: not a URL: {getattr(raw, key)!r}")


def parse_client_config(data: Any, source: str) -> ClientConfig:
    """Validate a client configuration document (as YAML gives it)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: (top level): expected a mapping")
    raw: _ClientFile = validate_as(_ClientFile, data, source)
    _check(raw, source)
    try:
        law = load_law(raw.law)
    except ConfigError as exc:
        raise ConfigError(f"{source}: law: {exc}") from None
    try:
        camera = load_camera(raw.camera)
    except ConfigError as exc:
        raise ConfigError(f"{source}: camera: {exc}") from None
    return ClientConfig(source, law, camera, raw.camera, raw.camera_url, raw.connect_url, raw.pads,
                        raw.setpoint_rate_hz, raw.hover_estimation, raw.drag_vertical_ratio, raw.timeouts,
                        raw.failsafe_action, raw.offboard_loss_action)


def load_client_config(path: str | Path | None = None) -> ClientConfig:
    """configs/client.yaml, or the file given."""
    p = Path(path) if path is not None else config_dir() / DEFAULT_CLIENT_CONFIG
    return parse_client_config(read_yaml(p), str(p))
