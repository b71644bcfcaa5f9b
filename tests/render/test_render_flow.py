"""The honest test that the ground texture does not fake optical flow.

Texture features are tracked with OpenCV's pyramidal Lucas–Kanade between two frames rendered at known
poses, and each track is compared with where the geometry sends the same ground point: unproject the
feature's pixel in frame A, intersect the ground, project into frame B. A texture that pops, swims or
aliases would move features by something other than the geometry.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sitl_mock.camera_model import load_camera, rotation_matrix
from sitl_mock.render import Renderer, RenderSettings, Scene
from sitl_mock.world import Sphere
from tests.render.helpers import ground_points, project_world, state_at

FAR_TARGET = Scene((500.0, 500.0, 0.0))  # marker out of view: only ground texture
LK = dict(winSize=(21, 21), maxLevel=3, criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-3))


def ground_mask(cam, state, min_down=0.3):
    """Pixels whose ray from ``state`` points at the ground well below the horizon (not the sky's edge)."""
    rays = cam.pixel_rays().reshape(-1, 3) @ cam.body_from_camera.T @ rotation_matrix(state.attitude_q).T
    return (rays[:, 2] > min_down).reshape(cam.image_height, cam.image_width).astype(np.uint8) * 255


def corners_by_cell(img, mask, grid=(4, 3), per_cell=15):
    """Shi–Tomasi corners with the quality level relative to each cell of a grid, as the client's tracker
    detects them: relative to the whole frame, a 200 DN marker corner outranks any fine texture."""
    h, w = img.shape
    found = []
    for cy in range(grid[1]):
        for cx in range(grid[0]):
            y0, y1, x0, x1 = cy * h // grid[1], (cy + 1) * h // grid[1], cx * w // grid[0], (cx + 1) * w // grid[0]
            if not mask[y0:y1, x0:x1].any():
                continue
            c = cv2.goodFeaturesToTrack(img[y0:y1, x0:x1], per_cell, 0.01, 8, mask=mask[y0:y1, x0:x1], blockSize=7)
            if c is not None:
                found.append(c + np.array([x0, y0], np.float32))
    return np.concatenate(found) if found else None


def track(a, b, mask, min_features=40, per_cell=False):
    pts = corners_by_cell(a, mask) if per_cell else cv2.goodFeaturesToTrack(a, 150, 0.01, 8, mask=mask, blockSize=7)
    if min_features == 0 and pts is None:
        return np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32)
    assert pts is not None and len(pts) >= min_features, "too little texture to track"
    fwd, st, _ = cv2.calcOpticalFlowPyrLK(a, b, pts, None, **LK)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(b, a, fwd, None, **LK)
    ok = (st.ravel() == 1) & (st2.ravel() == 1) & (np.linalg.norm(back - pts, axis=2).ravel() < 0.1)
    return pts.reshape(-1, 2)[ok], fwd.reshape(-1, 2)[ok]


@pytest.mark.parametrize(
    ("camera", "height_m", "move"),
    [
        ("pinhole-320", 15.0, dict(dn=0.25, de=-0.15, dz=0.3, roll=0.6, pitch=-0.4, yaw=0.8)),
        ("pinhole-320", 3.0, dict(dn=0.05, de=0.04, dz=0.08, roll=-0.5, pitch=0.5, yaw=-0.6)),
        ("pinhole-320", 0.4, dict(dn=0.006, de=-0.005, dz=0.012, roll=0.4, pitch=0.3, yaw=1.0)),
        ("fisheye-320", 10.0, dict(dn=0.3, de=0.2, dz=0.25, roll=0.8, pitch=0.5, yaw=-0.7)),
        ("fisheye-320", 0.6, dict(dn=0.015, de=-0.01, dz=0.02, roll=-0.6, pitch=0.4, yaw=0.9)),
    ],
)
def test_that_tracked_ground_features_move_as_the_geometry_predicts(camera, height_m, move):
    cam = load_camera(camera)
    r = Renderer(cam, FAR_TARGET)
    a_state = state_at((1.3, -0.7, -height_m), roll_deg=8.0, pitch_deg=-5.0, yaw_deg=20.0)
    b_state = state_at(
        (1.3 + move["dn"], -0.7 + move["de"], -height_m + move["dz"]),
        roll_deg=8.0 + move["roll"],
        pitch_deg=-5.0 + move["pitch"],
        yaw_deg=20.0 + move["yaw"],
    )
    a, b = r.render(a_state), r.render(b_state)
    pts_a, tracked_b = track(a, b, ground_mask(cam, a_state))
    predicted_b, valid = project_world(cam, b_state, ground_points(cam, a_state, pts_a))
    residual = (tracked_b - predicted_b)[valid]
    err = np.linalg.norm(residual, axis=1)
    flow = np.linalg.norm(predicted_b - pts_a, axis=1)[valid]
    assert len(err) >= 30
    assert np.median(flow) > 2.0  # the test moves features by pixels, not by nothing
    # LK's own scatter under rotation and scale is ~0.05 px; a texture that swims shows up as a bias.
    assert np.median(err) < 0.1, f"median track error {np.median(err):.3f} px"
    assert np.percentile(err, 90) < 0.2, f"90th percentile track error {np.percentile(err, 90):.3f} px"
    assert np.linalg.norm(residual.mean(axis=0)) < 0.02, f"mean track bias {residual.mean(axis=0)} px"


def sphere_points(cam, state, pixels, sphere):
    """Where the pixels' rays from ``state`` first hit ``sphere`` (all must hit it)."""
    rays = cam.unproject(pixels) @ cam.body_from_camera.T @ rotation_matrix(state.attitude_q).T
    o = np.asarray(state.position_ned_m, float)
    oc = o - np.asarray(sphere.center_ned_m, float)
    b = rays @ oc
    disc = b * b - (oc @ oc - sphere.radius_m**2)
    assert (disc > 0).all()
    return o + rays * (-b - np.sqrt(disc))[:, None]


def test_that_a_sphere_texture_moves_with_the_sphere_as_the_camera_approaches():
    """Texture fixed to the sphere: tracked features on it follow the geometry (what divergence is made of)."""
    cam = load_camera("pinhole-320")
    sphere = Sphere((0.5, 0.3, -4.0), 1.0)
    r = Renderer(cam, Scene((500.0, 500.0, 0.0), (sphere,)))
    a_state = state_at((0.0, 0.0, -8.0), 2.0, -3.0, 10.0)
    b_state = state_at((0.01, -0.01, -7.9), 2.3, -2.8, 10.5)  # closing in: the sphere's image expands
    a, b = r.render(a_state), r.render(b_state)
    rays = cam.pixel_rays().reshape(-1, 3) @ cam.body_from_camera.T @ rotation_matrix(a_state.attitude_q).T
    oc = np.asarray(a_state.position_ned_m) - np.asarray(sphere.center_ned_m)
    bb = rays @ oc
    # Pixels well inside the sphere's disc (not its silhouette, where a feature straddles sphere and ground).
    inner = (bb * bb - (oc @ oc - (0.85 * sphere.radius_m) ** 2)) > 0
    mask = inner.reshape(240, 320).astype(np.uint8) * 255
    pts_a, tracked_b = track(a, b, mask, min_features=20)
    predicted_b, valid = project_world(cam, b_state, sphere_points(cam, a_state, pts_a, sphere))
    residual = (tracked_b - predicted_b)[valid]
    err = np.linalg.norm(residual, axis=1)
    assert len(err) >= 20
    assert np.median(np.linalg.norm(predicted_b - pts_a, axis=1)) > 1.0
    assert np.median(err) < 0.1, f"median track error {np.median(err):.3f} px"
    assert np.linalg.norm(residual.mean(axis=0)) < 0.03, f"mean track bias {residual.mean(axis=0)} px"


def marker_mask(cam, renderer, state, min_down=0.3):
    """Pixels that see the marker's black square (cells and border, not the quiet zone or the ground)."""
    rays = cam.pixel_rays().reshape(-1, 3) @ cam.body_from_camera.T @ rotation_matrix(state.attitude_q).T
    o = np.asarray(state.position_ned_m, float)
    down = rays[:, 2] > min_down
    g = o[None, :2] + rays[:, :2] * (-o[2] / np.where(down, rays[:, 2], 1.0))[:, None]
    tn, te, _ = renderer.scene.target_ned_m
    a = renderer.settings.marker_size_m / 2.0
    on = down & (np.abs(g[:, 0] - tn) < a) & (np.abs(g[:, 1] - te) < a)
    return on.reshape(cam.image_height, cam.image_width).astype(np.uint8) * 255


@pytest.mark.parametrize(
    ("camera", "marker_size_m", "height_m"),
    [("fisheye-320", 3.0, 0.2), ("fisheye-320", 3.0, 0.4), ("pinhole-320", 0.5, 0.2), ("pinhole-320", 0.5, 0.4)],
)
def test_that_features_on_the_marker_near_touchdown_track_as_the_geometry_predicts(camera, marker_size_m, height_m):
    """The marker's print texture: near touchdown the marker fills the view, and its flat cells alone give a
    tracker only the few cell corners in view. The texture must give many features, moving with the pad."""
    cam = load_camera(camera)
    target = (2.0, -1.0, 0.0)
    textured = Renderer(cam, Scene(target), RenderSettings(marker_size_m=marker_size_m))
    flat = Renderer(cam, Scene(target), RenderSettings(marker_size_m=marker_size_m, marker_texture_dn=0.0))
    # Mostly translation (scaled with the height), a little rotation and descent: LK's translational window
    # model is biased where a cell's 200 DN edge crosses the window of a rotating or scaling patch (~0.15 px
    # at the ground test's 1° yaw), which is LK's error, not the renderer's (pure translation: ~0.03 px).
    k = height_m / 0.4
    a_state = state_at((2.0 + 0.1 * height_m, -1.0 - 0.05 * height_m, -height_m), 4.0, -3.0, 20.0)
    b_state = state_at(
        (2.0 + 0.1 * height_m + 0.010 * k, -1.0 - 0.05 * height_m - 0.008 * k, -height_m + 0.003 * k),
        roll_deg=4.1, pitch_deg=-2.9, yaw_deg=20.2,
    )
    mask = marker_mask(cam, textured, a_state)
    assert mask.mean() > 0.25 * 255  # the marker fills much of the view
    pts_a, tracked_b = track(textured.render(a_state), textured.render(b_state), mask, 40, per_cell=True)
    flat_a, _ = track(flat.render(a_state), flat.render(b_state), mask, 0, per_cell=True)
    assert len(pts_a) >= 2 * max(len(flat_a), 20), f"{len(pts_a)} tracks with texture, {len(flat_a)} without"
    predicted_b, valid = project_world(cam, b_state, ground_points(cam, a_state, pts_a))
    residual = (tracked_b - predicted_b)[valid]
    err = np.linalg.norm(residual, axis=1)
    flow = np.linalg.norm(predicted_b - pts_a, axis=1)[valid]
    print(f"{camera} {height_m} m: {len(err)} tracks ({len(flat_a)} flat), median err {np.median(err):.3f} px, "
          f"p90 {np.percentile(err, 90):.3f}, bias {residual.mean(axis=0)}, flow {np.median(flow):.2f} px")
    assert len(err) >= 40
    assert np.median(flow) > 2.0
    assert np.median(err) < 0.1, f"median track error {np.median(err):.3f} px"
    # The tail is features whose window holds a cell's 200 DN edge: under the perspective change of a tilted
    # view LK's translational window model is off by up to ~0.4 px there (with flat cells by pixels, sliding
    # along the edge); with a level camera, where the motion is a pure shift, the same tracks agree to 0.05 px.
    assert np.percentile(err, 90) < 0.4, f"90th percentile track error {np.percentile(err, 90):.3f} px"
    bias = np.linalg.norm(residual.mean(axis=0))  # seeds 1–3 measure ≤ 0.021 px
    assert bias < 0.03, f"mean track bias {residual.mean(axis=0)} px"
