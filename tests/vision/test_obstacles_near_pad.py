"""A sphere standing beside the cross-4m pad, on rendered frames of regression-0160's approach.

The geometry is the regression campaign's scenario 160 (configs/campaigns/regression.yaml, seed 1): the pad,
the sphere beside it (its top 2.85 m up, 1.8 m from the pad's centre, over the board's edge), the ground
texture and pixel noise; the path is the flight's own from t = 2.4 s (6.9 m up, 4.4 m from the sphere) at
its mean velocity over the next 1.3 s, the last stretch before it clipped the sphere's top. On main the
estimator reported no obstacle in any frame of that flight: the pad's marker corners took every corner the
tracker allotted to that part of the image, none fell on the sphere (offboard/vision/obstacles.py,
Prospector).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.vision.estimator import EstimatorConfig
from offboard.vision.obstacles import ObstacleConfig
from sitl_mock.pad_layout import load_pad_layout
from sitl_mock.render import RenderSettings, ScenePad
from sitl_mock.world import Sphere
from tests.vision.helpers import Step, fly_straight

PAD_NED_M = (9.4394, -9.7148, 0.0)
NEAR_PAD = Sphere((8.1269, -8.5168, -2.1378), 0.7141)
LINE_OF_SIGHT = Sphere((12.7995, -11.1547, -5.6031), 0.5041)  # behind the vehicle by then
START_NED_M = (10.282, -9.957, -6.884)
VELOCITY_NED_M_S = (-1.725, 0.646, 1.919)
YAW_RAD = math.radians(-47.8)
FRAMES = 40


def _approach(config: EstimatorConfig | None = None) -> list[Step]:
    return fly_straight("fisheye-320", START_NED_M, VELOCITY_NED_M_S, FRAMES, lambda t: (0.0, 0.0, YAW_RAD),
                        target_ned_m=PAD_NED_M, obstacles=(NEAR_PAD, LINE_OF_SIGHT),
                        settings=RenderSettings(marker_size_m=4.0, noise_sigma_dn=1.7646, seed=66590),
                        config=config, pads=(ScenePad(PAD_NED_M, load_pad_layout("cross-4m")),))


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(min(1.0, float(a @ b) / float(np.linalg.norm(a) * np.linalg.norm(b)))))


@pytest.fixture(scope="module")
def approach() -> list[Step]:
    return _approach()


def test_that_the_sphere_beside_the_pad_is_reported_with_its_bearing_as_the_vehicle_closes_on_it(approach):
    reported = []
    for step in approach[FRAMES // 2:]:  # 3.3 m to 2.2 m from the sphere's surface
        to_c = np.array(NEAR_PAD.center_ned_m) - np.array(step.state.position_ned_m)
        beta_deg = math.degrees(math.asin(NEAR_PAD.radius_m / float(np.linalg.norm(to_c))))
        on = [o for o in step.measurements.obstacles if _angle_deg(np.array(o.bearing_ned), to_c) < beta_deg]
        if on:
            reported.append((_angle_deg(np.array(on[0].bearing_ned), to_c) / beta_deg, on[0].ddot_over_d_1_s))
    assert len(reported) >= FRAMES // 4, f"reported in {len(reported)} of {FRAMES - FRAMES // 2} frames"
    errors = sorted(e for e, _ in reported)  # the centre's bearing error over the sphere's angular radius
    assert errors[len(errors) // 2] < 0.5 and errors[-1] < 1.0, errors  # on the disc, median within half
    rates = sorted(r for _, r in reported)
    assert rates[len(rates) // 2] < -0.2, rates  # closing: ḋ/d < 0 (truth about −0.6 /s)


def test_that_nothing_but_the_spheres_is_reported(approach):
    for step in approach:
        pos = np.array(step.state.position_ned_m)
        for ob in step.measurements.obstacles:
            b = np.array(ob.bearing_ned)
            near = []
            for s in (NEAR_PAD, LINE_OF_SIGHT):
                to_c = np.array(s.center_ned_m) - pos
                near.append(_angle_deg(b, to_c) < 2.0 * math.degrees(math.asin(s.radius_m / np.linalg.norm(to_c))))
            assert any(near), (step.state.time_s, ob)


def test_that_without_prospecting_the_pad_s_corners_leave_the_sphere_unseen():
    """The defect this guards against, kept measurable: the tracker's grid alone puts no corner on the sphere."""
    off = EstimatorConfig(obstacles=ObstacleConfig(prospect_tiles=0))
    steps = _approach(off)
    assert all(len(s.measurements.obstacles) == 0 for s in steps[FRAMES // 2:])
