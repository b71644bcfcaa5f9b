"""The target detector on a board (configs/pads/board-4m.yaml): the pad centre's bearing is measured from any
visible subset of its markers — half the board out of view, hidden by a sphere, or so close that only the
small inner markers fit — within the half degree of the acceptance tests, on rendered frames."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.camera_model import load_camera as load_client_camera
from offboard.vision.attitude import AttitudeHistory, matrix
from offboard.vision.estimator import Estimator, EstimatorConfig
from offboard.vision.target import MarkerDetector, pad_centre_bearing, target_config_for
from sitl_mock.camera_model import load_camera
from sitl_mock.geometry import quat_from_euler
from sitl_mock.pad_layout import load_pad_layout
from sitl_mock.render import Renderer, RenderSettings, Scene, ScenePad
from sitl_mock.vehicle import VehicleState
from sitl_mock.world import Sphere

CENTRE = (1.0, -2.0, 0.0)


def _state(pos, roll_deg=0.0, pitch_deg=0.0, yaw_deg=0.0):
    q = quat_from_euler(math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))
    p = (CENTRE[0] + pos[0], CENTRE[1] + pos[1], pos[2])
    return VehicleState(0.0, p, (0.0, 0.0, 0.0), q, (0.0, 0.0, 0.0), 0.0, False)


def _measure(camera, layout, state, spheres=(), config=None, with_attitude=True):
    """(error of the detected centre bearing, deg, or None if not detected; the ids seen)."""
    r = Renderer(load_camera(camera), Scene(CENTRE, spheres, (ScenePad(CENTRE, load_pad_layout(layout)),)),
                 RenderSettings())
    cam = load_client_camera(camera)
    det = MarkerDetector(config or target_config_for(layout), cam)
    r_nc = matrix(state.attitude_q) @ cam.body_from_camera
    corners = det.detect(r.render(state), r_nc if with_attitude else None)
    if corners is None or det.centre_cam is None:
        return None, set(det.markers)
    b = r_nc @ det.centre_cam
    to = np.array(CENTRE) - np.array(state.position_ned_m)
    to /= np.linalg.norm(to)
    return math.degrees(math.acos(min(1.0, float(b @ to)))), set(det.markers)


def test_that_the_centre_is_measured_with_the_board_half_out_of_view():
    # Pinhole 0.5 m up, 0.6 m west of the centre: the centre is 50° off the axis, outside the 45° half-width;
    # of the board only the western small marker is whole in view (the others are cut by the image edge).
    err, seen = _measure("pinhole-320", "board-4m", _state((0.0, -0.6, -0.5)))
    assert seen == {5}, seen
    assert err is not None and err < 0.5, err


@pytest.mark.parametrize("camera", ["fisheye-320", "pinhole-320"])
def test_that_the_centre_is_measured_with_the_middle_of_the_board_hidden_by_a_sphere(camera):
    # A sphere beside the pad's centre, between it and the camera 0.6 m up, hides the centre, the inner 0.4 m
    # marker and the eastern side; the small markers left in view give the centre.
    sphere = Sphere((CENTRE[0], CENTRE[1] + 0.08, -0.3), 0.15)
    state = _state((0.05, -0.05, -0.6), 2.0, -1.0, 10.0)
    err, seen = _measure(camera, "board-4m", state, (sphere,))
    assert seen and not seen & {45, 16, 1}, seen
    assert err is not None and err < 0.5, (err, seen)


@pytest.mark.parametrize("camera", ["fisheye-320", "pinhole-320"])
@pytest.mark.parametrize("height_m", [0.3, 0.2])
def test_that_the_centre_is_still_measured_close_to_touchdown(camera, height_m):
    # 0.3 m and 0.2 m above the board (the camera lands at 0.15 m): the 4 m marker fills far more than the view;
    # the inner markers are seen.
    for offset, att in [((0.0, 0.0), (0.0, 0.0, 0.0)), ((0.06, -0.04), (3.0, -2.0, 35.0))]:
        err, seen = _measure(camera, "board-4m", _state((*offset, -height_m), *att))
        assert err is not None and err < 0.5, (offset, err, seen)
        assert 45 not in seen


def test_that_pad_centre_bearing_is_exact_on_synthetic_corners():
    rng = np.random.default_rng(4)
    layout = target_config_for("board-4m").layout
    assert layout is not None
    for _ in range(20):
        cam = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), -rng.uniform(0.2, 5.0)])  # NED, over the pad
        ids = rng.choice(layout.ids, size=int(rng.integers(1, 4)), replace=False)
        ne = np.concatenate([layout.marker(int(i)).corners_ne_m() for i in ids])
        pts = np.column_stack([ne, np.zeros(len(ne))]) - cam
        rays = pts / np.linalg.norm(pts, axis=1, keepdims=True)
        b = pad_centre_bearing(rays, ne)
        assert b is not None
        assert float(b @ (-cam / np.linalg.norm(cam))) > math.cos(math.radians(1e-4))


def test_that_target_config_for_selects_the_layout_and_ids():
    cfg = target_config_for("board-4m", [130, 131, 6, 7, 8, 9, 10], hold_s=0.5)
    assert cfg.layout is not None and cfg.layout.ids == (130, 131, 6, 7, 8, 9, 10)
    assert (cfg.dictionary, cfg.marker_id, cfg.hold_s) == ("DICT_4X4_250", 130, 0.5)
    with pytest.raises(ValueError, match="distinct"):
        target_config_for("board-4m", [130, 130, 6, 7, 8, 9, 10])
    with pytest.raises(TypeError):
        target_config_for("board-4m", no_such_field=1)


def test_that_another_pads_board_is_not_taken_for_the_one_looked_for():
    # Pad 2's board (other ids) in view, pad 1's looked for: nothing is reported.
    r = Renderer(load_camera("fisheye-320"), Scene(CENTRE, (), (ScenePad(CENTRE, load_pad_layout("board-4m").with_ids(
        (130, 131, 6, 7, 8, 9, 10))),)), RenderSettings())
    det = MarkerDetector(target_config_for("board-4m"), load_client_camera("fisheye-320"))
    for h in (0.3, 1.0, 6.0):
        assert det.detect(r.render(_state((0.0, 0.0, -h)))) is None


def test_that_the_estimator_switches_to_the_next_pad():
    # Two boards 12 m apart, the camera 3 m above the middle: looking for pad 1, the bearing points at pad 1;
    # after set_target(pad 2's), at pad 2.
    second = (CENTRE[0], CENTRE[1] + 12.0, 0.0)
    board = load_pad_layout("board-4m")
    ids2 = (130, 131, 6, 7, 8, 9, 10)
    r = Renderer(load_camera("fisheye-320"), Scene(CENTRE, (), (ScenePad(CENTRE, board),
                                                                 ScenePad(second, board.with_ids(ids2)))),
                 RenderSettings())
    est = Estimator(load_client_camera("fisheye-320"), EstimatorConfig(target=target_config_for("board-4m")))
    hist = AttitudeHistory()
    pos = np.array((CENTRE[0], CENTRE[1] + 6.0, -8.0))
    for k, pad, target in [(0, None, CENTRE), (1, target_config_for("board-4m", ids2), second)]:
        if pad is not None:
            est.set_target(pad)
        t = 0.1 * k
        state = VehicleState(t, tuple(pos), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, False)
        hist.add(t, state.attitude_q, (0.0, 0.0, 0.0))
        meas, _ = est.process(r.render(state), t, hist)
        assert meas.target_bearing_ned is not None, k
        to = np.array(target) - pos
        assert math.degrees(math.acos(float(np.dot(meas.target_bearing_ned, to / np.linalg.norm(to))))) < 0.5
