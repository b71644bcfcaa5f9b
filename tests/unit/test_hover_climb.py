"""The hover-thrust estimator in a straight climb with drag (offboard/hover.py's vertical-drag state).

In a straight climb the drag filter (offboard/drag.py) sees no horizontal motion and cannot learn β, so before
the vertical-drag state the climb's drag was learnt as extra hover thrust: the thrust then cancelled the
vertical drag, the vehicle's only strong vertical damping high up, and it kept climbing after the law's climb
ended (issue 10's hover campaign: 36 of 200 diverged). Here a one-dimensional loop with the law's vertical
channel (a = −k (w_z + c) while climbing, −k w_z after), the setpoint's thrust T = θ̂ (g − a)/g, linear drag
and the accelerometer's noise: pure, no simulator.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

import pytest

from offboard.hover import HoverThrustEstimator

G = 9.80665
K_M_S = 2.0  # the product law's k
CLIMB_1_S = 0.1  # acquire_climb_1_s
CLIMB_RATIO = 3.0  # acquire_climb_max_ratio


@dataclass
class Flight:
    worst_theta_error: float  # max |θ̂ − θ| from the end of the hover (or 2 s) to the end
    final_theta: float
    max_height_m: float
    final_height_m: float
    final_beta_m_s: float
    final_true_beta_m_s: float


def _climb(true_hover: float, joint: bool, hover_s: float, drag_per_mass_1_s: float = 0.3, h0_m: float = 13.0,
           seconds: float = 60.0, seed: int = 1) -> Flight:
    """Hover ``hover_s`` then the acquisition climb (×3 in height by the flow's ∫w_z), then hold on the flow.
    ``joint``: the estimator is given the vertical flow (low-passed, noisy) and fits the vertical drag."""
    rng = random.Random(seed)
    est = HoverThrustEstimator(0.5)
    h, v, t, dt = h0_m, 0.0, 0.0, 0.004  # 250 Hz IMU
    log_h, w_lpf = 0.0, 0.0
    worst, max_h = 0.0, h
    while t < seconds:
        w = v / h
        w_meas = w * (1.0 + rng.gauss(0.0, 0.05)) + rng.gauss(0.0, 0.005)  # the flow, 5 % and 0.005 /s noise
        w_lpf += (1.0 - math.exp(-dt / 0.25)) * (w_meas - w_lpf)
        climbing = t >= hover_s and log_h < math.log(CLIMB_RATIO)
        if climbing:
            log_h -= w * dt
        a_cmd = -K_M_S * (w + (CLIMB_1_S if climbing else 0.0))
        thrust = est.estimate * (G - a_cmd) / G
        a = G - G * thrust / true_hover - drag_per_mass_1_s * v
        est.update(t, thrust, (0.0, 0.0, a - G + rng.gauss(0.0, 0.05)), w_z_1_s=w_lpf if joint else None)
        v += a * dt
        h -= v * dt
        t += dt
        max_h = max(max_h, h)
        if t >= max(hover_s, 2.0):
            worst = max(worst, abs(est.estimate - true_hover))
    return Flight(worst, est.estimate, max_h, h, est.beta_m_s, drag_per_mass_1_s * h)


@pytest.mark.parametrize("true_hover", [0.4, 0.6])
def test_after_a_hover_a_straight_climb_is_learnt_as_drag_not_as_hover_thrust(true_hover):
    f = _climb(true_hover, joint=True, hover_s=5.0)
    assert f.worst_theta_error < 0.006
    assert f.final_beta_m_s == pytest.approx(f.final_true_beta_m_s, rel=0.3)  # β_v = (c/m)·h, learnt
    assert f.max_height_m < 1.1 * CLIMB_RATIO * 13.0  # the climb stops at its bound: the drag damps it
    # Without the vertical flow (as before the vertical-drag state) the drag is learnt as hover thrust, the thrust
    # cancels the vertical drag and the vehicle keeps rising after the climb.
    raw = _climb(true_hover, joint=False, hover_s=5.0)
    assert raw.worst_theta_error > 0.02
    assert raw.max_height_m > 1.5 * CLIMB_RATIO * 13.0


@pytest.mark.parametrize("true_hover", [0.4, 0.6])
def test_a_climb_from_the_start_with_a_wrong_seed_learns_the_hover_thrust_first(true_hover):
    # The hidden-pad start: the climb begins at once, the seed 0.5 is 20 % off. θ is learnt in the first second,
    # while the vertical speed is still small, and then held while the drag is uncertain.
    f = _climb(true_hover, joint=True, hover_s=0.0)
    assert f.worst_theta_error < 0.006
    assert f.max_height_m < 1.1 * CLIMB_RATIO * 13.0
    assert f.final_theta == pytest.approx(true_hover, abs=0.003)


def test_sih_drag_a_slow_climb_still_keeps_the_hover_thrust():
    # PX4 SIH's 1 N/(m/s) on 1 kg: a drag-limited, slow climb, where the vertical flow is small.
    f = _climb(0.4873, joint=True, hover_s=5.0, drag_per_mass_1_s=1.0)
    raw = _climb(0.4873, joint=False, hover_s=5.0, drag_per_mass_1_s=1.0)
    assert f.worst_theta_error < 0.025 < raw.worst_theta_error
    assert f.max_height_m < raw.max_height_m


def test_without_a_vertical_flow_the_drag_state_is_held_and_not_used():
    est = HoverThrustEstimator(0.5)
    for i in range(500):
        est.update(i * 0.004, 0.5, (0.0, 0.0, -G))
    assert est.beta_m_s == 0.0 and est.estimate == pytest.approx(0.5, abs=1e-3)
    # A known β_v (the drag filter's, once valid) replaces the state.
    est.update(2.0, 0.5, (0.0, 0.0, -G), w_z_1_s=0.0, known_beta=(4.0, 0.25))
    assert est.beta_m_s == pytest.approx(4.0) and est.beta_var == pytest.approx(0.25, rel=0.01)
    # Non-finite flow or β_v never reach the state.
    est.update(2.004, 0.5, (0.0, 0.0, -G), w_z_1_s=math.nan, known_beta=(math.nan, 1.0))
    assert math.isfinite(est.estimate) and est.beta_m_s == pytest.approx(4.0)


@pytest.mark.parametrize("true_hover", [0.4, 0.6])
def test_lockstep_a_hidden_pad_start_with_a_wrong_hover_thrust_climbs_to_its_bound_searches_and_lands(true_hover):
    # The ideal source with a 60° camera: the pad 25 m north of a start 8 m up is out of view until the
    # vehicle is 43 m up, so the law climbs (to 3 × 8 = 24 m by the flow), searches north and finds it. Before
    # the vertical-drag state the estimate learnt the climb's drag as hover thrust, the climb ran on to 36 m and
    # the flight timed out (0.4 and 0.6 alike).
    from offboard.config import load_law
    from offboard.sim.ideal import IdealSource
    from offboard.sim.lockstep import SimConfig, fly
    from sitl_mock.scenario import parse_scenario

    doc = {"name": "hidden", "vehicle": {"position_ned_m": [-25.0, 0.0, -8.0]},
           "target": {"position_ned_m": [0.0, 0.0, 0.0]}, "vehicle_params": {"hover_thrust": true_hover},
           "noise": {"field_of_view_deg": 60.0}, "time_limit_s": 120.0}
    s = parse_scenario(doc, "<test>")
    cfg = SimConfig(record_every_s=0.1, assumed_hover_thrust=0.5, imu_rate_hz=250.0, estimate_hover=True)
    flight = fly(s, load_law("product"), lambda sc: IdealSource(sc, sc.noise), cfg)
    r = flight.result
    assert r.landed and not r.collided
    assert r.touchdown_error_m is not None and r.touchdown_error_m < 0.10
    assert r.touchdown_vertical_speed_m_s is not None and r.touchdown_vertical_speed_m_s < 0.3
    assert max(-x.position_ned_m[2] for x in flight.trajectory) < 28.0


def test_the_pipelines_vertical_hold_pushes_back_to_the_height_where_the_hold_began_and_tracking_zeroes_it():
    from dataclasses import replace

    from offboard.config import load_law
    from offboard.law import LawMode, Search, UnseenTarget
    from offboard.measurements import Measurements
    from offboard.pipeline import Pipeline, PipelineConfig

    law = load_law("product")
    law = replace(law, gains=replace(law.gains, unseen_target=UnseenTarget.HOLD, search=Search.NONE,
                                         k_i_m_s2=0.0))

    def climbing(p: Pipeline, t0: float, seconds: float) -> float:
        """No target, climbing at w_z = −0.05 /s (a thrust bias): the last vertical command (NED, m/s²)."""
        a = math.nan
        for i in range(round(seconds * 50)):
            tick = p.control(Measurements(t0 + i * 0.02, None, (0.0, 0.0, -0.05)))
            assert tick.law is not None and tick.law.mode is LawMode.HOLD
            a = tick.law.accel_ned_m_s2[2]
        return a

    plain = Pipeline(PipelineConfig(law, 0.5, 0.0))  # no estimator: the law's −k·w_z alone
    assert climbing(plain, 0.0, 2.0) == pytest.approx(2.0 * 0.05)
    held = Pipeline(PipelineConfig(law, 0.5, 0.0), hover=HoverThrustEstimator(0.5))
    # ∫ w_z dt = −0.1 (h/h_ref = e^0.1): the hold adds k_h · 0.1 = 0.1 m/s² downwards to the law's 0.1.
    assert climbing(held, 0.0, 2.0) == pytest.approx(2.0 * 0.05 + 1.0 * 0.1, abs=0.005)
    # A sight of the pad: tracking, the landing's vertical is the law's; the hold restarts from zero afterwards.
    track = held.control(Measurements(2.0, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)))
    assert track.law is not None and track.law.mode is LawMode.TRACK
    assert track.law.accel_ned_m_s2[2] == pytest.approx(2.0 * 0.7)
    assert climbing(held, 2.02, 0.04) == pytest.approx(2.0 * 0.05, abs=0.005)
