"""The lockstep simulator: determinism, each way a flight can end, and the bundled scenarios' acceptance."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import pytest

from offboard.config import load_law
from offboard.measurements import Measurements
from offboard.sim.ideal import NO_NOISE, IdealSource
from offboard.sim.lockstep import SimConfig, fly
from offboard.sim.sweep import source_factory
from sitl_mock.config import ConfigError
from sitl_mock.result import EndReason
from sitl_mock.scenario import load_scenario, load_vehicle_params, parse_scenario, scenario_files

REPO = Path(__file__).resolve().parents[2]
PRODUCT = load_law("product")
PAPER = load_law("paper")


def scenario(**extra):
    doc = {"name": "t", "vehicle": {"position_ned_m": [-6.0, 2.0, -8.0]}, "target": {"position_ned_m": [0, 0, 0]}}
    doc.update(extra)
    return parse_scenario(doc, "t.yaml")


def ideal(noise=NO_NOISE):
    return lambda s: IdealSource(s, noise)


def test_that_a_flight_is_deterministic():
    s = scenario(noise={"bearing_deg": 1.0, "w_relative": 0.05, "seed": 3})
    make = source_factory("ideal")[0]
    a, b = fly(s, PRODUCT, make), fly(s, PRODUCT, make)
    assert a.result == b.result
    assert a.trajectory == b.trajectory


def test_that_a_landing_ends_on_the_ground_near_the_target_softly():
    r = fly(scenario(), PRODUCT, ideal()).result
    assert r.reason is EndReason.LANDED and r.landed and not r.collided
    assert r.touchdown_error_m < 0.05
    assert 0.0 < r.touchdown_vertical_speed_m_s < 0.3
    assert r.min_clearance_m is None


def test_that_flying_into_an_obstacle_without_the_obstacle_terms_is_a_collision():
    s = scenario(vehicle={"position_ned_m": [-8.0, 0.0, -8.0]},
                 obstacles=[{"center_ned_m": [-4.0, 0.5, -4.0], "radius_m": 1.0}])
    # The paper's isotropic law flies a straight line from rest: through the sphere.
    blind = replace(PAPER, gains=replace(PAPER.gains, use_damping=False, use_repulsion=False))
    r = fly(s, blind, ideal()).result
    assert r.reason is EndReason.COLLIDED and r.collided and not r.landed
    assert r.min_clearance_m < 0.0
    # With the paper's obstacle terms the same start slides around it and lands clear. (Dead on the line the
    # symmetric start keeps it on the unstable equilibrium's line: see docs/law.md.)
    r2 = fly(s, PAPER, ideal()).result
    assert r2.landed and not r2.collided and r2.min_clearance_m > 0.0


def test_that_a_flight_out_of_time_is_timed_out():
    r = fly(scenario(time_limit_s=1.0), PRODUCT, ideal()).result
    assert r.reason is EndReason.TIMED_OUT and not r.landed
    assert r.time_s == pytest.approx(1.0, abs=0.01)


def test_that_wind_beyond_the_tilt_authority_is_reported_as_diverged():
    r = fly(scenario(wind={"velocity_ned_m_s": [40.0, 0.0, 0.0]}), PRODUCT, ideal()).result
    assert r.reason is EndReason.DIVERGED and "from the target" in r.detail


@dataclass
class _NoFlow:
    name: str = "broken"

    def measure(self, state, gyro):
        return Measurements(state.time_s, None, (math.nan, math.nan, math.nan))


def test_that_a_source_that_gives_nan_leaves_the_vehicle_level_and_the_flight_ends_cleanly():
    f = fly(scenario(time_limit_s=3.0), PRODUCT, lambda s: _NoFlow())
    assert f.result.reason is EndReason.TIMED_OUT  # hovered blind, did not crash
    assert {t.mode for t in f.trajectory} == {"blind"}
    hover = load_vehicle_params().hover_thrust
    assert all(t.thrust == pytest.approx(hover) for t in f.trajectory)  # level at hover thrust: a = 0
    start, end = f.trajectory[0], f.trajectory[-1]
    assert math.dist(start.position_ned_m, end.position_ned_m) < 0.01


def test_that_a_vehicle_whose_hover_thrust_does_not_fit_the_law_limits_is_refused_naming_the_key():
    with pytest.raises(ConfigError, match=r"t\.yaml: vehicle_params\.hover_thrust"):
        fly(scenario(vehicle_params={"hover_thrust": 0.96}), PRODUCT, ideal())


def test_that_a_wrong_hover_thrust_belief_makes_a_harder_but_finished_landing():
    s = scenario(vehicle_params={"hover_thrust": 0.6})
    r = fly(s, PRODUCT, ideal(), SimConfig(assumed_hover_thrust=0.5)).result
    r_true = fly(s, PRODUCT, ideal()).result
    assert r.landed and r_true.landed
    assert r.touchdown_vertical_speed_m_s > r_true.touchdown_vertical_speed_m_s


def test_that_scenario_gains_override_the_preset():
    r_default = fly(scenario(), PRODUCT, ideal()).result
    r_slow = fly(scenario(gains={"k_m_s": 0.5}), PRODUCT, ideal()).result
    assert r_slow.time_s > r_default.time_s


@pytest.mark.parametrize("path", scenario_files([REPO / "configs" / "scenarios"]), ids=lambda p: p.stem)
def test_that_every_bundled_scenario_lands_on_target_softly_with_the_product_law_and_noise(path):
    s = load_scenario(path)
    r = fly(s, PRODUCT, lambda sc: IdealSource(sc, sc.noise)).result
    assert r.landed and not r.collided, r
    assert r.touchdown_error_m < 0.05, r
    assert r.touchdown_vertical_speed_m_s < 0.3, r
