"""The marker detector's search scales and range: a large marker is found at half resolution with its corners
refined on the full frame (the bearing stays within the half degree of the acceptance); the 3 m pad is decoded
from 16 m, and no marker is ever reported on pad-free frames."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.camera_model import load_camera as load_client_camera
from offboard.vision.target import MarkerDetector, TargetConfig, centre_bearing
from sitl_mock.camera_model import load_camera
from sitl_mock.geometry import quat_from_euler
from sitl_mock.render import Renderer, RenderSettings, Scene
from sitl_mock.vehicle import VehicleState
from sitl_mock.world import Sphere
from tests.vision.helpers import bearing_error_deg, fly_straight, tilted_rotating

CAMERAS = ["pinhole-320", "fisheye-320"]


@pytest.mark.parametrize("camera", CAMERAS)
def test_that_a_large_marker_found_at_half_resolution_gives_the_bearing_within_half_a_degree(camera):
    target = (0.0, 0.0, 0.0)
    steps = fly_straight(camera, (-0.5, 0.3, -2.4), (0.2, -0.1, 0.3), 20, tilted_rotating(10.0),
                         target_ned_m=target, settings=RenderSettings(marker_size_m=2.0))
    sides = [float(np.mean(np.linalg.norm(c - np.roll(c, 1, axis=0), axis=1)))
             for s in steps if (c := s.diagnostics.target_corners_px) is not None]
    assert len(sides) >= 12 and min(sides) > TargetConfig().downsample_above_px  # the half-resolution path ran
    errors = bearing_error_deg(steps, target)
    assert max(errors) < 0.5, errors


def test_that_a_lost_large_marker_is_searched_at_every_size_again_after_a_while():
    det = MarkerDetector(TargetConfig(large_lost_frames=3))
    det._last_side = 200.0  # as after a close-up detection
    blank = np.full((240, 320), 128, np.uint8)
    calls: list[float] = []
    real = det._detect_in

    def spy(frame, box, scale, window=False):
        calls.append(scale)
        return real(frame, box, scale, window)

    det._detect_in = spy  # type: ignore[method-assign]
    for _ in range(8):
        assert det.detect(blank) is None
    assert 2.0 not in calls[:2] and 0.5 in calls[:2]  # while lost and large: half resolution only
    assert 2.0 in calls  # then the far-marker search again


def _views(camera: str, target, poses, spheres=()):
    r = Renderer(load_camera(camera), Scene(target, tuple(spheres)), RenderSettings(marker_size_m=3.0))
    return [r.render(VehicleState(0.1 * k, pos, (0.0, 0.0, 0.0), quat_from_euler(*att), (0.0, 0.0, 0.0), 0.0, False))
            for k, (pos, att) in enumerate(poses)]


def _found(frame) -> bool:
    det = MarkerDetector(TargetConfig())
    # The whole-frame searches are spread over frames (upsampled every 6th): give it one full cycle.
    return any(det.detect(frame) is not None for _ in range(TargetConfig().upsampled_search_every + 1))


def test_that_the_3_m_pad_is_decoded_from_16_m_and_nothing_is_decoded_without_it():
    rng = np.random.default_rng(3)
    poses = []
    for _ in range(12):  # 16 m away, seen 38–55° above the horizon: near the 320×240 fisheye's decoding range
        el, az = math.radians(rng.uniform(38.0, 55.0)), rng.uniform(0.0, 2.0 * math.pi)
        pos = (-16.0 * math.cos(el) * math.cos(az), -16.0 * math.cos(el) * math.sin(az), -16.0 * math.sin(el))
        poses.append((pos, (rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.0, 6.3))))
    hits = sum(_found(f) for f in _views("fisheye-320", (0.0, 0.0, 0.0), poses))
    assert hits >= 8, hits  # 9/12 measured (7/12 with OpenCV's default cell margin)
    # Pad-free ground with spheres, 0.5–20 m up, tilted: no marker of the configured id is ever reported.
    blank = []
    for _ in range(12):
        h = float(np.exp(rng.uniform(math.log(0.5), math.log(20.0))))
        roll, pitch = rng.uniform(-0.4, 0.4, 2)
        blank.append(((rng.uniform(-5, 5), rng.uniform(-5, 5), -h), (roll, pitch, rng.uniform(0.0, 6.3))))
    spheres = (Sphere((2.0, 1.0, -3.0), 1.0), Sphere((-3.0, -2.0, -2.0), 0.7))
    for cam in CAMERAS:
        assert not any(_found(f) for f in _views(cam, (500.0, 500.0, 0.0), blank, spheres))


def test_that_a_large_marker_bent_by_the_fisheye_is_found_in_a_rectified_view():
    # A 4 m pad from 3 m down to 1.75 m through the fisheye: its edges curve and ArUco on the frame itself
    # loses it (measured: not found from about 2 m down); the detector given the lens searches a virtual
    # pinhole view looking at its last centre and keeps it, the bearing within the half degree.
    camera = load_client_camera("fisheye-320")
    r = Renderer(load_camera("fisheye-320"), Scene((0.0, 0.0, 0.0), ()), RenderSettings(marker_size_m=4.0))
    with_lens, without = MarkerDetector(TargetConfig(), camera), MarkerDetector(TargetConfig())
    found_with, found_without, errors = 0, 0, []
    heights = np.geomspace(3.0, 1.75, 12)
    for k, h in enumerate(heights):
        pos = (0.2, -0.6, -float(h))
        frame = r.render(VehicleState(0.1 * k, pos, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0,
                                      False))
        c = with_lens.detect(frame)
        found_without += without.detect(frame) is not None
        if c is not None:
            found_with += 1
            b = centre_bearing(camera.unproject(c) @ (camera.body_from_camera).T)  # level, yaw 0: body = NED
            to = -np.array(pos) / np.linalg.norm(pos)
            errors.append(math.degrees(math.acos(min(1.0, float(b @ to)))))
    assert found_with == len(heights), found_with
    assert found_without <= len(heights) - 3, found_without
    assert max(errors) < 0.5, errors
