"""Edge cases: a pad seen in a single pixel (found by a windy camera-mode flight), image sizes too small to
use, and random extreme poses."""

from __future__ import annotations

import numpy as np
import pytest

from offboard.camera_model import camera_from_section as client_camera
from offboard.config import ConfigError as ClientConfigError
from sitl_mock.camera_model import camera_from_section, load_camera, with_size
from sitl_mock.config import ConfigError
from sitl_mock.geometry import quat_from_euler
from sitl_mock.render import Renderer, RenderSettings, Scene
from sitl_mock.vehicle import VehicleState
from sitl_mock.world import Sphere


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
    layer = r.patches[0].layer(gn, ge, q, np.ones((h, w), bool), o_ne, 10.0)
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


@pytest.mark.parametrize("camera", ["pinhole-320", "fisheye-320"])
def test_that_random_poses_far_near_grazing_and_upside_down_all_render(camera):
    # Random poses from 0.16 m to 60 m up and up to 80 m from the pad, any attitude (grazing and upside-down
    # views included), three spheres: every frame renders, 8-bit, the configured size.
    spheres = (Sphere((3.0, 1.0, -2.0), 0.8), Sphere((-20.0, 5.0, -4.0), 2.0), Sphere((0.5, -0.5, -0.9), 0.4))
    r = Renderer(load_camera(camera), Scene((0.0, 0.0, 0.0), spheres), RenderSettings(marker_size_m=3.0))
    rng = np.random.default_rng(11)
    for k in range(120):
        h = float(np.exp(rng.uniform(np.log(0.16), np.log(60.0))))
        d = float(np.exp(rng.uniform(np.log(0.01), np.log(80.0))))
        az = rng.uniform(0.0, 2.0 * np.pi)
        att = (rng.uniform(-np.pi, np.pi), rng.uniform(-1.5, 1.5), rng.uniform(-np.pi, np.pi)) if k % 3 == 0 else (
            rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-np.pi, np.pi))
        state = VehicleState(0.05 * k, (d * float(np.cos(az)), d * float(np.sin(az)), -h), (0.0, 0.0, 0.0),
                             quat_from_euler(*att), (0.0, 0.0, 0.0), 0.0, False)
        frame = r.render(state)
        assert frame.shape == (240, 320) and frame.dtype == np.uint8
