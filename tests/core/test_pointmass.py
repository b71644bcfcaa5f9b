"""The ideal point-mass model (offboard.sim.pointmass) and the paper-figure scenario files."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from offboard.config import config_dir, load_law
from offboard.law import LandingLaw, LawGains, acceleration
from offboard.measurements import Measurements, ObstacleMeasurement
from offboard.sim.pointmass import CONTACT_TOLERANCE_M, PointMassConfig, PointMassEnd, fly_scenario, simulate
from sitl_mock.scenario import load_scenario
from sitl_mock.world import Sphere
from tests.core._theory import CFG, random_starts

PAPER = load_law("paper").gains
PRODUCT = load_law("product").gains
GEAR = PointMassConfig(gear_height_m=0.15, record_every_s=None, time_limit_s=300.0)
SCENARIOS = config_dir() / "scenarios"
CLUTTERED = config_dir() / "ideal" / "cluttered"


def test_that_the_pure_acceleration_is_what_the_stateful_law_commands():
    law = LandingLaw(PAPER)
    gammas: dict[int, float] = {}
    last: dict[int, tuple[float, float]] = {}
    for i in range(20):
        t = 0.02 * i
        rate = -0.3 - 0.01 * i
        m = Measurements(t, (0.6, 0.0, 0.8), (0.1, 0.0, 0.2 + 0.01 * i),
                         (ObstacleMeasurement(7, (0.0, 1.0, 0.0), rate),))
        if 7 in last:
            t0, r0 = last[7]
            gammas[7] = gammas.get(7, 0.0) + 0.5 * (r0 + rate) * (t - t0)
        last[7] = (t, rate)
        assert law.step(m) == acceleration(PAPER, m, gammas)
    assert gammas[7] < 0.0  # the repulsion took part


@pytest.mark.parametrize(("start", "speed"), [((0.0, 0.0, -5.0), 0.492), ((0.0, 0.0, -18.0), 1.942)])
def test_that_the_papers_gains_touch_down_hard_from_rest_above_the_target(start, speed):
    f = simulate(PAPER, start, config=GEAR)
    assert f.end is PointMassEnd.TOUCHDOWN
    assert f.touchdown_error_m == pytest.approx(0.0, abs=1e-9)
    assert f.touchdown_speed_m_s == pytest.approx(speed, abs=2e-3)
    assert f.touchdown_vertical_speed_m_s == pytest.approx(speed, abs=2e-3)


def test_that_the_papers_straight_approach_lands_short_by_the_gear_height_over_the_slope():
    f = simulate(PAPER, (-10.0, 0.0, -2.0), config=GEAR)
    assert f.end is PointMassEnd.TOUCHDOWN
    assert f.touchdown_error_m == pytest.approx(0.15 * 10.0 / 2.0, rel=1e-3)  # h_gear / tan θ, θ = atan(2/10)
    assert f.final.position_ned_m[0] < 0.0  # short, on the start's side


@pytest.mark.parametrize("start", [(0.0, 0.0, -5.0), (0.0, 0.0, -18.0), (-10.0, 0.0, -2.0), (12.0, 5.0, -15.0)])
def test_that_the_product_gains_touch_down_softly_on_the_point(start):
    f = simulate(PRODUCT, start, config=GEAR)
    assert f.end is PointMassEnd.TOUCHDOWN
    assert f.touchdown_error_m is not None and f.touchdown_error_m < 0.03
    assert f.touchdown_speed_m_s is not None and f.touchdown_speed_m_s < 0.2


@pytest.mark.parametrize("gains", [PAPER, PRODUCT], ids=["paper", "product"])
def test_that_the_theorem_tests_step_agrees_with_a_fine_step(gains):
    fine = replace(CFG, step_fraction=0.05, motion_fraction=0.02, max_step_s=0.05)
    for p, v in random_starts(8, 99):
        a = simulate(gains, p, v, config=replace(CFG, gear_height_m=0.01 * -p[2]))
        b = simulate(gains, p, v, config=replace(fine, gear_height_m=0.01 * -p[2]))
        assert a.end is b.end is PointMassEnd.TOUCHDOWN
        assert a.time_s == pytest.approx(b.time_s, rel=1e-2)
        assert math.dist(a.final.position_ned_m, b.final.position_ned_m) <= 1e-2 * math.hypot(*p)
        assert a.touchdown_speed_m_s == pytest.approx(b.touchdown_speed_m_s, rel=1e-2)


def test_that_a_flight_is_deterministic():
    sc = load_scenario(SCENARIOS / "fig2" / "fig2-start1.yaml")
    a = fly_scenario(sc, load_law("paper"), GEAR)
    b = fly_scenario(sc, load_law("paper"), GEAR)
    assert a == b


def test_that_a_sphere_in_the_way_is_hit_without_the_damping_term():
    # The repulsion alone (k_R = 0.1 ≪ k) is too weak to stop a vehicle flying at a sphere: the collision is
    # detected and ends the flight (the paper: most of the avoidance is u_D's).
    sphere = Sphere((-5.0, 0.0, -4.0), 1.2)
    f = simulate(replace(PAPER, use_damping=False), (-10.0, 0.5, -8.0), obstacles=[sphere], config=GEAR)
    assert f.end is PointMassEnd.COLLIDED
    assert f.min_clearance_m is not None and f.min_clearance_m <= CONTACT_TOLERANCE_M
    g = simulate(PAPER, (-10.0, 0.5, -8.0), obstacles=[sphere], config=GEAR)
    assert g.end is PointMassEnd.TOUCHDOWN and g.min_clearance_m is not None and g.min_clearance_m > 0.0


def test_that_bad_input_is_refused_with_a_named_parameter():
    with pytest.raises(ValueError, match="start height"):
        simulate(PAPER, (0.0, 0.0, 0.5))
    with pytest.raises(ValueError, match="step_fraction"):
        simulate(PAPER, (0.0, 0.0, -5.0), config=PointMassConfig(step_fraction=3.0))
    with pytest.raises(ValueError, match="k_m_s"):
        simulate(LawGains(k_m_s=float("nan")), (0.0, 0.0, -5.0))


def test_that_the_time_limit_ends_a_flight():
    f = simulate(PAPER, (-10.0, 0.0, -2.0), config=replace(GEAR, time_limit_s=1.0))
    assert f.end is PointMassEnd.TIME_LIMIT and f.time_s == pytest.approx(1.0)


# --- the figure scenario files ----------------------------------------------------------------------------


def _files(fig: str) -> list:
    return sorted((CLUTTERED if fig == "cluttered" else SCENARIOS / fig).glob("*.yaml"))


def test_that_fig1_spans_the_x_h_plane_at_rest_and_with_the_captions_v2():
    scs = [load_scenario(p) for p in _files("fig1")]
    rest = {(s.start.position_ned_m) for s in scs if s.start.velocity_ned_m_s == (0.0, 0.0, 0.0)}
    moving = {(s.start.position_ned_m) for s in scs if s.start.velocity_ned_m_s == (-1.0, 0.0, 1.0)}
    assert len(rest) >= 8 and rest == moving and len(scs) == len(rest) + len(moving)
    xs = {p[0] for p in rest}
    hs = {-p[2] for p in rest}
    assert min(xs) < 0.0 < max(xs) and min(hs) <= 3.0 and max(hs) >= 12.0
    assert all(not s.obstacles and p[1] == 0.0 for s in scs for p in [s.start.position_ned_m])


def _segment_gap(start: tuple[float, float, float], sphere: Sphere) -> float:
    p, c = np.array(start), np.array(sphere.center_ned_m)
    t = float(np.clip(np.dot(c, p) / np.dot(p, p), 0.0, 1.0))
    return float(np.linalg.norm(c - t * p)) - sphere.radius_m


def test_that_fig2_puts_a_sphere_near_each_straight_path_and_keeps_the_final_descent_free():
    files = _files("fig2")
    assert 5 <= len(files) <= 8
    for path in files:
        s = load_scenario(path)
        assert 3 <= len(s.obstacles) <= 5
        p = s.start.position_ned_m
        assert math.hypot(p[0], p[1]) <= 15.0 and -p[2] <= 15.0
        assert min(_segment_gap(p, o) for o in s.obstacles) < 0.5, path.name  # the straight line is blocked
        for o in s.obstacles:
            c = o.center_ned_m
            assert -c[2] - o.radius_m > 1.0  # clear of the ground
            assert math.hypot(c[0], c[1]) - o.radius_m >= 2.0  # not over the target


def test_that_cluttered_puts_a_sphere_on_each_flown_path_and_none_before_the_pad():
    # Spheres on the product law's own path (fig. 2's lie on the straight lines, which the product law's
    # bowed path clears by metres), none between any start and the pad (its 4 m printed square): the paper
    # assumes the landing point visible at all times (section 2).
    files = _files("cluttered")
    assert len(files) == 6
    free_law = replace(PRODUCT, use_damping=False, use_repulsion=False)
    for path in files:
        s = load_scenario(path)
        p = np.array(s.start.position_ned_m)
        for o in s.obstacles:
            c = np.array(o.center_ned_m)
            assert -c[2] - o.radius_m > 0.5 and math.hypot(c[0], c[1]) - o.radius_m >= 2.0
            for corner in ((2.0, 2.0), (2.0, -2.0), (-2.0, -2.0), (-2.0, 2.0), (0.0, 0.0)):
                q = np.array((*corner, 0.0))
                t = float(np.clip(np.dot(c - p, q - p) / np.dot(q - p, q - p), 0.0, 1.0))
                assert np.linalg.norm(p + t * (q - p) - c) - o.radius_m >= 0.3, (path.name, o)
        f = simulate(free_law, s.start.position_ned_m, s.start.velocity_ned_m_s, obstacles=list(s.obstacles),
                     config=replace(GEAR, vehicle_radius_m=s.vehicle.radius_m))
        assert f.end is PointMassEnd.COLLIDED, path.name
