"""sitl_mock.camera_model against OpenCV's own projection functions, and its strict loader."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from sitl_mock.camera_model import (
    DEFAULT_BODY_FROM_CAMERA_Q,
    camera_from_mapping,
    camera_from_section,
    load_camera,
    rotation_matrix,
    with_size,
)
from sitl_mock.config import ConfigError, read_yaml


def random_points_in_front(rng, n, max_angle_rad):
    """Camera-frame points at random ranges whose angle from the optical axis is below max_angle_rad."""
    theta = rng.uniform(0.0, max_angle_rad, n)
    phi = rng.uniform(-math.pi, math.pi, n)
    r = rng.uniform(0.3, 30.0, n)
    return np.column_stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)]) * r[:, None]


def test_that_pinhole_projection_matches_cv2_project_points():
    cam = load_camera("pinhole-320")
    pts = random_points_in_front(np.random.default_rng(1), 500, math.radians(55))
    ours, valid = cam.project(pts)
    ref, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, cam.D)
    assert valid.all()
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-9)


def test_that_fisheye_projection_matches_cv2_fisheye_in_front_of_the_lens():
    cam = load_camera("fisheye-320")
    pts = random_points_in_front(np.random.default_rng(2), 500, math.radians(88))
    ours, valid = cam.project(pts)
    ref, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, cam.D.ravel())
    assert valid.all()
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-9)


@pytest.mark.parametrize("name", ["pinhole-320", "fisheye-320"])
def test_that_unprojecting_every_pixel_and_projecting_back_is_the_identity(name):
    cam = load_camera(name)
    rays = cam.pixel_rays().reshape(-1, 3).astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-6)
    uv, valid = cam.project(rays)
    u, v = np.meshgrid(np.arange(cam.image_width), np.arange(cam.image_height))
    assert valid.all()
    assert np.max(np.abs(uv - np.column_stack([u.ravel(), v.ravel()]))) < 1e-3  # float32 rays


def test_that_pinhole_unprojection_agrees_with_cv2_undistort_points():
    cam = load_camera("pinhole-320")
    px = np.random.default_rng(3).uniform([0, 0], [319, 239], (200, 2))
    ref = cv2.undistortPoints(
        px.reshape(-1, 1, 2),
        cam.K,
        cam.D,
        None,
        None,
        None,
        (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12),
    ).reshape(-1, 2)
    rays = cam.unproject(px)
    np.testing.assert_allclose(rays[:, :2] / rays[:, 2:], ref, atol=1e-9)


def test_that_fisheye_unprojection_agrees_with_cv2_fisheye_undistort_points_inside_90_degrees():
    cam = load_camera("fisheye-320")
    rays = random_points_in_front(np.random.default_rng(4), 300, math.radians(80))
    px, _ = cam.project(rays)
    ref = cv2.fisheye.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.D.ravel()).reshape(-1, 2)
    ours = cam.unproject(px)
    np.testing.assert_allclose(ours[:, :2] / ours[:, 2:], ref, atol=1e-6)


def test_that_the_fisheye_sees_behind_its_image_plane():
    """Rays up to 100° off axis (z < 0) round-trip, which cv2.fisheye's atan(r/z) cannot represent."""
    cam = load_camera("fisheye-320")
    for off_axis_deg in (91.0, 95.0, 98.0):
        a = math.radians(off_axis_deg)
        for phi in (0.0, math.pi):  # along the image's long axis, where the 197° field of view reaches
            ray = np.array([[math.sin(a) * math.cos(phi), math.sin(a) * math.sin(phi), math.cos(a)]])
            px, valid = cam.project(ray * 7.0)
            assert valid[0] and 0.0 <= px[0, 0] <= 319.0
            np.testing.assert_allclose(cam.unproject(px), ray, atol=1e-9)
    # The widest pixel along the horizontal centre line is beyond 95° from the axis.
    edge = cam.pixel_rays()[120, 0]
    assert math.degrees(math.acos(edge[2])) > 95.0


def test_that_pinhole_rays_behind_the_camera_are_invalid():
    cam = load_camera("pinhole-320")
    px, valid = cam.project(np.array([[0.1, 0.0, -1.0], [0.0, 0.0, 1.0]]))
    assert list(valid) == [False, True] and np.isnan(px[0]).all()


def test_that_the_default_mounting_looks_down_with_image_up_forward():
    r = rotation_matrix(DEFAULT_BODY_FROM_CAMERA_Q)
    np.testing.assert_allclose(r @ [0, 0, 1], [0, 0, 1], atol=1e-12)  # optical axis = body down
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 1, 0], atol=1e-12)  # image right = body right
    np.testing.assert_allclose(r @ [0, -1, 0], [1, 0, 0], atol=1e-12)  # image up = body forward


def test_that_pixel_angles_match_the_focal_length_at_the_centre():
    cam = load_camera("pinhole-320")
    assert cam.pixel_angle_rad()[120, 160] == pytest.approx(1.0 / 160.0, rel=1e-3)


def test_that_a_rescaled_camera_keeps_the_field_of_view():
    cam = load_camera("pinhole-320")
    big = with_size(cam, 640, 480)
    assert big.pixel_rays().shape == (480, 640, 3)
    np.testing.assert_allclose(big.pixel_rays()[0, 0], cam.unproject([[-0.25, -0.25]])[0], atol=1e-5)


# --- the strict loader --------------------------------------------------------------------------------------


def good_file():
    return dict(read_yaml(Path(__file__).resolve().parents[2] / "configs" / "camera" / "pinhole-320.yaml"))


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"colour": True}, "colour"),
        ({"model": "orthographic"}, "model"),
        ({"distortion_coefficients": [0.0, 0.0, 0.0, 0.0]}, "distortion_coefficients"),
        ({"camera_matrix": [160.0, 0.0, 159.5, 0.0, -160.0, 119.5, 0.0, 0.0, 1.0]}, "camera_matrix"),
        ({"image_width": "320"}, "image_width"),
        ({"body_from_camera_q": [1.0, 1.0, 0.0, 0.0]}, "body_from_camera_q"),
        ({"frame_rate_hz": 0.0}, "frame_rate_hz"),
        ({"frame_rate_hz": float("nan")}, "frame_rate_hz"),
    ],
)
def test_that_a_bad_camera_file_is_rejected_naming_file_and_key(change, key):
    data = good_file()
    data.update(change)
    with pytest.raises(ConfigError, match=rf"^cam\.yaml: {key}"):
        camera_from_mapping(data, "cam.yaml")


def test_that_a_missing_key_is_named():
    data = good_file()
    del data["camera_matrix"]
    with pytest.raises(ConfigError, match=r"cam\.yaml: camera_matrix: missing key"):
        camera_from_mapping(data, "cam.yaml")


def test_that_a_fisheye_that_folds_back_inside_the_image_is_rejected():
    data = dict(read_yaml(Path(__file__).resolve().parents[2] / "configs" / "camera" / "fisheye-320.yaml"))
    data["distortion_coefficients"] = [0.0, -0.1, 0.0, 0.0]
    with pytest.raises(ConfigError, match="distortion_coefficients: the fisheye mapping folds back"):
        camera_from_mapping(data, "fe.yaml")


def test_that_a_scenario_section_names_a_file_and_overrides_keys():
    cam = camera_from_section(
        {"file": "fisheye-320", "frame_rate_hz": 15.0, "render": {"noise_sigma_dn": 2.0}}, "s.yaml"
    )
    assert cam.model == "fisheye" and cam.frame_rate_hz == 15.0
    assert camera_from_section({}, "s.yaml").name == "pinhole-320"
    with pytest.raises(ConfigError, match=r"s\.yaml: camera\.lens: unknown key"):
        camera_from_section({"lens": 3}, "s.yaml")
    with pytest.raises(ConfigError, match=r"s\.yaml: camera\.image_width"):
        camera_from_section({"image_width": -5}, "s.yaml")
    with pytest.raises(ConfigError, match="no-such-camera"):
        camera_from_section({"file": "no-such-camera"}, "s.yaml")
