"""Acceptance of the estimator against ground truth on rendered sequences (issue 4).

w = v/h within 5 % (median relative error) from 0.5 m to 15 m with rotation and tilt up to 30°, also with a
sphere under the path that is in view from the first frame; the target bearing within 0.5°; ḋ/d of an
obstacle within 40° of the optical axis within 15 %; and on texture-less ground, no w at all (invalid, with
the reason), never a made-up value.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.camera_model import load_camera
from offboard.vision.attitude import AttitudeHistory
from offboard.vision.estimator import Estimator
from sitl_mock.camera_model import load_camera as load_mock_camera
from sitl_mock.geometry import quat_from_euler, quat_integrate
from sitl_mock.render import Renderer, RenderSettings, Scene
from sitl_mock.vehicle import VehicleState
from sitl_mock.world import Sphere
from tests.vision.helpers import (
    ACCEPTANCE_HEIGHTS_M,
    BEARING_TARGET_NED_M,
    FRAME_DT_S,
    bearing_error_deg,
    bearing_sequence,
    fly_straight,
    obstacle_sequence,
    relative_w_errors,
    tilted_rotating,
    w_sequence,
)

CAMERAS = ("pinhole-320", "fisheye-320")


@pytest.mark.parametrize("camera", CAMERAS)
@pytest.mark.parametrize("height_m", ACCEPTANCE_HEIGHTS_M)
def test_that_w_has_under_5_percent_median_error_with_rotation_and_tilt(camera, height_m):
    steps = w_sequence(camera, height_m)
    tilts = [math.degrees(math.acos(1 - 2 * (s.state.attitude_q[1] ** 2 + s.state.attitude_q[2] ** 2))) for s in steps]
    assert max(tilts) > 25.0  # the sequence really is tilted
    errors = relative_w_errors(steps)
    assert len(errors) == len(steps) - 1  # every frame after the first has a valid w
    assert float(np.median(errors)) < 0.05, errors


@pytest.mark.parametrize(("camera", "height_m", "radius_m"), [("pinhole-320", 6.0, 1.0), ("fisheye-320", 3.0, 0.5)])
def test_that_a_sphere_under_the_path_does_not_pull_w(camera, height_m, radius_m):
    """A sphere under the middle of a descending, tilted path, its top half the height below the camera at the
    start (44 % at the end): its flow is about twice the ground's, it covers the view's centre, and it is in
    view from the first frame, so no previous fit can keep it out. It must be found as an obstacle, not fitted
    as ground (before the trimmed cold start and the obstacle exclusion: w 29 % off on the pinhole, 7 % on
    the fisheye)."""
    h, n = height_m, 30
    v = np.array([0.1, 0.05, 0.1]) * h
    mid = np.array([0.0, 0.0, -h]) + v * (0.5 * n * FRAME_DT_S)
    sphere = Sphere((float(mid[0]), float(mid[1]), -0.5 * h + radius_m), radius_m)
    steps = fly_straight(camera, (0.0, 0.0, -h), tuple(v), n, tilted_rotating(20.0), obstacles=(sphere,))
    errors = relative_w_errors(steps)
    assert len(errors) == n - 1  # every frame after the first has a valid w
    assert float(np.median(errors)) < 0.05, errors
    assert sum(1 for s in steps[1:] if s.measurements.obstacles) >= 0.8 * (n - 1)  # seen as an obstacle


@pytest.mark.parametrize("camera", CAMERAS)
def test_that_the_target_bearing_is_within_half_a_degree(camera):
    errors = bearing_error_deg(bearing_sequence(camera), BEARING_TARGET_NED_M)
    assert len(errors) >= 12
    assert max(errors) < 0.5, errors


@pytest.mark.parametrize("camera", CAMERAS)
@pytest.mark.parametrize("off_axis_deg", [0.0, 35.0])
def test_that_an_obstacle_near_the_axis_has_ddot_over_d_within_15_percent(camera, off_axis_deg):
    seq = obstacle_sequence(camera, off_axis_deg)
    rel, ids = [], set()
    for s in seq.steps[1:]:
        to_c, truth = seq.truth(s)  # ḋ/d = −v·p/d
        assert len(s.measurements.obstacles) <= 1  # one sphere, one obstacle
        for ob in s.measurements.obstacles:
            assert math.degrees(math.acos(min(1.0, float(np.dot(ob.bearing_ned, to_c))))) < 15.0
            rel.append(ob.ddot_over_d_1_s / truth - 1.0)
            ids.add(ob.obstacle_id)
    assert len(rel) >= 25  # seen in (nearly) every frame
    assert abs(float(np.median(rel))) < 0.15, rel
    assert len(ids) == 1  # one stable id


@pytest.mark.parametrize("camera", CAMERAS)
def test_that_textureless_ground_gives_no_w_and_says_why(camera):
    flat = RenderSettings(ground_contrast_dn=0.0, noise_sigma_dn=1.5)
    steps = fly_straight(camera, (0.0, 0.0, -3.0), (0.5, 0.0, 0.3), 12, tilted_rotating(10.0), settings=flat)
    for s in steps:
        assert s.measurements.w_ned_1_s is None
        assert s.measurements.obstacles == ()
        assert s.diagnostics.status  # a reason, e.g. "3 ground tracks (< 15)"
    assert any("ground" in s.diagnostics.status for s in steps[1:])


def test_that_a_constant_image_gives_no_tracks_and_no_estimate():
    def blank(k, frame):
        return np.full_like(frame, 128)

    steps = fly_straight("pinhole-320", (0.0, 0.0, -3.0), (0.5, 0.0, 0.0), 5, frame_filter=blank)
    assert all(s.measurements.w_ned_1_s is None and s.measurements.target_bearing_ned is None for s in steps)
    assert all(len(s.diagnostics.track_ids) == 0 for s in steps)


def test_that_telemetry_lagging_the_frame_is_bridged_by_the_gyro():
    """The attitude history ends 20 ms before each frame (telemetry lag); the gyro rate carries it to the
    frame's time, and w is still within 5 %."""
    cam = "pinhole-320"
    renderer = Renderer(load_mock_camera(cam), Scene((50.0, 50.0, 0.0)))
    est, hist = Estimator(load_camera(cam)), AttitudeHistory(max_extrapolation_s=0.05)
    rate = (0.4, -0.3, 0.5)  # constant body rate, rad/s: the gyro's reading
    q0 = quat_from_euler(0.2, -0.1, 0.0)
    v, lag = np.array([0.6, -0.3, 0.4]), 0.02
    errors = []
    for k in range(15):
        t = k / 30.0
        q = quat_integrate(q0, rate, t)
        pos = np.array([0.0, 0.0, -4.0]) + v * t
        state = VehicleState(t, tuple(pos), tuple(v), q, rate, 0.0, False)
        hist.add(t - lag, quat_integrate(q0, rate, t - lag), rate)  # the telemetry sample, 20 ms old
        m, _ = est.process(renderer.render(state), t, hist)
        if m.w_ned_1_s is not None:
            w_true = v / state.height_m
            errors.append(float(np.linalg.norm(np.array(m.w_ned_1_s) - w_true) / np.linalg.norm(w_true)))
    assert len(errors) >= 12 and float(np.median(errors)) < 0.05, errors
