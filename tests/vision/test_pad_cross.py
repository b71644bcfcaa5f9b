"""The cross-4m pad (configs/pads/cross-4m.yaml) against partial occlusion, on rendered frames: seen obliquely from
the heights the regression campaign starts at, spheres beside the pad hide part of board-4m's single 4 m marker,
which then is not decoded at all (the campaign's six failures on main); the cross's four outer 4 m markers leave
a visible subset from which the pad centre's bearing is measured. The views are those of two of the failed
scenarios' starts (regression-0076, -0120; configs/campaigns/regression.yaml, seed 1), the pad moved to CENTRE."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.camera_model import load_camera as load_client_camera
from offboard.vision.attitude import matrix
from offboard.vision.target import MarkerDetector, target_config_for
from sitl_mock.camera_model import load_camera
from sitl_mock.geometry import quat_from_euler
from sitl_mock.pad_layout import load_pad_layout
from sitl_mock.render import Renderer, RenderSettings, Scene, ScenePad
from sitl_mock.vehicle import VehicleState
from sitl_mock.world import Sphere

CENTRE = (1.0, -2.0, 0.0)
TOLERANCE_DEG = 0.5  # the bearing accuracy the board's tests hold (tests/vision/test_pad_board.py)

# (camera position relative to the pad centre (NED m), yaw (deg), spheres: (centre relative to the pad, radius))
VIEWS = {
    # 18.6 m up, 5.7 m out; one sphere (r 0.97 m, 1.1 m above the ground) whose silhouette is 1.5 m from the centre.
    "regression-0076": ((-4.6133, -3.4164, -18.606), -57.7284, [((-2.2676, 1.0253, -2.064), 0.9721)]),
    # 10.8 m up, 10.5 m out; two spheres beside the pad, 1.1 and 1.8 m from the centre.
    "regression-0120": ((2.4347, 10.208, -10.8156), 145.675, [((0.3261, 2.0344, -0.9652), 0.8167),
                                                              ((-2.0495, 1.7789, -1.1372), 0.9429)]),
}


def _measure(layout: str, view: str, with_spheres: bool = True) -> tuple[float | None, set[int]]:
    """(error of the detected pad-centre bearing (deg), None if not detected; the marker ids decoded) from one
    frame, searched whole by a fresh detector as at a start."""
    rel, yaw_deg, spheres = VIEWS[view]
    obstacles = tuple(Sphere((CENTRE[0] + c[0], CENTRE[1] + c[1], c[2]), r) for c, r in spheres) if with_spheres else ()
    pad = ScenePad(CENTRE, load_pad_layout(layout))
    renderer = Renderer(load_camera("fisheye-320"), Scene(CENTRE, obstacles, (pad,)), RenderSettings())
    q = quat_from_euler(0.0, 0.0, math.radians(yaw_deg))
    pos = (CENTRE[0] + rel[0], CENTRE[1] + rel[1], rel[2])
    frame = renderer.render(VehicleState(0.0, pos, (0.0, 0.0, 0.0), q, (0.0, 0.0, 0.0), 0.0, False))
    cam = load_client_camera("fisheye-320")
    det = MarkerDetector(target_config_for(layout), cam)
    r_nc = matrix(q) @ cam.body_from_camera
    if det.detect(frame, r_nc) is None or det.centre_cam is None:
        return None, set(det.markers)
    to = np.array(CENTRE) - np.array(pos)
    to /= np.linalg.norm(to)
    return math.degrees(math.acos(min(1.0, float((r_nc @ det.centre_cam) @ to)))), set(det.markers)


@pytest.mark.parametrize("view", sorted(VIEWS))
def test_that_board_4m_is_not_decoded_with_spheres_beside_it_but_is_without_them(view):
    # The failure the cross is for: the same view without the spheres decodes the 4 m marker (range is not the
    # problem), with them nothing is decoded.
    err, seen = _measure("board-4m", view, with_spheres=False)
    assert err is not None and err < TOLERANCE_DEG and 45 in seen, (err, seen)
    assert _measure("board-4m", view) == (None, set())


@pytest.mark.parametrize("view", sorted(VIEWS))
def test_that_the_cross_gives_the_centre_bearing_with_spheres_beside_it(view):
    err, seen = _measure("cross-4m", view)
    assert err is not None and err < TOLERANCE_DEG, (err, seen)
    assert seen and seen <= {45, 20, 21, 22, 23}, seen  # from 18.6 m / 10.8 m only 4 m markers decode
