"""The simulated accelerometer (sitl_mock/sensors.py): the specific force a real one measures."""

from __future__ import annotations

import math
import random
import statistics
from dataclasses import replace

import pytest

from sitl_mock.config import ConfigError
from sitl_mock.geometry import quat_from_euler, rotate, rotate_inverse
from sitl_mock.scenario import default_vehicle_data, load_vehicle_params, vehicle_params_from
from sitl_mock.sensors import accel_body_frd_m_s2, specific_force_body_frd_m_s2
from sitl_mock.vehicle import VehicleCommand, VehicleState, initial_state, step

G = 9.80665


def test_level_hover_reads_minus_g_plus_the_bias_with_the_configured_noise():
    vp = load_vehicle_params()
    state = initial_state(vp, (0.0, 0.0, -5.0))
    rng = random.Random(1)
    samples = [accel_body_frd_m_s2(vp, state, rng) for _ in range(4000)]
    for i, expected in enumerate((0.0, 0.0, -G)):
        axis = [s[i] for s in samples]
        mean_tolerance = 4 * vp.accel_noise_m_s2 / 63  # 4 σ of a 4000-sample mean
        assert statistics.fmean(axis) == pytest.approx(expected + vp.accel_bias_m_s2[i], abs=mean_tolerance)
        assert statistics.stdev(axis) == pytest.approx(vp.accel_noise_m_s2, rel=0.05)


def test_in_the_air_it_is_the_acceleration_the_vehicle_model_integrates_less_gravity():
    vp = replace(load_vehicle_params(), accel_noise_m_s2=0.0, accel_bias_m_s2=(0.0, 0.0, 0.0), drag_n_s_m=0.5)
    wind = (2.0, -1.0, 0.0)
    state = initial_state(vp, (0.0, 0.0, -20.0), (1.0, 2.0, -0.5))
    command = VehicleCommand(thrust=0.62, attitude_q=quat_from_euler(0.25, -0.15, 0.4))
    dt = 1.0 / 250.0
    for _ in range(200):  # let the attitude and the motor settle towards the command, mid-air
        state, _ = step(vp, state, command, dt, wind)
    nxt, _ = step(vp, state, command, dt, wind)
    accel_ned = tuple((b - a) / dt for a, b in zip(state.velocity_ned_m_s, nxt.velocity_ned_m_s, strict=True))
    f_ned = rotate(nxt.attitude_q, specific_force_body_frd_m_s2(vp, nxt, wind))
    # a = f + g e3; the model evaluates drag at the start of the step, the sensor at its end.
    assert f_ned[0] == pytest.approx(accel_ned[0], abs=0.01)
    assert f_ned[1] == pytest.approx(accel_ned[1], abs=0.01)
    assert f_ned[2] + G == pytest.approx(accel_ned[2], abs=0.01)


def test_drag_opposes_the_air_relative_velocity_and_thrust_lies_along_minus_z_body():
    vp = replace(load_vehicle_params(), drag_n_s_m=0.4, mass_kg=2.0)
    level_cut = VehicleState(0.0, (0.0, 0.0, -5.0), (3.0, 0.0, 1.0), quat_from_euler(0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                             0.0, False)
    f = specific_force_body_frd_m_s2(vp, level_cut, wind_ned_m_s=(1.0, 0.0, 0.0))
    assert f == pytest.approx((-0.4 * 2.0 / 2.0, 0.0, -0.4 * 1.0 / 2.0))
    q = quat_from_euler(math.radians(20.0), 0.0, 1.0)
    still = VehicleState(0.0, (0.0, 0.0, -5.0), (0.0, 0.0, 0.0), q, (0.0, 0.0, 0.0), 12.0, False)
    assert specific_force_body_frd_m_s2(vp, still) == pytest.approx((0.0, 0.0, -6.0))  # 12 N on 2 kg, body frame


def test_on_the_ground_it_reads_the_contact_force_whatever_the_thrust():
    vp = load_vehicle_params()
    state = replace(initial_state(vp, (0.0, 0.0, 0.0)), thrust_n=0.3 * vp.max_thrust_n)
    assert state.on_ground
    assert specific_force_body_frd_m_s2(vp, state) == pytest.approx(rotate_inverse(state.attitude_q, (0.0, 0.0, -G)))
    assert specific_force_body_frd_m_s2(vp, state) == pytest.approx((0.0, 0.0, -G))


def test_the_accelerometer_parameters_are_read_strictly_from_the_vehicle_file():
    data = default_vehicle_data()
    assert vehicle_params_from(data, "v.yaml").accel_noise_m_s2 == data["accel_noise_m_s2"]
    with pytest.raises(ConfigError, match="accel_bias_m_s2: missing key"):
        vehicle_params_from({k: v for k, v in data.items() if k != "accel_bias_m_s2"}, "v.yaml")
    with pytest.raises(ConfigError, match="accel_noise_m_s2 must be >= 0"):
        vehicle_params_from({**data, "accel_noise_m_s2": -0.1}, "v.yaml")
