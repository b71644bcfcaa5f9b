"""Hover-thrust estimation in the loop: the pipeline's IMU hook and lockstep flights with a wrong MPC_THR_HOVER."""

from __future__ import annotations

import math

import pytest

from offboard.config import load_law
from offboard.hover import HoverThrustEstimator
from offboard.measurements import Measurements
from offboard.pipeline import Phase, Pipeline, PipelineConfig
from offboard.sim.ideal import IdealSource
from offboard.sim.lockstep import SimConfig, fly
from sitl_mock.geometry import quat_from_euler, rotate_inverse
from sitl_mock.scenario import parse_scenario

G = 9.80665


def _scenario(hover_thrust: float, x: float = -5.0, h: float = 12.0):
    doc = {"name": "hover", "vehicle": {"position_ned_m": [x, 0.3 * x, -h]},
           "target": {"position_ned_m": [0.0, 0.0, 0.0]}, "vehicle_params": {"hover_thrust": hover_thrust},
           "time_limit_s": 60.0}
    return parse_scenario(doc, "<test>")


def _ideal(s):
    return IdealSource(s, s.noise)


@pytest.mark.parametrize("true_hover", [0.6, 0.4])
def test_a_wrong_mpc_thr_hover_lands_softly_on_the_point_with_estimation(true_hover):
    cfg = SimConfig(record_every_s=None, assumed_hover_thrust=0.5, imu_rate_hz=250.0, estimate_hover=True)
    r = fly(_scenario(true_hover), load_law("product"), _ideal, cfg).result
    assert r.landed and not r.collided
    assert r.touchdown_error_m is not None and r.touchdown_error_m < 0.10
    assert r.touchdown_speed_m_s is not None and r.touchdown_speed_m_s < 0.3


def test_without_estimation_the_same_flights_fail():
    cfg = SimConfig(record_every_s=None, assumed_hover_thrust=0.5)
    heavy = fly(_scenario(0.6), load_law("product"), _ideal, cfg).result
    assert heavy.landed and heavy.touchdown_speed_m_s is not None and heavy.touchdown_speed_m_s > 1.0
    light = fly(_scenario(0.4), load_law("product"), _ideal, cfg).result
    assert not light.landed


def test_estimation_needs_an_imu():
    with pytest.raises(ValueError, match="imu_rate_hz"):
        fly(_scenario(0.5), load_law("product"), _ideal, SimConfig(estimate_hover=True))


def test_the_pipeline_feeds_the_estimator_with_the_vertical_thrust_at_the_samples_attitude():
    est = HoverThrustEstimator(0.5)
    p = Pipeline(PipelineConfig(load_law("product"), 0.5, 0.0), hover=est)
    p.add_imu(0.0, (0.0, 0.0, -G), (1.0, 0.0, 0.0, 0.0))
    assert est.fused == 0 and not est.skipped  # no setpoint yet: nothing to pair the sample with
    # Coming down slowly (w_z 0.2 /s): not the ground's stillness, which would stop the learning (see below).
    tick = p.control(Measurements(0.0, (math.sqrt(0.5), 0.0, math.sqrt(0.5)), (0.0, 0.0, 0.2)))
    thrust = tick.setpoint.thrust
    tilted = quat_from_euler(math.radians(20.0), 0.0, 0.0)
    # The vehicle tilted 20°, its thrust (at the true hover 0.6) exactly holding it: a_z = 0 only if
    # T_z = thrust·cos 20° is what the estimator is given. It moves towards thrust·cos 20° / 1 g.
    at_rest_body = rotate_inverse(tilted, (0.0, 0.0, -G))
    for k in range(1, 300):
        p.add_imu(k * 0.004, at_rest_body, tilted)
    assert est.fused > 250
    assert est.estimate == pytest.approx(thrust * math.cos(math.radians(20.0)), abs=0.01)
    assert p.hover_thrust == est.estimate


def _climbing_vehicle(p: Pipeline, true_hover: float, seconds: float) -> list[Phase]:
    """Right above the pad, at rest, a vehicle lighter than believed: the IMU shows what the commanded thrust
    really does (a_z = g − g T/θ_true, upwards), the flow does not see the slow climb yet."""
    level = (1.0, 0.0, 0.0, 0.0)
    phases = []
    for k in range(round(seconds * 50)):
        t = k * 0.02
        thrust = p.last_setpoint.thrust if p.last_setpoint is not None and p.phase is Phase.FLY else true_hover
        for j in range(5):  # 250 Hz IMU
            a_z = G - G * thrust / true_hover
            p.add_imu(t + j * 0.004, (0.0, 0.0, a_z - G), level)
        phases.append(p.control(Measurements(t + 0.016, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0))).phase)
    return phases


def test_a_vehicle_lighter_than_believed_is_not_taken_for_a_touchdown_once_the_estimate_learns():
    # It climbs against the law's downward command. The touchdown detector tells that climb from the ground's
    # stillness by the IMU (|a| must be small), with or without estimation; with it, the estimate is also
    # right within the contact time.
    without = Pipeline(PipelineConfig(load_law("product"), 0.5, 0.0))
    assert set(_climbing_vehicle(without, 0.4, 1.0)) == {Phase.FLY}
    est = HoverThrustEstimator(0.5)
    with_estimation = Pipeline(PipelineConfig(load_law("product"), 0.5, 0.0), hover=est)
    assert set(_climbing_vehicle(with_estimation, 0.4, 1.0)) == {Phase.FLY}
    assert est.estimate == pytest.approx(0.4, abs=0.01)


def test_after_the_cut_the_estimator_is_no_longer_fed():
    est = HoverThrustEstimator(0.5)
    p = Pipeline(PipelineConfig(load_law("product"), 0.5, 0.0), hover=est)
    level = (1.0, 0.0, 0.0, 0.0)
    for k in range(50):  # on the pad: bearing straight down, no flow, the IMU at rest while the law says down
        t = k * 0.02
        p.add_imu(t, (0.0, 0.0, -G), level)
        p.control(Measurements(t, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)))
    assert p.phase is not Phase.FLY
    fed = est.fused + est.rejected + sum(est.skipped.values())
    for k in range(50, 100):
        p.add_imu(k * 0.02, (0.0, 0.0, -G), level)
        p.control(Measurements(k * 0.02, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)))
    assert est.fused + est.rejected + sum(est.skipped.values()) == fed


def _touchdown_on_the_pad(est: HoverThrustEstimator, true_hover: float = 0.5) -> Pipeline:
    """A pipeline descending onto the pad (IMU consistent with ``true_hover``), then an impact and the vehicle
    resting on the ground (the IMU at rest whatever the thrust), until the pipeline leaves FLY."""
    p = Pipeline(PipelineConfig(load_law("product"), 0.5, 0.0), hover=est)
    level = (1.0, 0.0, 0.0, 0.0)
    impact_s = 4.0
    for k in range(int(8.0 * 250)):
        t = k / 250.0
        sp = p.last_setpoint
        thrust = sp.thrust if sp is not None else 0.5
        if t < impact_s:
            a_down = G * (1.0 - thrust / true_hover)  # flying: the thrust's own acceleration
        elif t < impact_s + 0.04:
            a_down = -25.0  # the gear stops the descent
        else:
            a_down = 0.0  # on the ground
        p.add_imu(t, (0.0, 0.0, a_down - G), level)
        if k % 5 == 0:
            w_z = 0.3 if t < impact_s else 0.0
            p.control(Measurements(t, (0.0, 0.0, 1.0), (0.0, 0.0, w_z)))
            if p.phase is not Phase.FLY:
                break
    assert p.phase is not Phase.FLY
    return p


def test_what_the_hover_estimator_learnt_on_the_ground_before_the_stillness_held_is_taken_back():
    # The stillness test lags the impact by its slow acceleration filter; without the rewind the estimate
    # walks down on the ground in that time (the demo: 0.488 → 0.416), with it it ends where the flight left it.
    learnt_in_flight = HoverThrustEstimator(0.5)
    _touchdown_on_the_pad(learnt_in_flight)
    assert learnt_in_flight.estimate == pytest.approx(0.5, abs=0.005)

    no_rewind = HoverThrustEstimator(0.5)
    no_rewind.rewind = lambda to_time_s: False  # type: ignore[method-assign]
    _touchdown_on_the_pad(no_rewind)
    assert no_rewind.estimate < 0.5 - 0.01, "the scenario must show the drift the rewind removes"


def test_rewind_restores_the_state_kept_at_that_time_and_refuses_to_go_further_back():
    est = HoverThrustEstimator(0.5)
    g = G
    for k in range(500):  # 2 s of hover at thrust 0.45, truly hovering: θ learns 0.45
        est.update(k / 250.0, 0.45, (0.0, 0.0, -g))
    t_mark = 499 / 250.0
    kept = (est.estimate, est.variance)
    for k in range(500, 600):  # 0.4 s "on the ground": the same thrust, the IMU pushed down by the contact
        est.update(k / 250.0, 0.35, (0.0, 0.0, -g))
    assert est.estimate < kept[0] - 0.005
    assert est.rewind(t_mark)
    assert (est.estimate, est.variance) == kept
    assert not est.rewind(t_mark - 5.0)  # older than the kept history: nothing changes
    assert (est.estimate, est.variance) == kept
