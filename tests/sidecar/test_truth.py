"""The side-car's pure core (sitl_mock/truth.py): clock map, frame conversion, prediction, contact, requests."""

from __future__ import annotations

import math
import os

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2

from sitl_mock.geodesy import GeoOrigin
from sitl_mock.geometry import quat_from_euler
from sitl_mock.mavlink_io import Codec
from sitl_mock.truth import (
    GROUND_PARAM,
    GROUND_PARAM_TRIES,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    AttitudeQuaternion,
    AutopilotHeartbeat,
    BadStateError,
    BootClockMap,
    ContactTracker,
    HilStateQuaternion,
    HomePosition,
    LocalPositionNed,
    StateReconstructor,
    StreamRequests,
    WorldPlacement,
    predict,
    state_from_hil,
    state_from_local,
)
from sitl_mock.vehicle import VehicleState

HOME = GeoOrigin(47.397742, 8.545594, 489.4)
PLACE = WorldPlacement((-5.0, 2.0, -0.15))
LEVEL = (1.0, 0.0, 0.0, 0.0)


def hil(n=0.0, e=0.0, d=0.0, q=LEVEL, v_cm=(0.0, 0.0, 0.0), sysid=1):
    lat, lon, alt = HOME.to_global((n, e, d))
    return HilStateQuaternion(sysid, 1, 0, q, (0.0, 0.0, 0.0), round(lat * 1e7), round(lon * 1e7),
                              round(alt * 1000), v_cm)


def home_msg(local=(0.0, 0.0, 0.0), sysid=1):
    return HomePosition(sysid, 1, round(HOME.lat_deg * 1e7), round(HOME.lon_deg * 1e7), round(HOME.alt_amsl_m * 1e3),
                        local)


def state(z, vz=0.0, t=0.0, x=0.0):
    return VehicleState(t, (x, 0.0, z), (0.0, 0.0, vz), LEVEL, (0.0, 0.0, 0.0), 0.0, False)


class TestBootClockMap:
    def test_that_the_offset_is_the_fastest_sample_in_the_window(self):
        c = BootClockMap(window_s=1.0)
        assert c.boot_us(5) is None
        c.observe(1_000_000, 500_000 + 3000)  # 3 ms in transit
        c.observe(1_010_000, 510_000 + 1000)  # 1 ms: the best
        c.observe(1_020_000, 520_000 + 5000)
        assert c.offset_us == 500_000 - 1000
        assert c.boot_us(600_000) == 600_000 + 499_000
        assert c.local_us(c.boot_us(600_000)) == 600_000
        c.observe(3_000_000, 2_500_000 + 4000)  # the old samples leave the window
        assert c.offset_us == 500_000 - 4000

    def test_that_a_reboot_starts_afresh(self):
        c = BootClockMap()
        c.observe(50_000_000, 1_000_000)
        c.observe(10_000, 2_000_000)  # the autopilot's clock stepped back: restarted
        assert c.resets == 1 and c.offset_us == 10_000 - 2_000_000


class TestConversions:
    def test_that_hil_state_lands_about_home_in_the_scenario_frame(self):
        q = quat_from_euler(0.1, -0.2, 1.0)
        s = state_from_hil(hil(3.0, -4.0, -7.0, q, (120.0, -50.0, 30.0)), HOME, PLACE, 12.5)
        assert s.position_ned_m == pytest.approx((-5.0 + 3.0, 2.0 - 4.0, -0.15 - 7.0), abs=0.02)
        assert s.velocity_ned_m_s == pytest.approx((1.2, -0.5, 0.3))
        assert s.attitude_q == pytest.approx(q, abs=1e-9) and s.time_s == 12.5

    def test_that_a_resting_vehicle_has_its_camera_at_gear_height(self):
        s = state_from_hil(hil(), HOME, PLACE, 0.0)
        assert s.position_ned_m == pytest.approx((-5.0, 2.0, -0.15), abs=1e-3)

    @pytest.mark.parametrize("bad", [
        dict(q=(math.nan, 0.0, 0.0, 0.0)), dict(q=(0.5, 0.0, 0.0, 0.0)), dict(v_cm=(math.inf, 0.0, 0.0))])
    def test_that_nan_and_non_rotations_are_refused(self, bad):
        with pytest.raises(BadStateError):
            state_from_hil(hil(**bad), HOME, PLACE, 0.0)

    def test_that_the_fallback_carries_the_position_to_the_attitude_time_about_home(self):
        att = AttitudeQuaternion(1, 1, 2040, LEVEL, (0.0, 0.0, 0.0))
        pos = LocalPositionNed(1, 1, 2000, (1.0, 1.0, -3.0), (2.0, 0.0, -1.0))
        home = home_msg((0.5, 0.0, 0.1))
        s = state_from_local(att, pos, home, PLACE)
        assert s.time_s == pytest.approx(2.04)
        assert s.position_ned_m == pytest.approx((-5.0 + 0.5 + 0.08, 2.0 + 1.0, -0.15 - 3.1 - 0.04))

    def test_that_predict_moves_forward_only_and_at_most_the_limit(self):
        s = VehicleState(1.0, (0.0, 0.0, -5.0), (1.0, 0.0, 0.5), LEVEL, (0.0, 0.0, 1.0), 0.0, False)
        p = predict(s, 1.05)
        assert p.position_ned_m == pytest.approx((0.05, 0.0, -4.975)) and p.time_s == 1.05
        assert p.attitude_q == pytest.approx(quat_from_euler(0.0, 0.0, 0.05))
        assert predict(s, 0.5).position_ned_m == s.position_ned_m
        assert predict(s, 3.0, max_dt_s=0.1).position_ned_m == pytest.approx((0.1, 0.0, -4.95))


class TestContact:
    def test_that_touchdown_reports_the_last_airborne_velocity(self):
        c = ContactTracker(0.15)
        _, ev, lifted = c.observe(state(-3.0, 0.5))
        assert ev is None and lifted and c.on_ground is False
        c.observe(state(-0.2, 0.3))
        _, ev, _ = c.observe(state(-0.17, 0.25))
        assert ev is None  # still moving down fast near the ground
        s, ev, _ = c.observe(state(-0.15, 0.0))
        assert ev is not None and ev.touchdown_velocity_ned_m_s == (0.0, 0.0, 0.25) and s.on_ground

    def test_that_a_start_on_the_ground_is_no_flight_until_liftoff(self):
        c = ContactTracker(0.15)
        assert c.observe(state(-0.15))[2] is False
        assert c.observe(state(-0.3, -0.5))[2] is False  # inside the liftoff band
        assert c.observe(state(-0.5, -0.5))[2] is True


class TestRequests:
    def test_the_order_refusal_and_retry(self):
        r = StreamRequests()
        assert r.next_request(0.0).param_name == GROUND_PARAM
        req = r.next_request(0.0)
        assert req.command == MAV_CMD_SET_MESSAGE_INTERVAL and req.params[:2] == (115.0, 20000.0)
        assert r.next_request(0.05) is None  # one command in flight
        r.on_ack(MAV_CMD_SET_MESSAGE_INTERVAL, 3)  # UNSUPPORTED: the fallback it is
        assert 115 in r.refused
        r.heard(31, 0.1)  # already streamed: not asked for
        req = r.next_request(0.1)
        assert req.params[0] == 32.0
        r.on_ack(MAV_CMD_SET_MESSAGE_INTERVAL, 0)
        req = r.next_request(0.2)
        assert req.command == MAV_CMD_REQUEST_MESSAGE and req.params[0] == 242.0
        r.heard(242, 0.25)
        assert r.next_request(0.25) is None  # HOME answered, ACK not yet: nothing
        assert r.next_request(0.3).param_name == GROUND_PARAM  # no answer: asked again
        assert r.next_request(0.6).param_name == GROUND_PARAM
        assert r.ground_param_tries == GROUND_PARAM_TRIES and not r.ground_param_settled  # the last may still come
        assert r.next_request(0.95) is None and r.ground_param_settled
        r.heard(31, 4.9)
        r.heard(32, 4.9)
        assert r.next_request(5.0) is None  # streams heard, HIL refused, home heard, parameter given up
        req = r.next_request(9.0)  # ATTITUDE_QUATERNION silent for 4 s: asked for again; HIL never
        assert req is not None and req.params[0] == 31.0


class TestReconstructor:
    def feed_ready(self, rec, ground=None):
        rec.on_message(AutopilotHeartbeat(1, 1, 12, 2), 0)
        rec.on_message(home_msg(), 0)
        rec.set_ground_altitude(ground)

    def test_that_only_the_autopilot_counts(self):
        rec = StateReconstructor(PLACE)
        assert rec.on_message(hil(), 1000) is None  # before any heartbeat
        rec.on_message(AutopilotHeartbeat(255, 190, 0, 6), 0)  # a GCS
        assert rec.sysid is None
        self.feed_ready(rec)
        rec.on_message(AttitudeQuaternion(1, 1, 1000, LEVEL, (0.0, 0.0, 0.0)), 1_000_000)
        assert rec.on_message(hil(sysid=7), 1_000_100) is None
        assert rec.stats.not_from_autopilot >= 2

    def test_that_hil_is_stamped_on_the_boot_clock_and_wins_over_the_fallback(self):
        rec = StateReconstructor(PLACE)
        self.feed_ready(rec)
        assert rec.on_message(hil(), 5_000_000) is None  # no boot-clock sample yet
        rec.on_message(LocalPositionNed(1, 1, 2000, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0)), 3_000_000)
        s = rec.on_message(hil(0.0, 0.0, -1.0), 3_010_000)
        assert s is not None and s.time_s == pytest.approx(2.010) and rec.source == "hil"
        assert rec.on_message(AttitudeQuaternion(1, 1, 2020, LEVEL, (0.0, 0.0, 0.0)), 3_020_000) is None

    def test_that_the_fallback_is_used_without_hil(self):
        rec = StateReconstructor(PLACE)
        self.feed_ready(rec)
        rec.on_message(LocalPositionNed(1, 1, 2000, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0)), 3_000_000)
        s = rec.on_message(AttitudeQuaternion(1, 1, 2010, LEVEL, (0.0, 0.0, 0.0)), 3_010_000)
        assert s is not None and rec.source == "local" and s.position_ned_m == pytest.approx((-5.0, 2.0, -1.15))
        bad = AttitudeQuaternion(1, 1, 2020, (math.nan, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        assert rec.on_message(bad, 3_020_000) is None and rec.stats.bad_states == 1

    def test_that_the_ground_parameter_sets_the_vertical_reference(self):
        rec = StateReconstructor(PLACE)
        self.feed_ready(rec, ground=HOME.alt_amsl_m - 0.5)  # EKF home 0.5 m above the true ground
        rec.on_message(LocalPositionNed(1, 1, 2000, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), 3_000_000)
        s = rec.on_message(hil(0.0, 0.0, 0.5), 3_010_000)  # resting on the true ground
        assert s.position_ned_m[2] == pytest.approx(-0.15, abs=2e-3)


class TestCodec:
    def frames(self):
        enc = mavlink2.MAVLink(None, 1, 1)
        q = [0.0, 1.0, 0.0, 0.0]
        return [
            enc.heartbeat_encode(2, 12, 0, 0, 3).pack(enc),
            enc.hil_state_quaternion_encode(0, q, 0.1, 0.2, 0.3, 473977420, 85455936, 489399, 10, -20, 30,
                                            0, 0, 0, 0, 0).pack(enc),
            enc.param_value_encode(GROUND_PARAM.encode(), 489.4, 9, 100, 5).pack(enc),
        ]

    def test_that_telemetry_decodes_to_the_side_cars_types(self):
        codec = Codec()
        msgs = codec.decode_telemetry(b"".join(self.frames()))
        assert [type(m).__name__ for m in msgs] == ["AutopilotHeartbeat", "HilStateQuaternion", "ParamValue"]
        h = msgs[1]
        assert h.attitude_q == (0.0, 1.0, 0.0, 0.0) and h.velocity_ned_cm_s == (10.0, -20.0, 30.0)
        assert (h.lat_e7, h.lon_e7, h.alt_mm, h.time_usec) == (473977420, 85455936, 489399, 0)
        assert msgs[2].name == GROUND_PARAM and msgs[2].value == pytest.approx(489.4, abs=1e-4)

    def test_that_corrupt_truncated_and_junk_input_is_counted_not_raised(self):
        codec = Codec()
        good = self.frames()[1]
        corrupt = good[:-1] + bytes([good[-1] ^ 0xFF])
        assert codec.decode_telemetry(corrupt) == []
        assert codec.decode_telemetry(good[:20]) == []
        assert codec.decode_telemetry(b"\x00\xff" * 50) == []
        assert codec.stats.bad_frames + codec.stats.truncated + codec.stats.undecodable >= 2
        assert len(codec.decode_telemetry(good)) == 1
