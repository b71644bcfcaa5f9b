"""The renderer's sensor effects, applied to the finished picture (RenderSettings' exposure, blur and noise)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import numpy.typing as npt

from sitl_mock.render_ground import F32
from sitl_mock.render_settings import RenderSettings

U8 = npt.NDArray[np.uint8]


def exposure_gain(time_s: float, s: RenderSettings) -> float:
    """The exposure gain at ``time_s``: the settings' gain times the flicker's factor."""
    gain = s.exposure_gain
    if s.exposure_flicker:
        gain *= 1.0 + s.exposure_flicker * math.sin(2.0 * math.pi * time_s / s.exposure_flicker_period_s)
    return gain


def finish(img: F32, time_s: float, s: RenderSettings) -> U8:
    """Exposure gain and flicker, Gaussian blur, then Gaussian noise (seeded by the settings' seed and ``time_s``:
    the same state gives the same frame); rounded and clipped to 0..255. ``img`` (float DN) may be changed."""
    gain = exposure_gain(time_s, s)
    if gain != 1.0:
        img *= np.float32(gain)
    if s.blur_sigma_px > 0.0:
        img = np.asarray(cv2.GaussianBlur(img, (0, 0), s.blur_sigma_px), np.float32)
    if s.noise_sigma_dn > 0.0:
        rng = np.random.default_rng((s.seed, round(time_s * 1e6) & 0xFFFFFFFFFFFF))
        img += rng.standard_normal(img.shape, np.float32) * np.float32(s.noise_sigma_dn)
    img += np.float32(0.5)
    np.clip(img, 0.0, 255.0, out=img)
    return img.astype(np.uint8)
