"""Edge cases found by flying: a pad seen in a single pixel, and image sizes too small to use."""

from __future__ import annotations

import numpy as np
import pytest

from offboard.camera_model import camera_from_section as client_camera
from offboard.config import ConfigError as ClientConfigError
from sitl_mock.camera_model import camera_from_section, load_camera, with_size
from sitl_mock.config import ConfigError
from sitl_mock.render import Renderer, RenderSettings, Scene


def test_that_a_pad_covering_one_pixel_is_drawn_in_that_pixel():
    # OpenCV takes a 1×1 array beside a scalar for a Scalar (results come back 4×1): a one-pixel marker box,
    # met in a windy camera-mode flight, crashed the renderer.
    r = Renderer(load_camera("fisheye-320"), Scene((0.0, 0.0, 0.0), ()), RenderSettings(marker_size_m=3.0))
    h, w = 240, 320
    o_ne = (-20.0, 5.0)  # the camera's nadir; ground points below are relative to it
    gn = np.full((h, w), 500.0, np.float32)
    ge = np.full((h, w), 500.0, np.float32)
    gn[100, 150], ge[100, 150] = 20.0, -5.0  # the only pixel whose ground point is on the pad
    q = np.full((h, w), 0.5, np.float32)
    layer = r._marker_layer(gn, ge, q, np.ones((h, w), bool), o_ne, 10.0)
    assert layer is not None
    box, lum, keep = layer
    assert box == (slice(100, 101), slice(150, 151)) and lum.shape == keep.shape == (1, 1)
    assert 0.0 <= float(keep[0, 0]) < 1.0  # the pad covers part of it


@pytest.mark.parametrize("size", [(1, 1), (15, 240), (320, 8)])
def test_that_an_image_too_small_to_use_is_refused_on_both_sides(size):
    section = {"file": "pinhole-320", "image_width": size[0], "image_height": size[1]}
    with pytest.raises(ConfigError, match="image size"):
        camera_from_section(section, "test.yaml")
    with pytest.raises(ClientConfigError, match="image size"):
        client_camera(section, "test.yaml")
    with pytest.raises(ValueError, match="image size"):
        with_size(load_camera("pinhole-320"), *size)
