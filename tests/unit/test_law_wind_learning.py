"""Where the law's wind integral learns (offboard/law.py): across the search's leg, while tracking at its own gain,
and never along an obstacle's bearing; and, on a toy vehicle with drag in a steady wind, that this holds the
search's ground and takes the wind's lag out of the final approach."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from offboard.config import load_law
from offboard.law import (
    SEARCH_TURN_SETTLE_S,
    LandingLaw,
    LawGains,
    LawMode,
    Search,
    UnseenTarget,
    search_leg_length_h,
)
from offboard.measurements import Measurements, ObstacleMeasurement

RATE_HZ = 50.0


def law(**kw: object) -> LandingLaw:
    base: dict = {"k_m_s": 2.0, "k_i_m_s2": 1.0, "k_i_track_m_s2": 0.0, "integral_max_m_s2": 3.0,
                  "integral_error_max_1_s": 0.5, "integral_settle_s": 1.0, "search": Search.EXPANDING_SQUARE,
                  "search_speed_1_s": 0.5, "search_leg_h": 100.0, "search_s": 1000.0}
    base.update(kw)
    return LandingLaw(LawGains(**base))


def feed(lw: LandingLaw, t0: float, seconds: float, bearing, w, obstacles=(), freeze: bool = False) -> float:
    n = round(seconds * RATE_HZ)
    for i in range(n):
        lw.step(Measurements(t0 + i / RATE_HZ, bearing, w, obstacles), freeze_integral=freeze)
    return t0 + n / RATE_HZ


# -- the search -----------------------------------------------------------------------------------------------


def test_that_searching_the_integral_learns_the_drift_across_the_leg_and_not_the_lag_along_it():
    lw = law()
    # First leg north at w → 0.5 /s; the vehicle makes only 0.1 /s along it (its drag) and drifts east at 0.2 /s.
    w = (0.1, 0.2, 0.0)
    t = feed(lw, 0.0, 1.0, None, w)
    assert lw.integral_ned_m_s2 == (0.0, 0.0, 0.0)  # the mode change's settle time
    assert lw.step(Measurements(t, None, w)).mode is LawMode.SEARCH
    feed(lw, t + 1.0 / RATE_HZ, 2.0 - 1.0 / RATE_HZ, None, w)
    ix, iy, iz = lw.integral_ned_m_s2
    assert iy == pytest.approx(-1.0 * 0.2 * 2.0, rel=0.03)  # pushes west, against the drift
    assert ix == pytest.approx(0.0, abs=1e-12) and iz == 0.0  # the leg's own lag is not learned


def test_that_after_a_turn_of_the_search_the_integral_holds_for_the_turn_settle_time():
    lw = law(search_leg_h=1.0, integral_settle_s=0.5)
    # Fly the first leg (north, 1 height at 0.5 /s: 2 s) exactly, drifting east at 0.1 /s.
    t = feed(lw, 0.0, 2.0, None, (0.5, 0.1, 0.0))
    learned = lw.integral_ned_m_s2
    assert learned[1] < 0.0 and learned[0] == pytest.approx(0.0, abs=1e-12)
    # Turned east; the vehicle still runs north at first (its last leg), which is across the new leg: held.
    t = feed(lw, t, SEARCH_TURN_SETTLE_S - 0.1, None, (0.3, 0.0, 0.0))
    assert lw.integral_ned_m_s2 == learned
    feed(lw, t, 1.0, None, (0.3, 0.0, 0.0))
    assert lw.integral_ned_m_s2[0] < learned[0] - 0.1  # then it learns again


def test_that_the_search_stays_bounded_and_a_sight_of_the_pad_still_ends_it():
    lw = law(search_leg_h=1.0, search_s=20.0)
    t = feed(lw, 0.0, 25.0, None, (0.0, 0.0, 0.0))
    assert lw.search_time_s == pytest.approx(20.0, abs=0.05)
    assert lw.step(Measurements(t, None, (0.0, 0.0, 0.0))).mode is LawMode.HOLD
    assert lw.step(Measurements(t + 0.02, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0))).mode is LawMode.TRACK
    assert search_leg_length_h(lw.gains, 0) == 1.0


# -- tracking ---------------------------------------------------------------------------------------------------


B_OFF = (0.1, 0.0, math.sqrt(1.0 - 0.01))  # the pad 5.7° north of straight below


def test_that_tracking_the_integral_is_held_at_zero_gain_and_learns_at_k_i_track():
    held = law(k_i_track_m_s2=0.0)
    feed(held, 0.0, 3.0, B_OFF, (0.0, 0.0, 0.1))
    assert held.integral_ned_m_s2 == (0.0, 0.0, 0.0)
    lw = law(k_i_track_m_s2=0.4, lambda_xy_1_s=2.5)
    t = feed(lw, 0.0, 1.0, B_OFF, (0.0, 0.0, 0.1))  # the settle time
    assert lw.integral_ned_m_s2 == (0.0, 0.0, 0.0)
    feed(lw, t, 2.0, B_OFF, (0.0, 0.0, 0.1))
    # Held still south of the pad by a steady force: e = w − λ b = −0.25 /s northwards, so a_I pushes
    # north (towards the pad) at k_I,track · 0.25 per second; the vertical is not the integral's.
    ix, iy, iz = lw.integral_ned_m_s2
    assert ix == pytest.approx(0.4 * 2.5 * 0.1 * 2.0, rel=0.03)
    assert iy == pytest.approx(0.0, abs=1e-12) and iz == 0.0


def test_that_tracking_the_integral_is_bounded_clamped_and_frozen_when_told():
    lw = law(k_i_track_m_s2=2.0, integral_max_m_s2=0.5, integral_error_max_1_s=0.2)
    t = feed(lw, 0.0, 1.0, B_OFF, (-3.0, 0.0, 0.1))
    t = feed(lw, t, 0.5, B_OFF, (-3.0, 0.0, 0.1))
    assert lw.integral_ned_m_s2[0] == pytest.approx(2.0 * 0.2 * 0.5, rel=0.05)  # the integrand clamped at 0.2 /s
    t = feed(lw, t, 10.0, B_OFF, (-3.0, 0.0, 0.1))
    assert math.hypot(*lw.integral_ned_m_s2) == pytest.approx(0.5)
    lw2 = law(k_i_track_m_s2=2.0)
    t = feed(lw2, 0.0, 1.0, B_OFF, (0.0, 0.0, 0.1))
    feed(lw2, t, 2.0, B_OFF, (0.0, 0.0, 0.1), freeze=True)  # suspected contact, a limited setpoint
    assert lw2.integral_ned_m_s2 == (0.0, 0.0, 0.0)
    feed(lw2, t + 2.0, 1.0, B_OFF, None)  # type: ignore[arg-type]  # blind
    assert lw2.integral_ned_m_s2 == (0.0, 0.0, 0.0)


# -- obstacles --------------------------------------------------------------------------------------------------


def east(i: int = 1) -> ObstacleMeasurement:
    return ObstacleMeasurement(i, (0.0, 0.8, 0.6), 0.0)


def test_that_the_integral_learns_nothing_along_an_obstacle_in_view():
    drift = (0.2, 0.2, 0.0)  # holding, drifting north-east
    lw = law(search=Search.NONE)
    feed(lw, 0.0, 3.0, None, drift, (east(),))
    ix, iy, _ = lw.integral_ned_m_s2
    assert ix == pytest.approx(-1.0 * 0.2 * 2.0, rel=0.03)  # across its bearing: learned
    assert iy == pytest.approx(0.0, abs=1e-12)  # along it (where the obstacle terms push): not
    north = ObstacleMeasurement(2, (0.5, 0.0, 0.866), 0.0)
    lw = law(search=Search.NONE)
    feed(lw, 0.0, 3.0, None, drift, (east(), north))  # two directions: nothing to learn
    assert lw.integral_ned_m_s2 == (0.0, 0.0, 0.0)
    below = ObstacleMeasurement(3, (0.0, 0.0, 1.0), 0.0)
    lw = law(search=Search.NONE)
    feed(lw, 0.0, 3.0, None, drift, (below,))  # straight below: its push is vertical, all learned
    assert lw.integral_ned_m_s2[0] == pytest.approx(lw.integral_ned_m_s2[1]) != 0.0
    lw = law(search=Search.NONE, use_damping=False, use_repulsion=False)
    feed(lw, 0.0, 3.0, None, drift, (east(), north))  # without obstacle terms there is no push to spare
    assert lw.integral_ned_m_s2[0] == pytest.approx(lw.integral_ned_m_s2[1]) != 0.0


# -- closed loop on a toy vehicle: v' = a + c (v_wind - v), the law fed w = v/h and the bearing ----------------------


DRAG_1_S = 0.3  # the default vehicle's 0.3 N/(m/s) on 1 kg
PRODUCT = replace(load_law("product").gains, unseen_target=UnseenTarget.HOLD)  # searches from the start


def toy_search(gains: LawGains, h_m: float = 30.0, wind=(0.0, 3.0), seconds: float = 60.0) -> float:
    """The farthest the vehicle gets from where the search began (m), at a constant height, pad never seen."""
    lw, dt = LandingLaw(gains), 1.0 / RATE_HZ
    x = y = vx = vy = far = 0.0
    for i in range(round(seconds / dt)):
        out = lw.step(Measurements(i * dt, None, (vx / h_m, vy / h_m, 0.0)))
        assert out.mode is LawMode.SEARCH
        ax, ay = out.accel_ned_m_s2[0], out.accel_ned_m_s2[1]
        vx += (ax + DRAG_1_S * (wind[0] - vx)) * dt
        vy += (ay + DRAG_1_S * (wind[1] - vy)) * dt
        x, y = x + vx * dt, y + vy * dt
        far = max(far, math.hypot(x, y))
    return far


def toy_landing(gains: LawGains, wind=(3.0, 0.0), start=(2.0, 1.0, 8.0)) -> float:
    """The touchdown's horizontal error (m) of a landing from ``start`` (north, east, height) on the pad at 0."""
    lw, dt = LandingLaw(gains), 1.0 / RATE_HZ
    (x, y, h), (vx, vy, vz), t = start, (0.0, 0.0, 0.0), 0.0
    while h > 0.15:
        n = math.sqrt(x * x + y * y + h * h)
        a = lw.step(Measurements(t, (-x / n, -y / n, h / n), (vx / h, vy / h, vz / h))).accel_ned_m_s2
        vx += (a[0] + DRAG_1_S * (wind[0] - vx)) * dt
        vy += (a[1] + DRAG_1_S * (wind[1] - vy)) * dt
        vz += (a[2] - DRAG_1_S * vz) * dt
        x, y, h, t = x + vx * dt, y + vy * dt, h - vz * dt, t + dt
        assert t < 60.0
    return math.hypot(x, y)


def test_that_in_a_steady_wind_the_search_holds_its_ground():
    assert PRODUCT.k_i_m_s2 > 0.0
    # 30 m up in 3 m/s: the flow's hold alone (stiffness k/h) lets the wind's drag carry the vehicle away;
    # the integral learnt across the legs keeps the square near where it began (its legs are ~15-30 m).
    assert toy_search(replace(PRODUCT, k_i_m_s2=0.0)) > 100.0
    assert toy_search(PRODUCT) < 40.0


def test_that_in_a_steady_wind_the_final_approach_does_not_lag_the_pad():
    assert PRODUCT.k_i_track_m_s2 > 0.0
    held = toy_landing(replace(PRODUCT, k_i_track_m_s2=0.0))
    learnt = toy_landing(PRODUCT)
    assert held > 0.03  # the lag: the wind's drag balanced by the bearing term, h d / (k λ) at touchdown
    assert learnt < held / 2.0
    assert toy_landing(PRODUCT, wind=(0.0, 0.0)) < 0.005  # and in still air it lands on the point
