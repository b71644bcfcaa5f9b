"""Pads: the renderer draws every pad of a scene, each with its layout (nested markers printed over the white
cells of the one they sit in), at the geometry's corners; a scene without pads is the settings' one marker."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sitl_mock.camera_model import load_camera
from sitl_mock.pad_layout import load_pad_layout, single_marker_layout
from sitl_mock.render import Renderer, RenderSettings, Scene, ScenePad, renderer_for_scenario
from sitl_mock.scenario import parse_scenario
from tests.render.helpers import project_world, state_at

BOARD = load_pad_layout("board-4m")
SECOND = BOARD.with_ids((130, 131, 6, 7, 8, 9, 10))


def _detect(frame, dictionary="DICT_4X4_250", upsample=1):
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.perspectiveRemovePixelPerCell = 10
    params.perspectiveRemoveIgnoredMarginPerCell = 0.35
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), params)
    img = frame if upsample == 1 else cv2.resize(frame, None, fx=upsample, fy=upsample, interpolation=cv2.INTER_CUBIC)
    corners, ids, _ = det.detectMarkers(img)
    if ids is None:
        return {}
    return {int(i): (c.reshape(4, 2).astype(float) + 0.5) / upsample - 0.5 for c, i in zip(corners, ids.ravel(),
                                                                                           strict=True)}


def _corner_error_px(r, cam, state, index, found):
    want, ok = project_world(cam, state, np.array(r.marker_corners_ned_m(index)))
    assert ok.all()
    return float(np.abs(found - want).max())


def test_that_two_pads_are_drawn_each_with_its_layout_at_its_corners():
    cam = load_camera("pinhole-320")
    pads = (ScenePad((0.0, 0.0, 0.0), BOARD), ScenePad((0.0, 6.0, 0.0), SECOND))
    r = Renderer(cam, Scene((0.0, 0.0, 0.0), (), pads), RenderSettings())
    assert [p.size_m for p in r.patches] == [m.size_m for m in BOARD.markers] * 2
    state = state_at((0.0, 3.0, -9.0), 0.0, 0.0, 0.0)  # both outer markers in view, one each side
    found = _detect(r.render(state))
    assert {45, 130} <= set(found), sorted(found)
    assert _corner_error_px(r, cam, state, 0, found[45]) < 1.0
    assert _corner_error_px(r, cam, state, len(BOARD.markers), found[130]) < 1.0
    # Low over pad 2: its nested markers (0.44 m and the 0.1 m ones around it) are printed and decode.
    low = state_at((0.0, 6.0, -0.6), 0.0, 0.0, 0.0)
    found_low = _detect(r.render(low))
    assert {131, 7, 8, 9, 10} <= set(found_low), sorted(found_low)
    for k, mid in enumerate(SECOND.ids):
        if mid in found_low:
            assert _corner_error_px(r, cam, low, len(BOARD.markers) + k, found_low[mid]) < 1.5  # some unrefined
    assert not {45, 16, 1, 2, 3, 4, 5} & set(found_low)  # pad 1's markers are out of this view


@pytest.mark.parametrize("height_m", [0.2, 1.0, 8.0, 20.0])
def test_that_the_board_is_decoded_at_every_height_from_touchdown_to_20_m(height_m):
    """Fisheye straight above the centre: the outer marker far away, the nested ones low down; the outer
    marker's bits are not disturbed by what is printed in its central cells."""
    cam = load_camera("fisheye-320")
    r = Renderer(cam, Scene((0.0, 0.0, 0.0), (), (ScenePad((0.0, 0.0, 0.0), BOARD),)), RenderSettings())
    state = state_at((0.05, -0.03, -height_m), 1.0, -1.0, 17.0)
    frame = r.render(state)
    found = {**_detect(frame), **_detect(frame, upsample=2)}
    expected = {0.2: {1}, 1.0: {16}, 8.0: {45}, 20.0: {45}}[height_m]
    assert expected <= set(found), sorted(found)
    assert set(found) <= set(BOARD.ids)


def test_that_a_scene_without_pads_is_the_settings_marker_and_a_single_layout_draws_the_same():
    cam = load_camera("fisheye-320")
    s = RenderSettings(marker_size_m=4.0)
    legacy = Renderer(cam, Scene((0.5, -0.5, 0.0), ()), s)
    layout = Renderer(cam, Scene((0.5, -0.5, 0.0), (), (ScenePad((0.5, -0.5, 0.0),
                                                                 single_marker_layout("DICT_4X4_50", 0, 4.0)),)), s)
    same = Renderer(cam, Scene((0.5, -0.5, 0.0), (), (ScenePad((0.5, -0.5, 0.0), load_pad_layout("single-4m")),)), s)
    for pos in [(0.0, 0.0, -0.5), (3.0, 1.0, -4.0), (-8.0, 6.0, -15.0)]:
        st = state_at(pos, 5.0, -3.0, 40.0)
        np.testing.assert_array_equal(legacy.render(st), layout.render(st))
        np.testing.assert_array_equal(legacy.render(st), same.render(st))


def test_that_renderer_for_scenario_draws_the_scenarios_pads():
    doc = {"name": "two", "vehicle": {"position_ned_m": [0.0, 0.0, -8.0]}, "camera": {"file": "pinhole-320"},
           "pads": [{"position_ned_m": [0.0, 0.0, 0.0], "layout": "board-4m"},
                    {"position_ned_m": [0.0, 6.0, 0.0], "layout": "single-4m"}]}
    r = renderer_for_scenario(parse_scenario(doc, "two.yaml"))
    assert [p.center_ne_m for p in r.patches][-1] == (0.0, 6.0)
    found = _detect(r.render(state_at((0.0, 3.0, -7.0))))
    assert {45, 0} <= set(found), sorted(found)  # DICT_4X4_250 holds DICT_4X4_50's markers as its first 50
