"""The renderer's settings: the scenario's ``camera.render`` section (docs/camera.md lists the keys)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2

from sitl_mock.config import STRICT, ConfigError, parse_as


@dataclass(frozen=True)
class RenderSettings:
    """How the picture is made (the scenario's ``camera.render`` section; all optional).

    Intensities are in digital numbers (DN, 0..255). ``ground_contrast_dn``: σ of each ground octave;
    ``exposure_gain`` multiplies the image; ``exposure_flicker``: relative amplitude of a sinusoidal gain
    change of period ``exposure_flicker_period_s``; ``blur_sigma_px``: Gaussian blur (0 = none);
    ``noise_sigma_dn``: Gaussian pixel noise; ``seed``: texture and noise seed.
    ``marker_black_dn``/``marker_white_dn``: the printed marker's ink and paper (quiet zone too);
    ``marker_texture_dn``: σ of each octave of the print's fine texture (0 = flat cells), which gives a
    tracker corners on the pad near touchdown, where the marker fills the view.
    """

    __pydantic_config__ = STRICT
    marker_dictionary: str = "DICT_4X4_50"
    marker_id: int = 0
    marker_size_m: float = 0.5
    marker_black_dn: float = 30.0
    marker_white_dn: float = 230.0
    marker_texture_dn: float = 12.0
    ground_mean_dn: float = 128.0
    ground_contrast_dn: float = 18.0
    sphere_contrast_dn: float = 35.0
    sky_dn: float = 215.0
    exposure_gain: float = 1.0
    exposure_flicker: float = 0.0
    exposure_flicker_period_s: float = 1.0
    blur_sigma_px: float = 0.0
    noise_sigma_dn: float = 0.0
    seed: int = 0


def render_settings_from_section(section: dict[str, Any], source: str, prefix: str = "camera") -> RenderSettings:
    """RenderSettings from a scenario ``camera:`` section's ``render`` key (absent → defaults)."""
    raw = section.get("render", {})
    s = parse_as(RenderSettings, raw, source, f"{prefix}.render")
    p = f"{prefix}.render"
    if not hasattr(cv2.aruco, s.marker_dictionary) or not s.marker_dictionary.startswith("DICT_"):
        raise ConfigError(f"{source}: {p}.marker_dictionary: not a cv2.aruco dictionary: {s.marker_dictionary}")
    n_markers = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, s.marker_dictionary)).bytesList.shape[0]
    if not 0 <= s.marker_id < n_markers:
        raise ConfigError(f"{source}: {p}.marker_id: must be in 0..{n_markers - 1}")
    for key in ("marker_size_m", "exposure_gain", "exposure_flicker_period_s"):
        if not getattr(s, key) > 0.0:
            raise ConfigError(f"{source}: {p}.{key}: must be > 0")
    for key in ("ground_contrast_dn", "sphere_contrast_dn", "blur_sigma_px", "noise_sigma_dn", "exposure_flicker",
                "marker_texture_dn"):
        if not getattr(s, key) >= 0.0:
            raise ConfigError(f"{source}: {p}.{key}: must be >= 0")
    if not 0.0 <= s.marker_black_dn < s.marker_white_dn <= 255.0:
        raise ConfigError(f"{source}: {p}.marker_black_dn: need 0 <= marker_black_dn < marker_white_dn <= 255")
    return s
