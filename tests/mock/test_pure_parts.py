"""Unit tests of the mock's pure parts: parameters, land detector, position controller, telemetry schedule
and builders, geodesy, codec and link URLs, mock.yaml loading."""

from __future__ import annotations

import math
import struct

import pytest

from sitl_mock.config import ConfigError
from sitl_mock.geodesy import GeoOrigin
from sitl_mock.geometry import body_z_ned, euler_from_quat
from sitl_mock.land_detector import LandDetector, LandDetectorInput, LandDetectorParams, LandStage
from sitl_mock.mavlink_io import Codec, InCommand, InHeartbeat, parse_link_url
from sitl_mock.mock_config import load_mock_config, parse_mock_config
from sitl_mock.poscontrol import PosControlState, PosGains, PosTarget, attitude_from_thrust_dir, update
from sitl_mock.px4_enums import FlightMode
from sitl_mock.px4_params import PARAM_TABLE, ParamError, ParamStore, spec
from sitl_mock.scenario import load_vehicle_params
from sitl_mock.telemetry import TelemetrySchedule, decode_param_wire, heartbeat, param_value
from sitl_mock.vehicle import initial_state

from .helpers import make_flight

LD = LandDetectorParams(0.25, 1.5, math.radians(20.0), 1.0, 0.12, 0.5, 0.08)


def sample(t_s: float, thrust: float, vz: float = 0.0, climb: bool = True, vsp: float | None = 0.7):
    return LandDetectorInput(round(t_s * 1e6), True, (0.0, 0.0, vz), (0.0, 0.0, 0.0), thrust, climb, vsp)


# ---------------------------------------------------------------- parameters
def test_that_the_table_has_the_parameters_the_issue_names():
    names = {s.name for s in PARAM_TABLE}
    assert {"MPC_THR_HOVER", "MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_DISARM_LAND",
            "MPC_LAND_SPEED", "LNDMC_Z_VEL_MAX", "LNDMC_XY_VEL_MAX", "LNDMC_ROT_MAX", "LNDMC_TRIG_TIME"} <= names
    assert all(len(n) <= 16 for n in names)


@pytest.mark.parametrize(("name", "value"), [("COM_OBL_RC_ACT", 2.5), ("NOPE", 1.0), ("COM_OBL_RC_ACT", math.nan)])
def test_that_a_parameter_set_that_cannot_be_stored_is_refused_and_leaves_the_value(name, value):
    store = ParamStore()
    before = {s.name: store.raw(s.name) for s in store}
    with pytest.raises(ParamError):
        store.set(name, value)
    assert before == {s.name: store.raw(s.name) for s in store}


@pytest.mark.parametrize(("name", "value", "used"), [("COM_OBL_RC_ACT", 42, 7), ("MPC_THR_HOVER", 0.95, 0.8),
                                                     ("MIS_TAKEOFF_ALT", math.nan, 2.5)])
def test_that_an_out_of_range_set_is_stored_as_px4_stores_it_and_used_constrained(name, value, used):
    store = ParamStore()
    store.set(name, value)
    raw = store.raw(name)
    assert raw == value or (math.isnan(raw) and math.isnan(value))
    assert store.get(name) == used and store.out_of_range() == [name]
    with pytest.raises(ParamError, match="outside"):  # at boot (mock.yaml, --param) the range is enforced
        ParamStore({name: 1e6})


def test_that_int_parameters_go_bytewise_on_the_wire_like_px4():
    msg = param_value(spec("COM_OBL_RC_ACT"), 4, 10, 2)
    assert struct.pack("<f", msg.fields["param_value"]) == struct.pack("<i", 4)
    assert decode_param_wire(msg.fields["param_value"], 6) == 4.0
    assert decode_param_wire(2.5, 9) == 2.5


# ---------------------------------------------------------------- land detector
def test_that_each_stage_takes_a_third_of_lndmc_trig_time():
    d = LandDetector(LD, landed=False)
    t, stages = 0.0, []
    while d.stage is not LandStage.LANDED:
        t += 0.004
        stages.append((round(t, 3), d.update(sample(t, 0.1))))
        assert t < 2.0
    firsts = {}
    for ts, st in stages:
        firsts.setdefault(st, ts)
    assert firsts[LandStage.GROUND_CONTACT] == pytest.approx(0.004 + 1 / 3, abs=0.005)
    assert firsts[LandStage.MAYBE_LANDED] == pytest.approx(0.004 + 2 / 3, abs=0.009)
    assert firsts[LandStage.LANDED] == pytest.approx(0.004 + 1.0, abs=0.013)


def test_that_the_detector_leaves_at_once_when_thrust_rises_and_needs_descent_in_climb_rate_modes():
    d = LandDetector(LD, landed=True)
    assert d.update(sample(0.0, 0.6)) is LandStage.IN_AIR
    d = LandDetector(LD, landed=False)
    for i in range(500):
        d.update(sample(i * 0.004, 0.1, vsp=0.0))  # no commanded descent: no ground contact (PX4)
    assert d.stage is LandStage.IN_AIR
    for i in range(500):
        d.update(sample(i * 0.004, 0.1, vz=0.5))  # moving down fast: not on the ground
    assert d.stage is LandStage.IN_AIR


def test_that_attitude_control_needs_thrust_below_manthr_min():
    d = LandDetector(LD, landed=False)
    for i in range(500):
        d.update(sample(i * 0.004, 0.15, climb=False, vsp=None))
    assert d.stage is LandStage.GROUND_CONTACT  # 0.15 > MPC_MANTHR_MIN + 0.01
    for i in range(500, 1000):
        d.update(sample(i * 0.004, 0.05, climb=False, vsp=None))
    assert d.stage is LandStage.LANDED


# ---------------------------------------------------------------- position controller
GAINS = PosGains(0.95, 1.0, 1.8, 0.4, 4.0, 2.0, 12.0, 3.0, 1.5, math.radians(45.0), 0.12, 1.0, 0.5, 9.80665)


def test_that_hover_at_the_setpoint_commands_hover_thrust_level():
    vp = load_vehicle_params()
    st = initial_state(vp, (1.0, 2.0, -5.0))
    out = update(GAINS, PosControlState(), st, PosTarget(position_ned_m=(1.0, 2.0, -5.0)), 0.004)
    assert out.command.thrust == pytest.approx(0.5)
    assert out.command.attitude_q is not None and body_z_ned(out.command.attitude_q)[2] == pytest.approx(1.0)


def test_that_the_tilt_is_limited_and_the_heading_kept():
    vp = load_vehicle_params()
    st = initial_state(vp, (0.0, 0.0, -5.0))
    out = update(GAINS, PosControlState(), st, PosTarget(position_ned_m=(100.0, 0.0, -5.0), yaw_rad=1.0), 0.004)
    q = out.command.attitude_q
    assert q is not None
    zb = body_z_ned(q)
    assert math.degrees(math.acos(zb[2])) == pytest.approx(45.0, abs=0.1)  # MPC_TILTMAX_AIR
    assert zb[0] < 0.0  # thrust (−z body) points north
    assert euler_from_quat(q)[2] == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("yaw", [-2.0, 0.0, 0.7, 3.1])
def test_that_attitude_from_thrust_dir_puts_body_z_where_asked_with_the_exact_yaw(yaw):
    zb = (0.3, -0.2, math.sqrt(1 - 0.13))
    q = attitude_from_thrust_dir(zb, yaw)
    assert body_z_ned(q) == pytest.approx(zb, abs=1e-9)
    assert euler_from_quat(q)[2] == pytest.approx(yaw, abs=1e-9)


# ---------------------------------------------------------------- telemetry
def test_that_set_message_interval_changes_stops_and_restores_a_stream():
    s = TelemetrySchedule({"ATTITUDE": 100.0})
    assert s.interval_us("ATTITUDE") == 10_000
    assert s.set_interval(30, 50_000) and s.interval_us("ATTITUDE") == 50_000
    sent = sum("ATTITUDE" in s.due(t) for t in range(0, 1_000_000, 4000))
    assert sent == 20
    assert s.set_interval(30, -1) and s.interval_us("ATTITUDE") is None
    assert s.set_interval(30, 0) and s.interval_us("ATTITUDE") == 10_000
    assert not s.set_interval(12345, 1000)
    with pytest.raises(ValueError, match="NOPE"):
        TelemetrySchedule({"NOPE": 1.0})


def test_that_the_heartbeat_carries_px4_identity_and_mode():
    f = make_flight(air=True)
    hb = heartbeat(f.ap).fields
    assert (hb["type"], hb["autopilot"], hb["base_mode"]) == (2, 12, 157)  # Hold armed: AUTO|GUIDED|STABILIZE
    assert hb["custom_mode"] == FlightMode.HOLD.custom_mode == (4 << 16) | (3 << 24)


def test_that_geodesy_round_trips_and_scales_right():
    o = GeoOrigin(47.397742, 8.545594, 488.0)
    lat, lon, alt = o.to_global((111.0, -50.0, -10.0))
    assert (lat - o.lat_deg) * 111195.0 == pytest.approx(111.0, rel=1e-3) and alt == pytest.approx(498.0)
    assert o.to_local(lat, lon, alt) == pytest.approx((111.0, -50.0, -10.0), abs=1e-6)


# ---------------------------------------------------------------- codec and config
def test_that_the_codec_round_trips_and_never_raises_on_junk():
    c = Codec()
    frame = c.encode(heartbeat(make_flight().ap))
    assert isinstance(c.decode(frame)[0], InHeartbeat)
    other = Codec(sysid=245, compid=190)
    from sitl_mock.telemetry import OutMsg

    cmd = other.encode(OutMsg("COMMAND_LONG", {"target_system": 1, "target_component": 1, "command": 400,
                                               "confirmation": 0, "param1": 1.0, "param2": math.nan,
                                               "param3": 0.0, "param4": 0.0, "param5": 0.0, "param6": 0.0,
                                               "param7": 0.0}))
    (m,) = c.decode(cmd)
    assert isinstance(m, InCommand) and m.src.sysid == 245 and math.isnan(m.request.params[1])
    assert c.decode(b"") == []
    for junk in (b"\xfd", b"\xfe" * 300, frame[:-1], frame[:5] + b"\x00" + frame[6:], bytes(range(256))):
        before = c.stats.total_bad
        assert c.decode(junk) == []
        assert c.stats.total_bad > before, junk  # every malformed datagram is counted


@pytest.mark.parametrize("url", ["udp://x:1", "udpin://:5", "udpout://h:0", "udpin://h:x", "udpin://h:70000"])
def test_that_bad_link_urls_are_refused_with_a_reason(url):
    with pytest.raises(ValueError, match="udp"):
        parse_link_url(url)


def test_that_mock_yaml_loads_and_bad_keys_are_named():
    cfg = load_mock_config()
    assert cfg.physics_rate_hz == 250.0 and cfg.telemetry_rates_hz["ATTITUDE"] >= 100.0
    data = {"origin": {"lat_deg": 0.0, "lon_deg": 0.0, "alt_amsl_m": 0.0}, "physics_rate_hz": 250.0,
            "fidelity": "px4", "vehicle": {}, "telemetry_rates_hz": {}, "ideal_telemetry_rates_hz": {},
            "px4_params": {"COM_OBL_RC_ACT": 11}, "links": []}
    with pytest.raises(ConfigError, match=r"x\.yaml: px4_params: COM_OBL_RC_ACT"):
        parse_mock_config(data, "x.yaml")
    with pytest.raises(ConfigError, match=r"x\.yaml: extra: unknown key"):
        parse_mock_config({**data, "px4_params": {}, "extra": 1}, "x.yaml")


def test_that_the_gyro_carries_the_models_noise_and_bias():
    import random
    import statistics

    from sitl_mock.telemetry import ImuModel

    vp = load_vehicle_params()
    imu = ImuModel(vp, random.Random(3))
    st = initial_state(vp, (0.0, 0.0, -5.0))
    imu.observe(st)
    samples = [imu.sample(st, 488.0) for _ in range(4000)]
    for i in range(3):
        g = [s.gyro_rad_s[i] for s in samples]
        assert statistics.fmean(g) == pytest.approx(vp.gyro_bias_rad_s[i], abs=4 * vp.gyro_noise_rad_s / 63)
        assert statistics.stdev(g) == pytest.approx(vp.gyro_noise_rad_s, rel=0.05)
    # Hovering level: the accelerometer reads −g along body z (specific force).
    assert statistics.fmean(s.accel_m_s2[2] for s in samples) == pytest.approx(-vp.gravity_m_s2, abs=0.01)


def test_that_body_ned_velocity_turns_with_the_heading():
    from sitl_mock.geometry import quat_from_euler
    from sitl_mock.poscontrol import PosTarget
    from sitl_mock.setpoints import PositionTarget, validate_position

    vp = load_vehicle_params()
    st = initial_state(vp, (1.0, 1.0, -5.0), yaw_rad=math.pi / 2)
    assert st.attitude_q == pytest.approx(quat_from_euler(0.0, 0.0, math.pi / 2))
    nan3 = (math.nan, math.nan, math.nan)
    t = validate_position(PositionTarget(8, 0b0101_1100_0111, nan3, (1.0, 0.0, 0.2), nan3, 0.0, 0.0), st)
    assert isinstance(t, PosTarget)
    assert t.velocity_ned_m_s == pytest.approx((0.0, 1.0, 0.2))  # forward = east when facing east
    assert t.yaw_rad is None and t.yaw_rate_rad_s == 0.0
