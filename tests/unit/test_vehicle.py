"""The vehicle model: hover, response to tilt, lags, ground contact, drag."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from sitl_mock.geometry import body_z_ned, euler_from_quat, quat_from_euler
from sitl_mock.scenario import load_vehicle_params
from sitl_mock.vehicle import VehicleCommand, initial_state, step

P = load_vehicle_params()
DT = 0.004


def run(state, cmd, seconds, wind=(0.0, 0.0, 0.0)):
    events = []
    for _ in range(round(seconds / DT)):
        state, ev = step(P, state, cmd, DT, wind)
        if ev:
            events.append(ev)
    return state, events


def test_that_hover_thrust_holds_height_and_position():
    s0 = initial_state(P, (1.0, 2.0, -10.0))
    s, events = run(s0, VehicleCommand(P.hover_thrust, attitude_q=s0.attitude_q), 5.0)
    assert not events
    assert s.position_ned_m == pytest.approx((1.0, 2.0, -10.0), abs=1e-9)


def test_that_positive_roll_accelerates_east_and_loses_height_at_hover_thrust():
    s0 = initial_state(P, (0.0, 0.0, -10.0))
    s, _ = run(s0, VehicleCommand(P.hover_thrust, attitude_q=quat_from_euler(math.radians(10), 0, 0)), 2.0)
    assert s.velocity_ned_m_s[1] > 1.0  # east
    assert s.velocity_ned_m_s[2] > 0.0  # sinking: the vertical thrust is cos(10°) of the weight
    assert euler_from_quat(s.attitude_q)[0] == pytest.approx(math.radians(10), abs=1e-3)


def test_that_attitude_follows_with_the_configured_lag_and_rate_limit():
    s0 = initial_state(P, (0.0, 0.0, -50.0))
    target = math.radians(60)  # a step whose P-loop demand (2·sin(30°)/τ ≈ 6.7 rad/s) exceeds the limit
    cmd = VehicleCommand(P.hover_thrust / math.cos(target), attitude_q=quat_from_euler(target, 0, 0))
    s, peak = s0, 0.0
    for _ in range(round(1.5 / DT)):
        s, _ = step(P, s, cmd, DT)
        peak = max(peak, abs(s.rate_body_rad_s[0]))
    assert P.max_rate_roll_pitch_rad_s * 0.95 < peak <= P.max_rate_roll_pitch_rad_s + 1e-9
    assert euler_from_quat(s.attitude_q)[0] == pytest.approx(target, abs=math.radians(0.5))


def test_that_a_body_rate_setpoint_is_clamped_to_the_rate_limits():
    s0 = initial_state(P, (0.0, 0.0, -50.0))
    s, _ = run(s0, VehicleCommand(P.hover_thrust, rate_body_rad_s=(1e30, -1e30, 1e30)), 0.5)
    assert s.rate_body_rad_s == pytest.approx(
        (P.max_rate_roll_pitch_rad_s, -P.max_rate_roll_pitch_rad_s, P.max_rate_yaw_rad_s), rel=1e-3)


def test_that_thrust_follows_the_motor_lag():
    s0 = initial_state(P, (0.0, 0.0, -50.0))
    tau = P.thrust_time_constant_s
    s, _ = run(s0, VehicleCommand(1.0, attitude_q=s0.attitude_q), tau)
    expected = P.hover_thrust + (1.0 - P.hover_thrust) * (1.0 - math.exp(-1.0))
    assert s.thrust_n / P.max_thrust_n == pytest.approx(expected, rel=0.02)


def test_that_touchdown_is_recorded_with_its_velocity_and_the_camera_rests_at_gear_height():
    # Without drag, hover thrust keeps the sink rate: the impact is at the initial 0.5 m/s.
    p = replace(P, drag_n_s_m=0.0)
    s = initial_state(p, (0.0, 0.0, -1.0), velocity_ned_m_s=(0.0, 0.0, 0.5))
    events = []
    for _ in range(round(3.0 / DT)):
        s, ev = step(p, s, VehicleCommand(p.hover_thrust, attitude_q=(1.0, 0.0, 0.0, 0.0)), DT)
        events += [ev] if ev else []
    assert len(events) == 1
    vz = events[0].touchdown_velocity_ned_m_s[2]
    assert vz == pytest.approx(0.5, abs=1e-6)
    assert s.on_ground and s.height_m == pytest.approx(P.gear_height_m)
    assert s.velocity_ned_m_s == (0.0, 0.0, 0.0)


def test_that_full_thrust_lifts_off_the_ground_and_zero_thrust_stays_down():
    s0 = initial_state(P, (0.0, 0.0, 0.0))
    assert s0.on_ground
    s, _ = run(s0, VehicleCommand(0.0, attitude_q=s0.attitude_q), 1.0)
    assert s.on_ground
    s, _ = run(s0, VehicleCommand(0.9, attitude_q=s0.attitude_q), 1.0)
    assert not s.on_ground and s.height_m > 1.0


def test_that_drag_makes_the_vehicle_drift_with_the_wind():
    s0 = initial_state(P, (0.0, 0.0, -20.0))
    s, _ = run(s0, VehicleCommand(P.hover_thrust, attitude_q=s0.attitude_q), 30.0, wind=(3.0, 0.0, 0.0))
    assert s.velocity_ned_m_s[0] == pytest.approx(3.0, rel=0.01)


def test_that_a_body_rate_command_spins_the_vehicle():
    s0 = initial_state(P, (0.0, 0.0, -20.0))
    s, _ = run(s0, VehicleCommand(P.hover_thrust, rate_body_rad_s=(0.0, 0.0, 1.0)), 1.0)
    assert s.rate_body_rad_s[2] == pytest.approx(1.0, abs=1e-3)
    assert body_z_ned(s.attitude_q)[2] == pytest.approx(1.0)
