"""What the estimator reports when vision fails, and what the law then does (the whole chain, issue 4 §6).

Policy under test (offboard/vision/estimator.py): a frame gap restarts the tracks (no w on that frame); no
attitude for the frame → nothing; marker lost → the bearing is moved by the ground flow for propagate_s,
held for hold_s without flow, then None; too little texture → no w. The law: no w → BLIND (level, hover
thrust), no target → HOLD (brake on the flow) or DESCEND per preset.
"""

from __future__ import annotations

import numpy as np
import pytest

from offboard.camera_model import load_camera
from offboard.law import LandingLaw, LawGains, LawMode, LostTarget
from offboard.measurements import Measurements
from offboard.vision.attitude import AttitudeHistory
from offboard.vision.estimator import Estimator, EstimatorConfig
from offboard.vision.target import TargetConfig, TargetSource, TargetTracker
from sitl_mock.render import RenderSettings
from tests.vision.helpers import fly_straight, tilted_rotating


def test_that_a_frame_gap_restarts_the_tracks_and_skips_w_for_one_frame():
    # A 0.5 s hole in the stream after frame 5 (frames lost on the link).
    steps = fly_straight("pinhole-320", (0.0, 0.0, -3.0), (0.4, 0.1, 0.2), 9,
                         stamp=lambda k, t: t + (0.5 if k > 5 else 0.0))
    assert steps[5].measurements.w_ned_1_s is not None
    assert steps[6].measurements.w_ned_1_s is None and "frame gap" in steps[6].diagnostics.status
    assert steps[7].measurements.w_ned_1_s is not None  # re-acquired on the next frame


def test_that_without_attitude_for_the_frame_nothing_is_reported():
    est = Estimator(load_camera("pinhole-320"))
    m, d = est.process(np.full((240, 320), 100, np.uint8), 5.0, AttitudeHistory())
    assert m == Measurements(5.0, None, None) and "attitude" in d.status


def test_that_a_frame_of_the_wrong_size_is_refused():
    est = Estimator(load_camera("pinhole-320"))
    h = AttitudeHistory()
    h.add(0.0, (1.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="camera model"):
        est.process(np.zeros((10, 10), np.uint8), 0.0, h)


def test_that_a_lost_target_is_propagated_by_the_flow_then_dropped():
    tr = TargetTracker(hold_s=0.2, propagate_s=1.0, propagate_max_s=1.0)
    b0 = np.array([0.0, 0.6, 0.8])
    assert tr.update(0.0, b0, None)[1] is TargetSource.DETECTED
    u = np.array([0.0, 0.03, 0.0])  # moving east by 3 % of the height per frame
    b, src, _ = tr.update(0.1, None, u)
    assert src is TargetSource.PROPAGATED
    assert np.allclose(b / b[2], b0 / b0[2] - u)  # the ground-point bearing model
    assert tr.update(0.5, None, u)[1] is TargetSource.PROPAGATED
    assert tr.update(1.2, None, u)[1] is TargetSource.NONE  # beyond propagate_s


def test_that_without_flow_a_lost_target_is_held_only_briefly():
    tr = TargetTracker(hold_s=0.2, propagate_s=5.0)
    tr.update(0.0, np.array([0.0, 0.0, 1.0]), None)
    assert tr.update(0.1, None, None)[1] is TargetSource.HELD
    assert tr.update(0.35, None, None)[1] is TargetSource.NONE


def test_that_a_target_leaving_the_view_is_carried_then_lost_in_a_rendered_sequence():
    # Target 1.2 m east at 2 m height, flying west: it leaves the pinhole's view after a few frames.
    cfg = EstimatorConfig(target=TargetConfig(propagate_s=0.3, propagate_max_s=0.3))
    steps = fly_straight("pinhole-320", (0.0, 0.0, -2.0), (0.0, -2.0, 0.0), 30, target_ned_m=(0.0, 1.2, 0.0),
                         config=cfg)
    sources = [s.diagnostics.target_source for s in steps]
    assert sources[0] is TargetSource.DETECTED
    assert TargetSource.PROPAGATED in sources
    assert sources[-1] is TargetSource.NONE and steps[-1].measurements.target_bearing_ned is None
    assert steps[-1].measurements.w_ned_1_s is not None  # the flow is still there: the law can hold


def test_that_the_law_goes_blind_on_textureless_ground_and_holds_without_target():
    flat = RenderSettings(ground_contrast_dn=0.0)
    steps = fly_straight("fisheye-320", (0.0, 0.0, -3.0), (0.3, 0.0, 0.2), 6, tilted_rotating(5.0), settings=flat,
                         target_ned_m=(30.0, 0.0, 0.0))
    law = LandingLaw(LawGains())
    modes = [law.step(s.measurements).mode for s in steps]
    assert modes == [LawMode.BLIND] * len(steps)
    # Textured ground, target far out of view: w valid, no bearing → HOLD or DESCEND as configured.
    steps = fly_straight("pinhole-320", (0.0, 0.0, -3.0), (0.3, 0.0, 0.2), 4, target_ned_m=(30.0, 0.0, 0.0))
    assert LandingLaw(LawGains()).step(steps[-1].measurements).mode is LawMode.HOLD
    descend = LandingLaw(LawGains(lost_target=LostTarget.DESCEND))
    assert descend.step(steps[-1].measurements).mode is LawMode.DESCEND


def test_that_dead_reckoning_lasts_as_long_as_its_error_budget_not_a_fixed_time():
    # Straight down over the target: no drift to accumulate, carried far past propagate_s (20 s at 30 Hz).
    tr = TargetTracker(propagate_s=1.0, propagate_max_s=60.0)
    tr.update(0.0, np.array([0.0, 0.0, 1.0]), None)
    down = np.array([0.0, 0.0, 0.002])  # descending 0.2 % of the height per frame
    for k in range(1, 600):
        b, src, _ = tr.update(k / 30.0, None, down)
        assert src is TargetSource.PROPAGATED and np.allclose(b, (0.0, 0.0, 1.0))
    assert tr.error < 1e-9
    # Sideways at 3 % of the height per frame: E grows by ε·0.03 a frame and, past propagate_s, the bearing
    # is dropped once E passes max_error (0.3 / (0.05 · 0.03) = 200 frames here), long before the backstop.
    tr = TargetTracker(propagate_s=1.0, propagate_max_s=60.0, flow_error=0.05, max_error=0.3)
    tr.update(0.0, np.array([0.0, 0.6, 0.8]), None)
    side = np.array([0.0, 0.03, 0.0])
    sources = [tr.update(k / 30.0, None, side)[1] for k in range(1, 260)]
    first_none = sources.index(TargetSource.NONE)
    assert 195 <= first_none <= 205, first_none
    assert set(sources[:first_none]) == {TargetSource.PROPAGATED}
    # Descending multiplies the error in units of the height: the same budget goes faster going down.
    tr = TargetTracker(propagate_s=1.0, propagate_max_s=60.0, flow_error=0.05, max_error=0.3)
    tr.update(0.0, np.array([0.0, 0.6, 0.8]), None)
    sources = [tr.update(k / 30.0, None, side + down)[1] for k in range(1, 260)]
    assert sources.index(TargetSource.NONE) < first_none


def test_that_within_propagate_s_the_bearing_is_carried_whatever_the_budget_says():
    tr = TargetTracker(propagate_s=2.0, propagate_max_s=60.0, flow_error=0.05, max_error=0.01)
    tr.update(0.0, np.array([0.0, 0.6, 0.8]), None)
    side = np.array([0.0, 0.03, 0.0])
    sources = [tr.update(k / 30.0, None, side)[1] for k in range(1, 90)]
    assert sources[:59] == [TargetSource.PROPAGATED] * 59  # up to 2 s
    assert sources[61:] == [TargetSource.NONE] * len(sources[61:])  # then the exhausted budget drops it
