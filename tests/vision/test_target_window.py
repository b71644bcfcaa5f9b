"""Where the marker detector searches first, and how often it searches the whole frame: the first window is drawn
around the last detection's corners rotated into the frame by the two frames' attitudes, so a fast rotation
between frames does not send it to the whole-frame searches; without an attitude it is the window around the
corners where they were; the whole-frame searches slow down once the pad has been missed for a while."""

from __future__ import annotations

import math

import numpy as np

from offboard.camera_model import load_camera as load_client_camera
from offboard.vision.attitude import matrix
from offboard.vision.target import MarkerDetector, TargetConfig
from sitl_mock.camera_model import load_camera
from sitl_mock.geometry import quat_from_euler
from sitl_mock.render import Renderer, RenderSettings, Scene
from sitl_mock.vehicle import VehicleState

CAMERA = "fisheye-320"
POSITION_NED_M = (0.0, 0.0, -6.0)  # a 3 m marker 6 m below: ≈ 45 px across, searched at full resolution


def _view(renderer: Renderer, roll_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """The frame rolled by ``roll_deg`` and its r_nc (NED from camera, as the estimator forms it)."""
    q = quat_from_euler(math.radians(roll_deg), 0.0, 0.0)
    frame = renderer.render(VehicleState(0.0, POSITION_NED_M, (0.0, 0.0, 0.0), q, (0.0, 0.0, 0.0), 0.0, False))
    r_nc = matrix(q) @ load_client_camera(CAMERA).body_from_camera
    return frame, r_nc


def _spied(det: MarkerDetector) -> list[tuple[tuple[int, int, int, int], float, bool]]:
    """Record every search of ``det``: (box, scale, found)."""
    calls: list[tuple[tuple[int, int, int, int], float, bool]] = []
    real = det._detect_in

    def spy(frame, box, scale, window=False):
        found = real(frame, box, scale, window)
        calls.append((box, scale, found is not None))
        return found

    det._detect_in = spy  # type: ignore[method-assign]
    return calls


def _area(box: tuple[int, int, int, int]) -> int:
    return (box[2] - box[0]) * (box[3] - box[1])


def _holds(box: tuple[int, int, int, int], corners: np.ndarray) -> bool:
    return bool((corners[:, 0] >= box[0]).all() and (corners[:, 0] < box[2]).all()
                and (corners[:, 1] >= box[1]).all() and (corners[:, 1] < box[3]).all())


def _renderer() -> Renderer:
    return Renderer(load_camera(CAMERA), Scene((0.0, 0.0, 0.0)), RenderSettings(marker_size_m=3.0))


def test_that_the_first_window_follows_a_fast_rotation_between_frames():
    renderer = _renderer()
    det = MarkerDetector(TargetConfig(), load_client_camera(CAMERA))
    first, r1 = _view(renderer, 0.0)
    assert det.detect(first, r1) is not None
    last_box = det._last_box
    assert last_box is not None
    # 25° of roll in one frame (750°/s at 30 Hz) moves the marker ≈ 40 px: out of the window around where it was.
    second, r2 = _view(renderer, 25.0)
    calls = _spied(det)
    corners = det.detect(second, r2)
    assert corners is not None
    assert not _holds(last_box, corners)  # the unrotated window would have missed it
    box, scale, found = calls[0]
    assert found and scale == 1.0 and box != (0, 0, 320, 240)  # found in the first, rotated window
    assert _holds(box, corners)
    assert _area(box) < 0.7 * _area(last_box)  # and it is the smaller one (margin 0.3 instead of 0.6)


def test_that_without_an_attitude_the_window_is_around_the_last_corners():
    renderer = _renderer()
    det = MarkerDetector(TargetConfig(), load_client_camera(CAMERA))
    first, _ = _view(renderer, 0.0)
    assert det.detect(first) is not None
    last_box = det._last_box
    calls = _spied(det)
    assert det.detect(first) is not None
    assert calls[0][0] == last_box and calls[0][2]


def test_that_the_rectified_view_looks_at_the_last_centre_as_seen_from_the_new_attitude():
    # A large marker through the fisheye is searched in a rectified view first: centred on the last centre
    # rotated into this frame, it is found after a 25° roll, too.
    renderer = Renderer(load_camera(CAMERA), Scene((0.0, 0.0, 0.0)), RenderSettings(marker_size_m=3.0))
    det = MarkerDetector(TargetConfig(), load_client_camera(CAMERA))
    state = (0.0, 0.0, -2.0)
    frames = []
    for roll in (0.0, 0.0, 25.0):
        q = quat_from_euler(math.radians(roll), 0.0, 0.0)
        frames.append((renderer.render(VehicleState(0.0, state, (0.0, 0.0, 0.0), q, (0.0, 0.0, 0.0), 0.0, False)),
                       matrix(q) @ load_client_camera(CAMERA).body_from_camera))
    for frame, r_nc in frames[:2]:
        assert det.detect(frame, r_nc) is not None
    assert det._last_side >= TargetConfig().downsample_above_px  # large: the rectified view is searched first
    seen: list[np.ndarray] = []
    real = det._detect_rectified

    def spy(frame, camera, centre, radius_rad):
        seen.append(np.asarray(centre))
        return real(frame, camera, centre, radius_rad)

    det._detect_rectified = spy  # type: ignore[method-assign]
    frame, r_nc = frames[2]
    assert det.detect(frame, r_nc) is not None
    assert det.markers and len(seen) == 1
    # The view's axis is the pad's direction (straight down in NED) in the rolled camera frame.
    np.testing.assert_allclose(seen[0] @ r_nc.T, (0.0, 0.0, 1.0), atol=0.02)


def test_that_the_whole_frame_searches_slow_down_once_the_pad_has_been_missed_a_while():
    cfg = TargetConfig(slow_search_after_frames=12, slow_search_factor=2)
    det = MarkerDetector(cfg)
    blank = np.full((240, 320), 128, np.uint8)
    calls = _spied(det)
    per_frame: list[list[float]] = []
    for _ in range(36):
        start = len(calls)
        assert det.detect(blank) is None
        per_frame.append([scale for _, scale, _ in calls[start:]])
    early, late = per_frame[:12], per_frame[12:36]
    assert sum(1.0 in f for f in early) == 12 // cfg.full_search_every
    assert sum(2.0 in f for f in early) == 12 // cfg.upsampled_search_every
    assert sum(1.0 in f for f in late) == 24 // (2 * cfg.full_search_every)
    assert sum(2.0 in f for f in late) == 24 // (2 * cfg.upsampled_search_every)
