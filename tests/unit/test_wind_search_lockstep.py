"""The wind integral and the search on the full vehicle model (lockstep, ideal measurements with a limited field
of view, so that the pad can be out of sight): a wind case that used to drift away lands, a pad out of sight
after the climb is found by the search, and without them the same flights drift or hold."""

from __future__ import annotations

from typing import Any

from offboard.config import load_law
from offboard.sim.lockstep import Flight, SimConfig, fly
from offboard.sim.sweep import source_factory
from sitl_mock.scenario import parse_scenario

WIND = {"velocity_ned_m_s": [3.0, 0.0, 0.0], "gust_amplitude_m_s": 1.0}


def _fly(x_m: float, h_m: float, fov_deg: float, gains: dict[str, Any] | None = None,
         wind: dict[str, Any] | None = None) -> Flight:
    doc: dict[str, Any] = {"name": "wind-search", "vehicle": {"position_ned_m": [x_m, 0.3 * x_m, -h_m]},
                           "target": {"position_ned_m": [0.0, 0.0, 0.0]},
                           "noise": {"field_of_view_deg": fov_deg}, "time_limit_s": 150.0}
    if gains:
        doc["gains"] = gains
    if wind:
        doc["wind"] = wind
    make, rate_hz = source_factory("ideal")
    return fly(parse_scenario(doc, "<test>"), load_law("product"), make,
               SimConfig(measurement_rate_hz=rate_hz, record_every_s=1.0))


def _modes(f: Flight) -> list[str]:
    return [s.mode for s in f.trajectory]


def test_that_in_wind_a_vehicle_looking_for_the_pad_no_longer_drifts_away_and_lands():
    # 6 m out, 2 m up, 3 m/s wind with 1 m/s gusts, a 100° field of view: the pad is out of sight at the start,
    # the vehicle climbs and searches for it on the flow alone.
    without = _fly(6.0, 2.0, 100.0, {"k_i_m_s2": 0.0}, WIND)
    assert without.result.reason.value == "diverged"  # blown 50 m past the start before it saw the pad
    f = _fly(6.0, 2.0, 100.0, None, WIND)
    r = f.result
    assert r.landed and not r.collided, r
    assert r.touchdown_error_m < 0.10 and abs(r.touchdown_vertical_speed_m_s) < 0.3
    # While it looked for the pad it stayed within a few metres of where it started (the square's legs
    # included), instead of running downwind.
    first_track = _modes(f).index("track")
    north = [s.position_ned_m[0] for s in f.trajectory[:first_track]]
    assert max(north) < 6.0 + 25.0, max(north)


def test_that_a_pad_out_of_sight_after_the_climb_is_found_by_the_search_and_landed_on():
    # 12 m out, 2 m up, an 80° field of view: the climb (to ≈ 11 m) does not bring the pad into view.
    held = _fly(12.0, 2.0, 80.0, {"search": "none"})
    assert held.result.reason.value == "timed_out" and set(_modes(held)) == {"acquire", "hold"}
    f = _fly(12.0, 2.0, 80.0)
    r = f.result
    assert r.landed and not r.collided, r
    assert r.touchdown_error_m < 0.10 and abs(r.touchdown_vertical_speed_m_s) < 0.3
    modes = _modes(f)
    assert modes.index("search") < modes.index("track")
    assert set(modes[modes.index("search"):modes.index("track")]) == {"search"}


def test_that_a_search_that_finds_nothing_gives_up_to_a_hold_within_its_budget():
    # A 20° field of view from 2 m up, 12 m out: nothing is found; the search lasts search_s, then the law holds.
    f = _fly(12.0, 2.0, 20.0, {"search_s": 20.0, "acquire_climb_s": 5.0})
    assert f.result.reason.value == "timed_out" and not f.result.collided
    modes = _modes(f)
    searched = modes.count("search")
    assert 18 <= searched <= 22, searched  # samples once a second
    assert modes[-1] == "hold" and "track" not in modes
