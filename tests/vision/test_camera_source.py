"""The ``camera`` measurement source in the lockstep simulator: deterministic, and it lands."""

from __future__ import annotations

import dataclasses
import math

from offboard.config import load_law
from offboard.law import Search, UnseenTarget
from offboard.sim.camera_source import CAMERA_RATE_HZ, camera_section, make_camera_source
from offboard.sim.lockstep import SimConfig, fly
from sitl_mock.scenario import parse_scenario
from sitl_mock.vehicle import VehicleState


def _scenario(**over):
    doc = {"name": "cam", "vehicle": {"position_ned_m": [-2.0, 1.0, -5.0]}, "target": {"position_ned_m": [0, 0, 0]}}
    doc.update(over)
    return parse_scenario(doc, "test.yaml")


def test_that_the_camera_section_defaults_to_the_fisheye_and_merges_render_keys():
    s = _scenario(camera={"render": {"noise_sigma_dn": 1.0}})
    sec = camera_section(s)
    assert sec["file"] == "fisheye-320"
    assert sec["render"] == {"marker_size_m": 4.0, "noise_sigma_dn": 1.0}
    assert camera_section(_scenario(camera={"file": "pinhole-320"}))["file"] == "pinhole-320"


def test_that_the_source_is_deterministic():
    s = _scenario()
    states = [VehicleState(k / 30, (-2.0 + 0.02 * k, 1.0, -5.0 + 0.01 * k), (0.6, 0.0, 0.3),
                           (math.cos(0.01 * k), 0.0, math.sin(0.01 * k), 0.0), (0.0, 0.6, 0.0), 9.8, False)
              for k in range(8)]
    a, b = make_camera_source(s), make_camera_source(s)
    ra = [a.measure(st, (0.0, 0.6, 0.0)) for st in states]
    rb = [b.measure(st, (0.0, 0.6, 0.0)) for st in states]
    assert ra == rb
    assert ra[-1].w_ned_1_s is not None and ra[-1].target_bearing_ned is not None


def test_that_a_short_camera_landing_touches_down_on_the_point_softly():
    # The loop wired end to end (renderer → estimator → law → vehicle). The acceptance statistics are the
    # camera sweep's (offboard sweep configs/scenarios --measurements camera); this one start does not claim
    # to cover them.
    s = dataclasses.replace(_scenario(), time_limit_s=20.0)
    flight = fly(s, load_law("product"), make_camera_source,
                 SimConfig(measurement_rate_hz=CAMERA_RATE_HZ, record_every_s=None))
    r = flight.result
    assert r.landed and not r.collided, r
    assert r.touchdown_error_m < 0.10 and abs(r.touchdown_vertical_speed_m_s) < 0.3
    assert r.measurements == "camera"



def _hidden_pad():
    # A sphere on the line of sight hides the pad from the start; it shows above ~10 m.
    return _scenario(vehicle={"position_ned_m": [-6.0, 0.3, -5.0]}, time_limit_s=40.0,
                     obstacles=[{"center_ned_m": [-3.0, 0.15, -2.5], "radius_m": 0.6}])


def test_that_a_pad_hidden_at_the_start_is_found_by_the_acquisition_climb_and_landed_on():
    flight = fly(_hidden_pad(), load_law("product"), make_camera_source,
                 SimConfig(measurement_rate_hz=CAMERA_RATE_HZ, record_every_s=0.5))
    r = flight.result
    assert r.landed and not r.collided, r
    assert r.touchdown_error_m < 0.10 and abs(r.touchdown_vertical_speed_m_s) < 0.3
    modes = [s.mode for s in flight.trajectory]
    first_track = modes.index("track")
    assert first_track > 4 and set(modes[1:first_track]) == {"acquire"}  # climbed, blind of the pad, first
    climbed_to = -flight.trajectory[first_track].position_ned_m[2]
    assert climbed_to > 7.0, climbed_to


def test_that_without_the_climb_and_the_search_a_hidden_pad_is_waited_for_in_a_hover():
    law = load_law("product")
    law = dataclasses.replace(law, gains=dataclasses.replace(law.gains, unseen_target=UnseenTarget.HOLD,
                                                             search=Search.NONE))
    flight = fly(dataclasses.replace(_hidden_pad(), time_limit_s=10.0), law, make_camera_source,
                 SimConfig(measurement_rate_hz=CAMERA_RATE_HZ, record_every_s=0.5))
    assert flight.result.reason.value == "timed_out" and not flight.result.collided
    assert {s.mode for s in flight.trajectory[1:]} == {"hold"}
    heights = [-s.position_ned_m[2] for s in flight.trajectory]
    assert max(heights) - min(heights) < 0.3  # it holds where it is: no descent towards what it cannot see
