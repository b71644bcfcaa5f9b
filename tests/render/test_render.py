"""The renderer: the marker where it is, spheres in front of the ground, no level popping, determinism."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from sitl_mock import render_ground
from sitl_mock.camera_model import load_camera
from sitl_mock.config import ConfigError
from sitl_mock.render import Renderer, RenderSettings, Scene, render_settings_from_section
from sitl_mock.world import Sphere
from tests.render.helpers import project_world, state_at

FAR_TARGET = Scene((500.0, 500.0, 0.0))


def detect_markers(img):
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), params)
    corners, ids, _ = det.detectMarkers(img)
    return corners, ids


@pytest.mark.parametrize(
    ("camera", "marker_size_m", "height_m", "tolerance_px"),
    [
        ("pinhole-320", 0.3, 0.3, 0.6),  # 0.3 m: only a small marker fits the view (a 0.5 m one below 0.5 m)
        ("pinhole-320", 0.5, 0.5, 0.6),
        ("pinhole-320", 0.5, 1.0, 0.6),
        ("pinhole-320", 0.5, 2.0, 0.6),
        ("pinhole-320", 0.5, 4.0, 1.2),  # a 20 px marker: cv2's corners scatter more
        ("pinhole-320", 2.0, 8.0, 0.6),
        ("pinhole-320", 2.0, 15.0, 1.2),
        ("fisheye-320", 0.5, 0.3, 0.6),
        ("fisheye-320", 0.5, 0.4, 0.6),
        ("fisheye-320", 0.5, 0.6, 0.6),
        ("fisheye-320", 0.5, 1.5, 1.2),
        ("fisheye-320", 2.0, 6.0, 1.2),
        ("fisheye-320", 3.0, 2.0, 0.6),  # camera mode's pad: below ~2 m it no longer fits the fisheye's view
    ],
)
def test_that_the_marker_is_detected_at_its_true_corners(camera, marker_size_m, height_m, tolerance_px):
    cam = load_camera(camera)
    r = Renderer(cam, Scene((2.0, -1.0, 0.0)), RenderSettings(marker_size_m=marker_size_m))
    # Roughly above the target, tilted and yawed: the marker is off-centre and rotated in the image.
    state = state_at((2.0 - 0.05 * height_m, -1.0 + 0.04 * height_m, -height_m), 3.0, -2.0, 15.0)
    corners, ids = detect_markers(r.render(state))
    assert ids is not None and list(ids.ravel()) == [0], f"marker not found at {height_m} m"
    truth, valid = project_world(cam, state, np.array(r.marker_corners_ned_m()))
    assert valid.all()
    found = corners[0].reshape(4, 2)
    err = np.linalg.norm(found - truth, axis=1)
    # cv2's corner refinement pulls each corner of a blurred square ~0.2–0.4 px inwards, symmetrically; the
    # centre (the target bearing's pixel) cancels that and is held tighter.
    centre_err = np.linalg.norm(found.mean(axis=0) - truth.mean(axis=0))
    print(f"{camera} {height_m} m: corners {np.round(err, 2)} px, centre {centre_err:.3f} px")
    assert err.max() < tolerance_px, f"corner errors {err} px at {height_m} m"
    assert centre_err < tolerance_px / 3.0, f"centre error {centre_err:.3f} px at {height_m} m"


def test_that_the_marker_appears_upright_to_a_level_camera_at_yaw_zero():
    cam = load_camera("pinhole-320")
    r = Renderer(cam, Scene((0.0, 0.0, 0.0)))
    corners, ids = detect_markers(r.render(state_at((0.0, 0.0, -1.5))))
    assert ids is not None
    c = corners[0].reshape(4, 2)
    # cv2.aruco's corner order is the marker image's TL, TR, BR, BL: TL must be up-left in the frame.
    assert c[0, 0] < c[1, 0] and c[0, 1] < c[3, 1]


def test_that_a_sphere_occludes_the_ground_exactly_over_its_disc():
    cam = load_camera("pinhole-320")
    sphere = Sphere((0.0, 0.0, -5.0), 1.0)
    state = state_at((0.0, 0.0, -10.0))
    with_sphere = Renderer(cam, Scene((500.0, 500.0, 0.0), (sphere,))).render(state).astype(int)
    without = Renderer(cam, FAR_TARGET).render(state).astype(int)
    rays = cam.pixel_rays().reshape(-1, 3) @ cam.body_from_camera.T  # level, yaw 0: body = NED
    angle = np.degrees(np.arccos(np.clip(rays[:, 2], -1, 1))).reshape(240, 320)
    disc_deg = math.degrees(math.asin(1.0 / 5.0))
    px_deg = math.degrees(1.0 / 160.0)
    changed = with_sphere != without
    assert not changed[angle > disc_deg + px_deg].any()
    assert changed[angle < disc_deg - px_deg].mean() > 0.97


def test_that_the_nearer_sphere_wins_and_spheres_behind_the_camera_are_unseen():
    cam = load_camera("pinhole-320")
    near = Sphere((0.0, 0.0, -6.0), 0.8)
    far = Sphere((0.3, 0.0, -3.0), 1.5)
    above = Sphere((0.0, 0.0, -14.0), 2.0)
    state = state_at((0.0, 0.0, -10.0))
    only_near = Renderer(cam, Scene((500.0, 500.0, 0.0), (near,))).render(state)
    both = Renderer(cam, Scene((500.0, 500.0, 0.0), (near, far, above))).render(state)
    only_far = Renderer(cam, Scene((500.0, 500.0, 0.0), (far,))).render(state)
    rays = cam.pixel_rays().reshape(-1, 3) @ cam.body_from_camera.T
    angle = np.degrees(np.arccos(np.clip(rays[:, 2], -1, 1))).reshape(240, 320)
    inside_near = angle < math.degrees(math.asin(0.8 / 4.0)) - 0.5
    np.testing.assert_array_equal(both[inside_near], only_near[inside_near])
    assert (both[inside_near] != only_far[inside_near]).mean() > 0.9


def test_that_a_slow_descent_changes_the_picture_smoothly():
    """No level popping: intensity statistics move continuously from 20 m to touchdown height."""
    r = Renderer(load_camera("pinhole-320"), FAR_TARGET)
    heights = 20.0 * 0.975 ** np.arange(0, 200)
    heights = heights[heights >= 0.15]
    means, energies = [], []
    for i, h in enumerate(heights):
        img = r.render(state_at((0.37, -0.21, -h), yaw_deg=0.05 * i)).astype(np.float32)
        gx = cv2.Sobel(img, cv2.CV_32F, 1, 0)
        gy = cv2.Sobel(img, cv2.CV_32F, 0, 1)
        means.append(img.mean())
        energies.append(np.mean(gx * gx + gy * gy))
    means, energies = np.array(means), np.array(energies)
    assert heights[-1] < 0.16 and len(heights) > 150
    assert energies.min() > 0.2 * energies.max()  # detail at every height, not only some
    assert np.max(np.abs(np.diff(means))) < 0.8
    rel = np.abs(np.diff(np.log(energies)))
    assert rel.max() < 0.06, f"gradient energy jumps by {rel.max():.3f} (log) between frames {rel.argmax()}"


def test_that_the_same_state_renders_the_same_frame_even_with_noise():
    cam = load_camera("fisheye-320")
    settings = RenderSettings(noise_sigma_dn=3.0, blur_sigma_px=0.7, exposure_flicker=0.1, seed=7)
    scene = Scene((0.0, 0.0, 0.0), (Sphere((1.0, 1.0, -2.0), 0.5),))
    a, b = Renderer(cam, scene, settings), Renderer(cam, scene, settings)
    s1, s2 = state_at((0.2, 0.1, -3.0), 5, 3, 40, time_s=1.0), state_at((0.2, 0.1, -3.0), 5, 3, 40, time_s=1.1)
    np.testing.assert_array_equal(a.render(s1), b.render(s1))
    np.testing.assert_array_equal(a.render(s1), a.render(s1))
    assert not np.array_equal(a.render(s1), a.render(s2))  # noise and exposure follow the time


def test_that_sensor_effects_do_what_they_say():
    cam = load_camera("pinhole-320")
    state = state_at((0.0, 0.0, -3.0))
    clean = Renderer(cam, FAR_TARGET).render(state).astype(float)
    noisy = Renderer(cam, FAR_TARGET, RenderSettings(noise_sigma_dn=4.0)).render(state).astype(float)
    assert np.std(noisy - clean) == pytest.approx(4.0, rel=0.1)
    dark = Renderer(cam, FAR_TARGET, RenderSettings(exposure_gain=0.5)).render(state).astype(float)
    assert dark.mean() == pytest.approx(0.5 * clean.mean(), rel=0.02)
    blurred = Renderer(cam, FAR_TARGET, RenderSettings(blur_sigma_px=1.5)).render(state).astype(np.float32)
    lap = cv2.Laplacian(blurred, cv2.CV_32F).std()
    assert lap < 0.6 * cv2.Laplacian(clean.astype(np.float32), cv2.CV_32F).std()


def test_that_the_sky_is_flat_and_a_camera_on_the_ground_line_sees_no_ground():
    cam = load_camera("fisheye-320")
    img = Renderer(cam, FAR_TARGET).render(state_at((0.0, 0.0, -2.0)))
    assert img[0, 0] == img[239, 319] == round(RenderSettings().sky_dn)  # corners look above the horizon
    up = Renderer(load_camera("pinhole-320"), FAR_TARGET).render(state_at((0.0, 0.0, -2.0), roll_deg=180.0))
    assert (up == round(RenderSettings().sky_dn)).all()


def test_that_bad_render_settings_are_rejected_naming_the_key():
    with pytest.raises(ConfigError, match=r"s\.yaml: camera\.render\.marker_size_m: must be > 0"):
        render_settings_from_section({"render": {"marker_size_m": 0.0}}, "s.yaml")
    with pytest.raises(ConfigError, match=r"s\.yaml: camera\.render\.glare: unknown key"):
        render_settings_from_section({"render": {"glare": 1}}, "s.yaml")
    with pytest.raises(ConfigError, match=r"camera\.render\.marker_id"):
        render_settings_from_section({"render": {"marker_id": 50}}, "s.yaml")
    with pytest.raises(ConfigError, match=r"camera\.render\.marker_dictionary"):
        render_settings_from_section({"render": {"marker_dictionary": "CORNER_REFINE_SUBPIX"}}, "s.yaml")
    with pytest.raises(ConfigError, match=r"camera\.render\.marker_texture_dn: must be >= 0"):
        render_settings_from_section({"render": {"marker_texture_dn": -1.0}}, "s.yaml")
    with pytest.raises(ConfigError, match=r"camera\.render\.marker_black_dn"):
        render_settings_from_section({"render": {"marker_black_dn": 240.0}}, "s.yaml")  # above the white
    assert render_settings_from_section({}, "s.yaml") == RenderSettings()


@pytest.mark.parametrize("height_m", [0.2, 1.0, 5.0, 18.0])
def test_that_the_coarse_lattice_shortcut_does_not_change_the_picture(height_m, monkeypatch):
    cam = load_camera("pinhole-320")
    state = state_at((0.3, -0.2, -height_m), 10.0, -6.0, 30.0)
    fast = Renderer(cam, FAR_TARGET).render(state).astype(int)
    monkeypatch.setattr(render_ground, "_DECIMATE", False)
    exact = Renderer(cam, FAR_TARGET).render(state).astype(int)
    assert np.abs(fast - exact).max() <= 1  # 8-bit rounding of a small difference
    assert np.abs(fast - exact).mean() < 0.01


def test_that_a_non_finite_state_is_refused():
    r = Renderer(load_camera("pinhole-320"), FAR_TARGET)
    with pytest.raises(ValueError, match="non-finite"):
        r.render(state_at((0.0, float("nan"), -3.0)))


def test_that_skipping_the_ground_under_a_frame_filling_marker_changes_nothing(monkeypatch):
    cam = load_camera("pinhole-320")
    r = Renderer(cam, Scene((0.0, 0.0, 0.0)))
    state = state_at((0.01, -0.02, -0.15), 2.0, -1.0, 10.0)  # on the gear over the target
    taken = []
    original = r.patches[0].covers_frame
    monkeypatch.setattr(r.patches[0], "covers_frame", lambda *a: taken.append(original(*a)) or taken[-1])
    fast = r.render(state)
    assert taken == [True]  # the shortcut is taken here ...
    monkeypatch.setattr(r.patches[0], "covers_frame", lambda *a: False)  # ... and changes no pixel
    np.testing.assert_array_equal(fast, r.render(state))


@pytest.mark.parametrize(("camera", "marker_size_m"), [("fisheye-320", 3.0), ("pinhole-320", 0.5)])
def test_that_a_descent_onto_the_textured_marker_changes_the_picture_smoothly(camera, marker_size_m):
    """No popping from the print texture: its octaves fade in by footprint as the marker fills the view. The
    same descent over flat cells is the reference (cells entering the view change the picture by themselves)."""
    cam = load_camera(camera)
    heights = 3.0 * 0.97 ** np.arange(0, 120)
    heights = heights[heights >= 0.15]
    stats = {}
    for tex in (12.0, 0.0):
        r = Renderer(cam, Scene((0.0, 0.0, 0.0)), RenderSettings(marker_size_m=marker_size_m, marker_texture_dn=tex))
        means, energies = [], []
        for i, h in enumerate(heights):
            img = r.render(state_at((0.02, -0.01, -h), yaw_deg=0.1 * i)).astype(np.float32)
            gx = cv2.Sobel(img, cv2.CV_32F, 1, 0)
            gy = cv2.Sobel(img, cv2.CV_32F, 0, 1)
            means.append(img.mean())
            energies.append(np.mean(gx * gx + gy * gy))
        stats[tex] = (np.array(means), np.abs(np.diff(np.log(energies))))
    (m_tex, rel_tex), (m_flat, rel_flat) = stats[12.0], stats[0.0]
    texture_mean_step = np.abs(np.diff(m_tex - m_flat))  # what the texture adds to the mean, frame to frame
    print(f"{camera}: texture's mean step ≤ {texture_mean_step.max():.3f} DN, log-energy step ≤ {rel_tex.max():.3f} "
          f"(flat cells: {rel_flat.max():.3f})")
    assert len(heights) > 90
    assert texture_mean_step.max() < 0.3
    assert rel_tex.max() < max(0.06, rel_flat.max() + 0.01), f"gradient energy jumps by {rel_tex.max():.3f} (log)"
