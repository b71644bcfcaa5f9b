"""Fidelity px4 against PX4 SITL (SIH): every row of the differential check (tools/mock_fidelity.py) within
20 % of PX4's measured figures, and the pieces behind them (estimator model, profiles, streams, switch).

The rows are simulated-time measurements in lockstep (``MockRuntime.advance``), deterministic for a seed.
"""

from __future__ import annotations

import importlib.util
import math
import random
import sys
from pathlib import Path
from types import ModuleType

import pytest

from sitl_mock import auto_profiles, estimator_model
from sitl_mock.cli import build_parser, default_scenario
from sitl_mock.config import ConfigError
from sitl_mock.estimator_model import EstimatorError, EstimatorParams
from sitl_mock.fidelity import Fidelity
from sitl_mock.mock_config import load_mock_config, parse_mock_config
from sitl_mock.runtime import MockRuntime
from sitl_mock.scenario import load_vehicle_params
from sitl_mock.telemetry import PX4_RATES_HZ

REPO = Path(__file__).resolve().parents[2]


def _tool() -> ModuleType:
    spec = importlib.util.spec_from_file_location("mock_fidelity", REPO / "tools" / "mock_fidelity.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["mock_fidelity"] = mod
    spec.loader.exec_module(mod)
    return mod


TOOL = _tool()


@pytest.fixture(scope="module")
def figures() -> dict[str, float]:
    return TOOL.measure(Fidelity.PX4, 1)  # type: ignore[no-any-return]


@pytest.mark.parametrize("row", sorted(TOOL.PX4))
def test_that_each_row_behaves_as_px4_sitl_within_20_percent(figures: dict[str, float], row: str):
    band = TOOL.PX4[row]
    assert TOOL.within(figures[row], band), f"{row}: mock {figures[row]:.3f}, PX4 {band}"


def test_that_the_within_check_can_fail():
    assert not TOOL.within(0.0, (0.3, 0.45)) and not TOOL.within(0.6, (0.3, 0.45))
    assert TOOL.within(0.25, (0.3, 0.45)) and TOOL.within(0.53, (0.3, 0.45))


def test_that_fidelity_ideal_keeps_the_exact_old_behaviour():
    h = TOOL.Harness.make(Fidelity.IDEAL, 1, spawn="air", height_m=5.15)
    h.run(3.0)
    st = h.rt.state
    last = h.local()[-1][1]
    assert last.z == pytest.approx(st.position_ned_m[2] - h.rt.home_ned_m[2], abs=2e-3)  # the truth (a tick ago)
    # STATUSTEXT and MISSION_CURRENT (the mission protocol's 1 Hz status, sent at both fidelities) are not streams.
    not_streams = {"STATUSTEXT", "MISSION_CURRENT"}
    assert {m.get_type() for _, m in h.received} <= set(h.rt.config.ideal_telemetry_rates_hz) | not_streams
    land = TOOL.land_profile(Fidelity.IDEAL, 1)
    assert land["land_speed_crawl_m_s"] == pytest.approx(0.7, abs=0.05)  # no crawl: MPC_LAND_SPEED to the end
    tko = TOOL.takeoff_profile(Fidelity.IDEAL, 1)
    assert tko["takeoff_start_s"] < 1.0  # no spool-up, no ramp


def test_that_hil_state_quaternion_is_sent_only_on_request_with_px4s_zero_time_stamp():
    h = TOOL.Harness.make(Fidelity.PX4, 1, spawn="air")
    h.run(1.0)
    assert not [m for _, m in h.received if m.get_type() == "HIL_STATE_QUATERNION"]
    assert h.rt.schedule.set_interval(115, 20000.0)
    h.run(1.0)
    hil = [m for _, m in h.received if m.get_type() == "HIL_STATE_QUATERNION"]
    assert 45 <= len(hil) <= 55 and all(m.time_usec == 0 for m in hil)
    lpos = [m for _, m in h.received if m.get_type() == "GLOBAL_POSITION_INT"][-1]
    truth_alt_mm = round((h.rt.config.origin.alt_amsl_m - h.rt.state.position_ned_m[2]) * 1000)
    assert abs(hil[-1].alt - truth_alt_mm) <= 20  # HIL is the truth …
    assert [m.time_usec for _, m in h.received if m.get_type() == "GPS_RAW_INT"][-1] == 0
    assert lpos.alt != hil[-1].alt  # … the position telemetry is the estimate


def test_that_px4_streams_include_what_log_tools_and_clients_read():
    h = TOOL.Harness.make(Fidelity.PX4, 1)
    h.run(3.0)
    types = {m.get_type() for _, m in h.received}
    for name in ("GPS_RAW_INT", "VFR_HUD", "DISTANCE_SENSOR", "ATTITUDE_TARGET", "ESTIMATOR_STATUS", "VIBRATION",
                 "TIMESYNC", "ALTITUDE", "GPS_GLOBAL_ORIGIN", "SCALED_PRESSURE"):
        assert name in types, name
    gps = [m for _, m in h.received if m.get_type() == "GPS_RAW_INT"][-1]
    assert gps.fix_type == 3 and gps.satellites_visible == 10
    dist = [m for _, m in h.received if m.get_type() == "DISTANCE_SENSOR"][-1]
    assert dist.current_distance == 0 and dist.orientation == 25  # SIH: resting on the ground reads 0
    assert load_mock_config().telemetry_rates_hz == PX4_RATES_HZ


def test_that_the_estimator_error_is_seeded_zero_when_ideal_and_drifts_only_in_flight():
    p = EstimatorParams()
    p.validate()

    def run(seed: int, flying: bool) -> EstimatorError:
        e, rng = EstimatorError(), random.Random(seed)
        for _ in range(2500):
            e = estimator_model.step(p, e, 0.004, flying, rng)
        return e

    assert run(3, True) == run(3, True) and run(3, True) != run(4, True)
    assert run(3, False).z_drift_m == 0.0 and run(3, True).z_drift_m != 0.0
    e = EstimatorError()
    assert estimator_model.step(EstimatorParams.ideal(), e, 0.004, True, random.Random(0)) == e
    fix = estimator_model.gps_sample(EstimatorParams.ideal(), (1.0, 2.0, -3.0), (0.0, 0.0, 0.0), random.Random(0))
    assert fix.position_ned_m == (1.0, 2.0, -3.0)
    with pytest.raises(ValueError, match="vel_tau_s"):
        EstimatorParams(vel_tau_s=0.0).validate()


def test_that_the_jerk_limited_trajectory_stops_at_its_target_without_overshoot():
    lim = auto_profiles.JerkLimits(1.5, 1.5, 4.0, 3.0, 4.0)
    s = auto_profiles.Axis1D(0.0)
    peak = 0.0
    for _ in range(3000):
        s = auto_profiles.track_position(s, -5.0, lim, 0.004)
        peak = min(peak, s.position)
        assert abs(s.velocity) <= 1.5 + 1e-9 and abs(s.acceleration) <= 4.0 + 1e-9
    assert s.position == pytest.approx(-5.0, abs=0.02) and peak >= -5.05
    assert auto_profiles.max_speed_from_distance(4.0, 0.5, 0.0) == 0.0
    v = auto_profiles.max_speed_from_distance(4.0, 0.5, 2.0)
    assert 0.0 < v < math.sqrt(2 * 0.5 * 2.0)  # below the pure-acceleration braking speed


def test_that_landing_crawls_below_mpc_land_alt3_only_with_a_distance_sensor():
    lp = auto_profiles.LandParams(10.0, 5.0, 1.0, 1.5, 0.7, 0.3)
    assert auto_profiles.land_speed(lp, 12.0, 12.0) == 1.5
    assert auto_profiles.land_speed(lp, 7.5, 7.5) == pytest.approx(1.1)
    assert auto_profiles.land_speed(lp, 0.8, 0.8) == 0.3
    assert auto_profiles.land_speed(lp, 0.8, None) == 0.7


def test_that_the_mock_flies_px4_sihs_vehicle_and_the_lockstep_keeps_its_own():
    v = default_scenario().vehicle
    assert v.drag_n_s_m == 1.0 and v.hover_thrust < 0.5  # SIH_KDV; true hover below MPC_THR_HOVER
    assert load_vehicle_params().drag_n_s_m != 1.0  # configs/vehicle.yaml is the lockstep sweep's


def test_that_the_fidelity_switch_is_validated_everywhere():
    assert Fidelity.parse("PX4") is Fidelity.PX4 and Fidelity.parse(Fidelity.IDEAL) is Fidelity.IDEAL
    with pytest.raises(ValueError, match="px4, ideal"):
        Fidelity.parse("sih")
    assert build_parser().parse_args(["--fidelity", "ideal"]).fidelity == "ideal"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--fidelity", "exact"])
    cfg = load_mock_config()
    with pytest.raises(ValueError, match="fidelity"):
        MockRuntime(default_scenario(), cfg, links=[], fidelity="exact")
    raw = {"origin": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_amsl_m": 400.0}, "physics_rate_hz": 250.0,
           "fidelity": "px4", "vehicle": {}, "telemetry_rates_hz": {}, "ideal_telemetry_rates_hz": {},
           "px4_params": {}, "links": []}
    assert parse_mock_config(raw, "(test)").fidelity is Fidelity.PX4
    with pytest.raises(ConfigError, match="fidelity"):
        parse_mock_config({**raw, "fidelity": "sih"}, "(test)")
    with pytest.raises(ConfigError, match=r"vehicle\.drag"):
        parse_mock_config({**raw, "vehicle": {"drag": 1.0}}, "(test)")
    with pytest.raises(ConfigError, match="hover_thrust"):
        parse_mock_config({**raw, "vehicle": {"hover_thrust": 1.5}}, "(test)")
