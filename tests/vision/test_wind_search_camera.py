"""Camera mode (rendered frames, the vision estimator): two starts of the off-nominal check (tools/robustness.py)
that failed before the wind integral and the search — one blown 57 m downwind before it decoded the pad, one
that never decoded it and held — now land."""

from __future__ import annotations

from typing import Any

import pytest

from offboard.config import load_law
from offboard.sim.camera_source import CAMERA_RATE_HZ, make_camera_source
from offboard.sim.lockstep import Flight, SimConfig, fly
from sitl_mock.scenario import parse_scenario

pytestmark = pytest.mark.slow


def _fly(x_m: float, h_m: float, extra: dict[str, Any]) -> Flight:
    doc: dict[str, Any] = {"name": "r", "vehicle": {"position_ned_m": [x_m, 0.3 * x_m, -h_m]},
                           "target": {"position_ned_m": [0.0, 0.0, 0.0]}, "time_limit_s": 180.0}
    doc.update(extra)
    return fly(parse_scenario(doc, "<robustness>"), load_law("product"), make_camera_source,
               SimConfig(measurement_rate_hz=CAMERA_RATE_HZ, record_every_s=1.0))


def test_that_in_wind_a_low_start_no_longer_drifts_downwind_before_it_decodes_the_pad():
    f = _fly(6.0, 2.0, {"wind": {"velocity_ned_m_s": [3.0, 0.0, 0.0], "gust_amplitude_m_s": 1.0}})
    r = f.result
    assert r.landed and not r.collided, r
    assert r.touchdown_error_m < 0.10 and abs(r.touchdown_vertical_speed_m_s) < 0.3


def test_that_a_pad_never_decoded_in_the_climb_is_found_by_the_search():
    f = _fly(12.0, 2.0, {"vehicle_params": {"drag_n_s_m": 1.0}})
    r = f.result
    assert r.landed and not r.collided, r
    assert r.touchdown_error_m < 0.10 and abs(r.touchdown_vertical_speed_m_s) < 0.3
    modes = [s.mode for s in f.trajectory]
    assert "search" in modes and modes.index("search") < modes.index("track")
