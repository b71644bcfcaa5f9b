"""The in-flight hover-thrust estimator (offboard/hover.py): convergence, gating, bad input, bounds."""

from __future__ import annotations

import math
import random

import pytest

from offboard.hover import HoverConfig, HoverThrustEstimator, specific_force_ned, vertical_thrust
from sitl_mock.geometry import quat_from_euler, rotate_inverse
from sitl_mock.scenario import load_vehicle_params
from sitl_mock.sensors import accel_body_frd_m_s2
from sitl_mock.vehicle import VehicleCommand, initial_state, step

G = 9.80665


def _synthetic(est: HoverThrustEstimator, true_hover: float, seconds: float, rng: random.Random,
               noise_m_s2: float = 0.3, rate_hz: float = 100.0, t0: float = 0.0, wander: float = 0.1) -> float:
    """Feed a vehicle whose commanded vertical thrust wanders around hover (by ``wander``, relative, at 0.3 Hz);
    returns the end time."""
    n = round(seconds * rate_hz)
    t = t0
    for i in range(n):
        t = t0 + i / rate_hz
        thrust_z = true_hover * (1.0 + wander * math.sin(2.0 * math.pi * 0.3 * t) + 0.03 * rng.gauss(0.0, 1.0))
        a_z = G - G * thrust_z / true_hover + rng.gauss(0.0, noise_m_s2)
        est.update(t, thrust_z, (rng.gauss(0.0, noise_m_s2), rng.gauss(0.0, noise_m_s2), a_z - G))
    return t


@pytest.mark.parametrize("true_hover", [0.6, 0.4])
def test_it_converges_from_the_seed_to_the_true_hover_thrust_on_a_synthetic_signal(true_hover):
    est = HoverThrustEstimator(0.5, HoverConfig())
    assert not est.valid and est.estimate == 0.5
    _synthetic(est, true_hover, 1.0, random.Random(1))
    assert est.estimate == pytest.approx(true_hover, abs=0.01)  # most of the way within a second
    _synthetic(est, true_hover, 9.0, random.Random(2), t0=1.0)
    assert est.estimate == pytest.approx(true_hover, abs=0.003)
    assert est.valid
    assert est.variance < HoverConfig().valid_variance
    assert est.fused > 900 and est.rejected < 20


def _fly_vehicle(true_hover: float, seconds: float, imu_rate_hz: float = 250.0, drag: float | None = None,
                 wobble_deg: float = 8.0) -> tuple[HoverThrustEstimator, float]:
    """The mock's vehicle, hovering on a height loop that uses the estimate, rolling and pitching; the estimator
    fed from the simulated accelerometer (noise and bias) and the commanded thrust. Returns it and the worst
    height error."""
    from dataclasses import replace

    params = replace(load_vehicle_params(), hover_thrust=true_hover)
    if drag is not None:
        params = replace(params, drag_n_s_m=drag)
    rng = random.Random(7)
    est = HoverThrustEstimator(0.5)
    state = initial_state(params, (0.0, 0.0, -5.0))
    dt = 1.0 / 250.0
    imu_every = max(1, round(250.0 / imu_rate_hz))
    command = VehicleCommand(thrust=0.5, attitude_q=state.attitude_q)
    worst = 0.0
    for i in range(round(seconds * 250.0)):
        t = state.time_s
        if i % 5 == 0:  # 50 Hz control: hold 5 m with the believed hover thrust, and rock the attitude
            theta = est.estimate if est.valid else 0.5
            a_z_cmd = -4.0 * (state.position_ned_m[2] + 5.0) - 3.0 * state.velocity_ned_m_s[2]
            w = math.radians(wobble_deg)
            q = quat_from_euler(w * math.sin(1.3 * t), w * math.cos(0.9 * t), 0.0)
            tz_per_t = 1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2)
            thrust = max(0.0, min(1.0, theta * (G - a_z_cmd) / G / tz_per_t))
            command = VehicleCommand(thrust=thrust, attitude_q=q)
        if i % imu_every == 0:
            f_body = accel_body_frd_m_s2(params, state, rng)
            est.update(t, vertical_thrust(command.thrust, state.attitude_q),
                       specific_force_ned(f_body, state.attitude_q), in_air=not state.on_ground)
        state, _ = step(params, state, command, dt)
        if t > 3.0:
            worst = max(worst, abs(state.position_ned_m[2] + 5.0))
    return est, worst


@pytest.mark.parametrize("true_hover", [0.6, 0.4])
def test_it_learns_the_vehicle_models_hover_thrust_from_its_accelerometer(true_hover):
    est, worst_height_error = _fly_vehicle(true_hover, 10.0)
    assert est.valid
    # The accelerometer's z bias (0.04 m/s²) and the motor lag leave a small error, well below 1 %.
    assert est.estimate == pytest.approx(true_hover, abs=0.004)
    assert worst_height_error < 0.2


def test_it_learns_at_100_hz_too():
    est, _ = _fly_vehicle(0.6, 8.0, imu_rate_hz=100.0)
    assert est.valid and est.estimate == pytest.approx(0.6, abs=0.004)


def test_outliers_are_gated_out_and_counted():
    rng = random.Random(3)
    est = HoverThrustEstimator(0.5)
    t = _synthetic(est, 0.6, 5.0, rng, wander=0.0)  # a steady hover
    before = est.estimate
    fused, rejected = est.fused, est.rejected
    for _ in range(10):  # isolated 5 m/s² spikes (plausible, far outside the gate)
        t += 0.01
        est.update(t, 0.6, (0.0, 0.0, 5.0 - G))
        t += 0.01
        est.update(t, 0.6, (0.0, 0.0, -G))
    assert est.rejected - rejected >= 10
    assert est.fused - fused <= 10
    assert est.estimate == pytest.approx(before, abs=0.002)
    assert est.valid


def test_a_lasting_change_is_followed_after_the_recovery_bump():
    rng = random.Random(4)
    est = HoverThrustEstimator(0.5)
    t = _synthetic(est, 0.5, 10.0, rng)
    assert est.estimate == pytest.approx(0.5, abs=0.003)
    _synthetic(est, 0.6, 4.0, rng, t0=t + 0.01)  # a payload: now it needs 0.6 (too small a step to be gated)
    assert est.estimate == pytest.approx(0.6, abs=0.01)
    assert est.valid


def test_non_finite_input_never_reaches_the_state():
    est = HoverThrustEstimator(0.5)
    t = _synthetic(est, 0.6, 3.0, random.Random(5))
    snapshot = (est.estimate, est.variance, est.fused)
    nan, inf = math.nan, math.inf
    est.update(t + 0.01, nan, (0.0, 0.0, -G))
    est.update(t + 0.02, 0.6, (0.0, nan, -G))
    est.update(t + 0.03, 0.6, (0.0, 0.0, inf))
    est.update(nan, 0.6, (0.0, 0.0, -G))
    est.update(inf, 0.6, (0.0, 0.0, -G))
    assert (est.estimate, est.fused) == snapshot[::2]
    assert math.isfinite(est.variance) and est.variance >= snapshot[1]
    assert est.skipped["non_finite"] == 3 and est.skipped["time"] == 2
    est.update(t + 0.04, 0.6, (0.0, 0.0, -G))  # and it goes on afterwards
    assert est.fused == snapshot[2] + 1
    assert vertical_thrust(0.5, (0.0, 0.0, 0.0, 0.0)) != vertical_thrust(0.5, (0.0, 0.0, 0.0, 0.0))  # NaN
    assert all(math.isnan(v) for v in specific_force_ned((0.0, 0.0, -G), (0.0, 0.0, 0.0, 0.0)))


def test_it_does_not_learn_on_the_ground_nor_with_the_thrust_cut_or_saturated():
    est = HoverThrustEstimator(0.5)
    t = 0.0
    for i in range(500):  # on the gear, spooling up to 0.3: a_z = 0
        t = i * 0.01
        est.update(t, 0.3, (0.0, 0.0, -G), in_air=False)
    assert est.estimate == 0.5 and est.fused == 0 and not est.valid
    assert est.skipped["on_ground"] == 499  # the first sample only starts the clock
    for _ in range(100):  # thrust cut (idle) and saturated: not hover evidence
        t += 0.01
        est.update(t, 0.05, (0.0, 0.0, 3.0 - G))
        t += 0.01
        est.update(t, 0.95, (0.0, 0.0, -4.0 - G))
    assert est.estimate == 0.5 and est.fused == 0
    assert est.skipped["thrust_range"] == 200
    t += 0.01
    est.update(t, 0.5, (0.0, 0.0, -G - 30.0))  # a touchdown impact
    t += 0.01
    est.update(t, 0.5, (0.0, 0.0, 0.0))  # free fall
    assert est.skipped["implausible"] == 2 and est.estimate == 0.5


def test_valid_is_lost_on_the_ground_but_the_estimate_is_kept():
    est = HoverThrustEstimator(0.5)
    t = _synthetic(est, 0.6, 5.0, random.Random(6))
    assert est.valid
    learnt = est.estimate
    est.update(t + 0.01, 0.2, (0.0, 0.0, -G), in_air=False)
    assert not est.valid and est.estimate == learnt
    est.reset(0.5)
    assert est.estimate == 0.5 and est.variance == pytest.approx(0.01) and est.fused == 0


def test_the_estimate_stays_within_its_bounds():
    est = HoverThrustEstimator(0.5, HoverConfig(max_estimate=0.7))
    _synthetic(est, 0.85, 20.0, random.Random(8), noise_m_s2=0.1)
    assert est.estimate <= 0.7
    low = HoverThrustEstimator(0.5)
    _synthetic(low, 0.08, 20.0, random.Random(9), noise_m_s2=0.1)  # thrust_z ≈ 0.08 is below the learning range
    assert low.estimate >= 0.1
    assert HoverThrustEstimator(0.95).estimate == 0.9  # a seed beyond the bounds is clamped


@pytest.mark.parametrize("seed", [0.0, 1.0, -0.2, math.nan, math.inf])
def test_a_seed_outside_0_1_is_refused(seed):
    with pytest.raises(ValueError, match="seed"):
        HoverThrustEstimator(seed)


def test_a_bad_config_is_refused():
    with pytest.raises(ValueError, match="gate_sd"):
        HoverThrustEstimator(0.5, HoverConfig(gate_sd=0.0))
    with pytest.raises(ValueError, match="min_estimate"):
        HoverThrustEstimator(0.5, HoverConfig(min_estimate=0.9, max_estimate=0.5))


def test_the_frame_helpers_follow_the_stated_conventions():
    level = quat_from_euler(0.0, 0.0, 1.0)
    assert vertical_thrust(0.5, level) == pytest.approx(0.5)
    assert vertical_thrust(0.5, quat_from_euler(math.radians(30.0), 0.0, 0.0)) == pytest.approx(0.5 * math.cos(
        math.radians(30.0)))
    assert vertical_thrust(0.5, quat_from_euler(math.pi, 0.0, 0.0)) == pytest.approx(-0.5)
    q = quat_from_euler(0.3, -0.2, 2.0)
    f_ned = (1.0, -2.0, -G)
    assert specific_force_ned(rotate_inverse(q, f_ned), q) == pytest.approx(f_ned)
