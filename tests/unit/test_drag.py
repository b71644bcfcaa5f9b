"""The drag filter (offboard/drag.py) on synthetic signals, and what it does for the hover-thrust estimate."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from offboard.config import load_law
from offboard.drag import DragConfig, DragEstimator
from offboard.flightlog import read_flight_log
from offboard.sim.ideal import IdealSource
from offboard.sim.lockstep import SimConfig, fly
from offboard.vision.attitude import matrix
from sitl_mock.geometry import quat_from_euler
from sitl_mock.scenario import parse_scenario

RATE_HZ = 50.0


def _fly_synthetic(est: DragEstimator, drag_per_mass_1_s: float, wind_ned_m_s: tuple[float, float, float],
                   duration_s: float = 20.0, h0_m: float = 15.0, noise_m_s2: float = 0.1, seed: int = 1
                   ) -> float:
    """A vehicle weaving over the ground while it descends; returns its final height (m)."""
    rng = random.Random(seed)
    h = h0_m
    dt = 1.0 / RATE_HZ
    t = 0.0
    while t < duration_s:
        v = np.array([1.5 * math.sin(0.7 * t), 1.0 * math.cos(0.4 * t), 0.3])  # NED m/s, descending
        w = tuple(float(c) for c in v / h)
        r = matrix(quat_from_euler(0.2 * math.sin(0.5 * t), -0.15 * math.cos(0.3 * t), 0.4 * t))
        drag = -drag_per_mass_1_s * (v - np.asarray(wind_ned_m_s))
        f_body = r.T @ drag  # the body-horizontal specific force is the drag alone (thrust is along −z_body)
        f = (float(f_body[0]) + rng.gauss(0.0, noise_m_s2), float(f_body[1]) + rng.gauss(0.0, noise_m_s2), -9.8)
        if int(t * RATE_HZ) % 2 == 0:  # the camera at 25 Hz
            est.add_flow(t, w)  # type: ignore[arg-type]
        est.update(t, f, r)
        h -= v[2] * dt
        t += dt
    return h


def test_it_learns_drag_times_height_and_follows_the_height_down():
    est = DragEstimator()
    h = _fly_synthetic(est, 1.0, (0.0, 0.0, 0.0))
    assert est.valid
    assert est.beta_m_s == pytest.approx(1.0 * h, rel=0.05)
    assert max(abs(c) for c in est.wind_drag_ned_m_s2) < 0.1


def test_a_steady_wind_is_told_apart_from_the_vehicles_own_drag():
    est = DragEstimator()
    h = _fly_synthetic(est, 0.5, (3.0, -1.0, 0.0), duration_s=30.0, h0_m=15.0)
    assert est.beta_m_s == pytest.approx(0.5 * h, rel=0.1)
    d = est.wind_drag_ned_m_s2
    assert d[0] == pytest.approx(1.5, abs=0.15) and d[1] == pytest.approx(-0.5, abs=0.15)


def test_the_vertical_drag_is_given_only_when_valid_and_with_a_recent_flow():
    est = DragEstimator()
    r = matrix(quat_from_euler(0.0, 0.0, 0.0))
    est.add_flow(0.0, (0.0, 0.0, 0.2))
    est.update(0.0, (0.0, 0.0, -9.8), r)
    assert not est.valid and est.vertical_beta() is None
    # Descending at 0.3 m/s with c/m = 1/s: the vertical drag −β_v·w_z is 0.3 m/s² upwards (−z), whatever
    # the height — what the hover-thrust estimator computes from these two accessors.
    _fly_synthetic(est, 1.0, (0.0, 0.0, 0.0), duration_s=10.0)
    assert est.valid
    t = est._last_time_s
    assert t is not None
    vb, w_z = est.vertical_beta(), est.flow_z_1_s(t)
    assert vb is not None and w_z is not None
    assert vb[1] > 0.0
    assert -vb[0] * w_z == pytest.approx(-0.3, rel=0.1)
    assert est.flow_z_1_s(t + 1.0) is None  # the flow is too old
    half = DragEstimator(DragConfig(vertical_ratio=0.5))
    half.x, half.p, half.valid = est.x.copy(), est.p.copy(), True
    half._w, half._w_time_s, half._w_lpf = est._w, est._w_time_s, est._w_lpf
    hb = half.vertical_beta()
    assert hb is not None
    assert hb[0] == pytest.approx(0.5 * vb[0]) and hb[1] == pytest.approx(0.25 * vb[1])
    assert half.flow_z_1_s(t) == w_z


def test_non_finite_input_never_reaches_the_state_and_the_ground_invalidates():
    est = DragEstimator()
    _fly_synthetic(est, 1.0, (0.0, 0.0, 0.0), duration_s=10.0)
    x, fused = est.x.copy(), est.fused
    r = matrix(quat_from_euler(0.0, 0.0, 0.0))
    est.add_flow(10.0, (math.nan, 0.0, 0.1))  # ignored: the last good flow stays
    est.update(10.0, (math.nan, 0.0, -9.8), r)
    est.update(10.02, (0.0, 0.0, -9.8), np.full((3, 3), math.nan))
    est.update(math.inf, (0.0, 0.0, -9.8), r)
    assert np.all(np.isfinite(est.x)) and est.fused == fused
    assert est.skipped["non_finite"] == 2 and est.skipped["time"] == 1
    assert est.x[1:] == pytest.approx(x[1:])
    est.update(10.04, (0.0, 0.0, -9.8), r, in_air=False)
    assert not est.valid and est.skipped["on_ground"] == 1


def test_a_bad_config_is_refused():
    with pytest.raises(ValueError, match="accel_noise_m_s2"):
        DragEstimator(DragConfig(accel_noise_m_s2=0.0))
    with pytest.raises(ValueError, match="vertical_ratio"):
        DragEstimator(DragConfig(vertical_ratio=math.nan))


def _descent(tmp_path, drag_config: DragConfig | None) -> tuple[object, dict[str, np.ndarray]]:
    # SIH's airframe (1 N/(m/s) on 1 kg, hover 0.4873) under PX4's MPC_THR_HOVER 0.5, from 18 m up.
    doc = {"name": "drag", "vehicle": {"position_ned_m": [-12.0, -3.0, -18.0]},
           "target": {"position_ned_m": [0.0, 0.0, 0.0]},
           "vehicle_params": {"drag_n_s_m": 1.0, "hover_thrust": 0.4873}, "time_limit_s": 90.0}
    s = parse_scenario(doc, "<test>")
    log = tmp_path / f"drag-{drag_config is not None}.csv"
    cfg = SimConfig(record_every_s=None, assumed_hover_thrust=0.5, imu_rate_hz=250.0, estimate_hover=True,
                    drag_config=drag_config, flight_log=log)
    r = fly(s, load_law("product"), lambda sc: IdealSource(sc, sc.noise), cfg).result
    return r, read_flight_log(log)


def test_with_the_drag_known_the_hover_thrust_estimate_is_not_pulled_down_by_the_descent(tmp_path):
    r, log = _descent(tmp_path, DragConfig())
    assert r.landed and r.touchdown_error_m is not None and r.touchdown_error_m < 0.10  # type: ignore[attr-defined]
    fly_rows = log["phase"] == "fly"
    descending = fly_rows & (log["w_d"] > 0.15)
    assert descending.sum() > 100
    assert log["drag_valid"][descending].mean() > 0.8
    est = log["hover_thrust"][descending & log["hover_valid"]]
    assert abs(float(np.median(est)) - 0.4873) < 0.02
    assert np.mean(np.abs(est - 0.4873) < 0.05) > 0.9
    # Without it the drag is learnt as hover thrust: the estimate sinks in the descent.
    _, raw = _descent(tmp_path, None)
    raw_desc = (raw["phase"] == "fly") & (raw["w_d"] > 0.15) & raw["hover_valid"]
    assert raw["hover_thrust"][raw_desc].min() < 0.4873 - 0.08
    assert np.all(np.isnan(raw["drag_beta_m_s"]))
