"""The client's camera model: pixel ↔ bearing for both lenses, against OpenCV and the mock's own model."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from offboard.camera_model import camera_from_section, load_camera, parse_camera
from offboard.config import ConfigError
from sitl_mock.camera_model import load_camera as load_mock_camera

PINHOLE = dict(name="p", model="pinhole", image_width=320, image_height=240,
               camera_matrix=[160.0, 0.0, 159.5, 0.0, 158.0, 119.5, 0.0, 0.0, 1.0],
               distortion_coefficients=[-0.2, 0.05, 0.001, -0.001, 0.01])
FISHEYE = dict(name="f", model="fisheye", image_width=320, image_height=240,
               camera_matrix=[92.0, 0.0, 159.5, 0.0, 92.0, 119.5, 0.0, 0.0, 1.0],
               distortion_coefficients=[0.01, -0.002, 0.0005, 0.0])


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles between rows (atan2 of cross and dot: exact near zero, unlike arccos)."""
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.sum(a * b, axis=1)))


def _pixels(n: int = 500) -> np.ndarray:
    return np.random.default_rng(1).uniform([0.0, 0.0], [319.0, 239.0], (n, 2))


def test_that_pinhole_unprojection_matches_cv2_undistort_points():
    cam = parse_camera(PINHOLE, "test")
    px = _pixels()
    b = cam.unproject(px)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
    und = cv2.undistortPoints(px.reshape(-1, 1, 2), cam.K, np.array(cam.distortion), None, None, None, crit)
    ref = np.column_stack([und.reshape(-1, 2), np.ones(len(px))])
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    assert np.allclose(np.linalg.norm(b, axis=1), 1.0)
    assert _angle_deg(b, ref).max() < 1e-6


def test_that_pinhole_projection_matches_cv2_project_points_and_round_trips():
    cam = parse_camera(PINHOLE, "test")
    px = _pixels()
    b = cam.unproject(px)
    ref, _ = cv2.projectPoints(b.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, np.array(cam.distortion))
    back, inside = cam.project(b)
    assert np.abs(back - ref.reshape(-1, 2)).max() < 1e-9
    assert np.abs(back - px).max() < 1e-6 and inside.all()


def test_that_fisheye_agrees_with_cv2_fisheye_in_front_of_the_lens():
    cam = parse_camera(FISHEYE, "test")
    px = _pixels()
    b = cam.unproject(px)
    front = b[:, 2] > 0.05
    ref, _ = cv2.fisheye.projectPoints(b[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K,
                                       np.array(cam.distortion))
    assert np.abs(ref.reshape(-1, 2) - px[front]).max() < 1e-6


def test_that_fisheye_rays_beyond_90_degrees_come_out_right():
    cam = parse_camera(FISHEYE, "test")
    # Directions from 0° to 100° off the axis, all around: project, unproject, compare.
    th = np.radians(np.linspace(0.0, 100.0, 41))
    ph = np.radians(np.linspace(0.0, 350.0, 36))
    T, P = np.meshgrid(th, ph)
    t, p = T.ravel(), P.ravel()
    d = np.column_stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])
    px, _ = cam.project(d)
    back = cam.unproject(px)
    err = _angle_deg(back, d)
    assert err.max() < 1e-6
    assert (back[:, 2] < 0).sum() > 100  # behind the image plane: cv2.fisheye.undistortPoints cannot do these


def test_that_both_packages_read_the_same_file_to_the_same_bearings():
    for name in ("pinhole-320", "fisheye-320"):
        ours, theirs = load_camera(name), load_mock_camera(name)
        px = _pixels()
        a, b = ours.unproject(px), theirs.unproject(px)
        assert _angle_deg(a, b).max() < 1e-5, name
        assert np.allclose(ours.body_from_camera, theirs.body_from_camera)


def test_that_the_default_mounting_looks_down_with_image_up_forward():
    cam = load_camera("pinhole-320")
    r = cam.body_from_camera
    assert np.allclose(r @ [0, 0, 1], [0, 0, 1])  # optical axis = body down
    assert np.allclose(r @ [0, -1, 0], [1, 0, 0])  # image up = body forward
    assert np.allclose(r @ [1, 0, 0], [0, 1, 0])  # image right = body right


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"colour": 1}, "colour: unknown key"),
        ({"model": "orthographic"}, "model"),
        ({"distortion_coefficients": [0.1, 0.2]}, "distortion_coefficients"),
        ({"camera_matrix": [0, 0, 0, 0, 0, 0, 0, 0, 1]}, "camera_matrix"),
        ({"body_from_camera_q": [2.0, 0.0, 0.0, 0.0]}, "body_from_camera_q"),
        ({"frame_rate_hz": -1.0}, "frame_rate_hz"),
        ({"image_width": "320"}, "image_width"),
    ],
)
def test_that_a_bad_camera_file_raises_config_error_naming_file_and_key(change, key):
    with pytest.raises(ConfigError, match=rf"^cam\.yaml: .*{key}"):
        parse_camera({**PINHOLE, **change}, "cam.yaml")


def test_that_a_missing_key_is_named():
    data = dict(PINHOLE)
    del data["camera_matrix"]
    with pytest.raises(ConfigError, match=r"cam\.yaml: camera_matrix: missing key"):
        parse_camera(data, "cam.yaml")


def test_that_a_scenario_section_overrides_the_file_and_leaves_render_keys_alone():
    section = {"file": "fisheye-320", "frame_rate_hz": 20.0, "render": {"marker_size_m": 1.0}}
    cam = camera_from_section(section, "s.yaml")
    assert cam.model == "fisheye" and cam.frame_rate_hz == 20.0
    with pytest.raises(ConfigError, match=r"s\.yaml: camera\.zoom: unknown key"):
        camera_from_section({"zoom": 2}, "s.yaml")
    with pytest.raises(ConfigError, match="cannot read"):
        camera_from_section({"file": "no-such-camera"}, "s.yaml")


def test_that_pixel_scale_is_one_over_focal_length():
    assert math.isclose(load_camera("pinhole-320").pixel_scale_rad(), 1.0 / 160.0)
