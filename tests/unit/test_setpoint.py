"""From acceleration to attitude and thrust: conventions, limits, and refusal of non-finite input."""

from __future__ import annotations

import math
import random

import pytest

from offboard.setpoint import SetpointError, ThrustLimits, acceleration_to_setpoint, specific_force
from sitl_mock.geometry import body_z_ned

LIM = ThrustLimits()
G = LIM.gravity_m_s2


def test_that_zero_acceleration_is_level_hover_thrust_at_the_requested_yaw():
    sp = acceleration_to_setpoint((0.0, 0.0, 0.0), 45.0, LIM)
    assert (sp.roll_deg, sp.pitch_deg, sp.yaw_deg) == pytest.approx((0.0, 0.0, 45.0), abs=1e-9)
    assert sp.thrust == pytest.approx(LIM.hover_thrust)
    assert not sp.saturated


def test_that_north_acceleration_pitches_nose_down_and_east_rolls_right():
    assert acceleration_to_setpoint((2.0, 0.0, 0.0), 0.0, LIM).pitch_deg < 0.0
    assert acceleration_to_setpoint((0.0, 2.0, 0.0), 0.0, LIM).roll_deg > 0.0


def test_that_the_attitude_produces_the_requested_acceleration_when_unsaturated():
    rng = random.Random(1)
    for _ in range(200):
        a = (rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3))
        yaw = rng.uniform(-180, 180)
        sp = acceleration_to_setpoint(a, yaw, LIM)
        assert not sp.saturated
        f = sp.thrust * G / LIM.hover_thrust
        zb = body_z_ned(sp.q_wxyz)
        produced = (-f * zb[0], -f * zb[1], -f * zb[2] + G)
        assert produced == pytest.approx(a, abs=1e-9)
        assert math.degrees(math.atan2(math.sin(math.radians(sp.yaw_deg - yaw)),
                                       math.cos(math.radians(sp.yaw_deg - yaw)))) == pytest.approx(0.0, abs=1e-6)


def test_that_limits_keep_vertical_authority_first():
    # A huge horizontal demand with a climb: the climb survives, the tilt is capped.
    f, sat = specific_force((100.0, 0.0, -2.0), LIM)
    assert sat
    assert -f[2] == pytest.approx(G + 2.0)
    assert math.degrees(math.atan2(abs(f[0]), -f[2])) == pytest.approx(LIM.max_tilt_deg)


def test_that_thrust_stays_within_its_limits_for_any_finite_input():
    rng = random.Random(2)
    for _ in range(500):
        a = tuple(rng.choice([-1e6, -50.0, 0.0, 50.0, 1e6]) * rng.random() for _ in range(3))
        sp = acceleration_to_setpoint(a, rng.uniform(-1e4, 1e4), LIM)
        assert LIM.min_thrust - 1e-12 <= sp.thrust <= LIM.max_thrust + 1e-12
        assert all(math.isfinite(x) for x in (*sp.q_wxyz, sp.roll_deg, sp.pitch_deg, sp.yaw_deg))
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, body_z_ned(sp.q_wxyz)[2]))))
        assert tilt <= LIM.max_tilt_deg + 1e-6


@pytest.mark.parametrize("bad", [(math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (0.0, 0.0, -math.inf)])
def test_that_non_finite_acceleration_is_refused(bad):
    with pytest.raises(SetpointError):
        acceleration_to_setpoint(bad, 0.0, LIM)


def test_that_non_finite_yaw_is_refused():
    with pytest.raises(SetpointError):
        acceleration_to_setpoint((0.0, 0.0, 0.0), math.nan, LIM)


@pytest.mark.parametrize("lim", [ThrustLimits(hover_thrust=0.5, min_thrust=0.6), ThrustLimits(min_thrust=0.0),
                                 ThrustLimits(hover_thrust=0.96), ThrustLimits(max_tilt_deg=90.0)])
def test_that_contradictory_limits_are_refused(lim):
    with pytest.raises(ValueError):
        lim.validate()


def test_that_a_free_fall_demand_still_gives_an_upright_minimum_thrust_setpoint():
    sp = acceleration_to_setpoint((0.0, 0.0, 2 * G), 0.0, LIM)
    assert sp.thrust == pytest.approx(LIM.min_thrust) and sp.saturated
    assert (sp.roll_deg, sp.pitch_deg) == pytest.approx((0.0, 0.0))
