"""Regression tests for the reviewed defects of the mock (each failed before its fix):

1. ``--report`` keeps every touchdown after the scenario's time limit and beyond its divergence radius;
2. COMMAND_INT "unused" markers (x = y = INT32_MAX keeps the position, 0x7ff80000 is DENIED), non-global
   frames refused for location commands, COMMAND_LONG carrying INT32_MAX in params 5/6 DENIED;
3. the offboard-loss failsafe acts only while armed, and a disarm reverts the mode to the last one the user
   chose that does not prevent arming (PX4's UserModeIntention: Offboard stays Offboard);
4. a heartbeat at least every HEARTBEAT_WALL_PERIOD_S of *wall* time, whatever the speed factor;
5. home is the vehicle's resting point (camera at gear height) and the local frame is relative to it, while
   the ground-truth report still judges the true scenario-frame state;
6. every message addressed to another system is ignored and counted (the folded ``_for_us`` guard).
"""

from __future__ import annotations

import asyncio
import itertools
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from sitl_mock import runtime as runtime_module
from sitl_mock.px4_enums import FlightMode, MavResult
from sitl_mock.runtime import MockRuntime
from sitl_mock.scenario import parse_scenario
from sitl_mock.setpoints import AttitudeTarget, PositionTarget

from .helpers import NAN, Flight, cmd, make_flight, open_client

INT32_MAX = 2**31 - 1
NAN_AS_INT = 0x7FF80000
SET_MODE, LAND, REPOSITION = 176, 21, 192
HOVER = AttitudeTarget(7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5)
CUT = AttitudeTarget(7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.05)


def scenario(start: tuple[float, float, float] = (0.4, -0.3, -2.0), time_limit_s: float = 120.0) -> Any:
    return parse_scenario({"name": "fix-test", "vehicle": {"position_ned_m": list(start)},
                           "target": {"position_ned_m": [0.0, 0.0, 0.0]}, "time_limit_s": time_limit_s},
                          "(test)")


def stream(target: AttitudeTarget) -> Callable[[Flight], None]:
    def each(f: Flight) -> None:
        if f.time_us % 20_000 == 0:
            f.ap.offer_attitude_target(target, f.time_us)
    return each


# ---------------------------------------------------------------- 1. report after the time limit
async def hover_then_land(tmp_path: Path, start: tuple[float, float, float], time_limit_s: float) -> list[Any]:
    report = tmp_path / "r.json"
    async with MockRuntime(scenario(start, time_limit_s), links=["udpin://127.0.0.1:0"], speed=8.0, spawn="air",
                           report_path=report, param_overrides={"COM_DISARM_LAND": 0.5}) as mock:
        gcs = await open_client(mock.port)
        try:
            hover_s = min(time_limit_s + 0.5, 1.5)
            await mock.wait_until(lambda: mock.time_us > hover_s * 1e6, 5.0, "hovered")
            assert not mock.results  # neither hovering past the limit nor being far from the target ends it
            assert (await gcs.command_long(LAND)).result == 0
            await mock.wait_until(lambda: not mock.autopilot.armed, 10.0, "landed and disarmed")
        finally:
            assert gcs.transport is not None
            gcs.transport.close()
    return list(json.loads(report.read_text()))


@pytest.mark.integration
@pytest.mark.parametrize(("start", "limit"), [((0.4, -0.3, -2.0), 1.0), ((1200.0, 0.0, -2.0), 120.0)],
                         ids=["past-time-limit", "beyond-divergence-radius"])
def test_that_a_touchdown_after_the_time_limit_or_far_away_is_still_reported(tmp_path, start, limit):
    results = asyncio.run(asyncio.wait_for(hover_then_land(tmp_path, start, limit), timeout=30.0))
    assert [r["reason"] for r in results] == ["landed"]
    r = results[0]
    assert r["landed"] is True
    assert r["touchdown_error_m"] == pytest.approx(math.hypot(start[0], start[1]), abs=0.05)
    if limit < 10.0:
        assert r["time_s"] > limit and r["extra"]["exceeded_time_limit_s"] == limit


# ---------------------------------------------------------------- 2. COMMAND_INT markers and frames
async def markers() -> None:
    async with MockRuntime(scenario((3.0, 1.0, -5.0)), links=["udpin://127.0.0.1:0"], speed=4.0,
                           spawn="air") as mock:
        gcs = await open_client(mock.port)
        mav = gcs.mav
        try:
            async def command_int(frame: int, x: int, y: int, z: float) -> int:
                t = time.monotonic()
                gcs.send(mav.command_int_encode(1, 1, frame, REPOSITION, 0, 0, -1, 1, 0, NAN, x, y, z))
                ack = await gcs.wait_for("COMMAND_ACK", lambda m: m.command == REPOSITION, after=t)
                return int(ack.result)

            origin = mock.config.origin
            alt_7m = origin.alt_amsl_m + 7.0
            # INT32_MAX for x and y: "not set", keep the position and change only the altitude.
            assert await command_int(5, INT32_MAX, INT32_MAX, alt_7m) == MavResult.ACCEPTED
            await mock.wait_until(lambda: abs(mock.state.position_ned_m[2] + 7.0) < 0.2, 8.0, "climb to 7 m")
            p = mock.state.position_ned_m
            assert math.hypot(p[0] - 3.0, p[1] - 1.0) < 0.3  # not ~9000 km away
            # The NaN bit pattern sent as an integer: DENIED, nothing changes.
            before = mock.autopilot.mode_log[-1]
            assert await command_int(5, NAN_AS_INT, NAN_AS_INT, alt_7m) == MavResult.DENIED
            # Only one of the two set to INT32_MAX is no marker: 214.7° latitude is refused.
            assert await command_int(5, INT32_MAX, 0, alt_7m) == MavResult.DENIED
            # Location commands in a non-global frame (local NED, body, terrain) are refused.
            for frame in (1, 8, 10, 11):
                assert await command_int(frame, 10_000, 0, -2.0) == MavResult.DENIED, frame
            assert mock.autopilot.mode_log[-1] == before
            # COMMAND_LONG carrying INT32_MAX as a float in params 5 and 6: PX4 denies it.
            ack = await gcs.command_long(REPOSITION, -1, 1, 0, NAN, float(INT32_MAX), float(INT32_MAX), alt_7m)
            assert ack.result == MavResult.DENIED
            p = mock.state.position_ned_m
            assert math.hypot(p[0] - 3.0, p[1] - 1.0) < 0.3
        finally:
            assert gcs.transport is not None
            gcs.transport.close()


@pytest.mark.integration
def test_that_command_int_markers_and_non_global_frames_are_handled_like_px4():
    asyncio.run(asyncio.wait_for(markers(), timeout=30.0))


def test_that_the_codec_maps_int32_max_to_nan_and_flags_the_nan_pattern():
    from pymavlink.dialects.v20 import common as mavlink2

    from sitl_mock.mavlink_io import Codec, InCommand

    enc = mavlink2.MAVLink(None, 255, 190)
    codec = Codec()
    (keep,) = codec.decode(enc.command_int_encode(1, 1, 5, REPOSITION, 0, 0, -1, 1, 0, NAN, INT32_MAX, INT32_MAX,
                                                  500.0).pack(enc))
    assert isinstance(keep, InCommand) and keep.wire_error is None
    assert math.isnan(keep.request.params[4]) and math.isnan(keep.request.params[5])
    (deg,) = codec.decode(enc.command_int_encode(1, 1, 6, REPOSITION, 0, 0, -1, 1, 0, NAN, 473977420, 85455940,
                                                 5.0).pack(enc))
    assert isinstance(deg, InCommand)
    assert deg.request.params[4] == pytest.approx(47.397742) and deg.request.params[5] == pytest.approx(8.545594)
    (bad,) = codec.decode(enc.command_int_encode(1, 1, 5, REPOSITION, 0, 0, -1, 1, 0, NAN, NAN_AS_INT, NAN_AS_INT,
                                                 5.0).pack(enc))
    assert isinstance(bad, InCommand) and bad.wire_error is not None


# ---------------------------------------------------------------- 3. failsafe only while armed
def land_in_attitude_offboard() -> Flight:
    f = make_flight(air=True, height_m=1.0, COM_DISARM_LAND=0.5, COM_OBL_RC_ACT=4)
    f.ap.offer_attitude_target(HOVER, f.time_us)
    assert f.command(cmd(SET_MODE, 1, 6, 0)) is MavResult.ACCEPTED
    f.run_until(lambda f: f.state.on_ground, 5.0, each=stream(AttitudeTarget(7, HOVER.q, HOVER.body_rate_rad_s, 0.4)))
    f.run_until(lambda f: not f.ap.armed, 5.0, each=stream(CUT))  # the client cuts thrust: landed, disarmed
    return f


def test_that_the_offboard_loss_failsafe_never_fires_while_disarmed():
    f = land_in_attitude_offboard()
    assert f.ap.mode is FlightMode.OFFBOARD  # PX4 keeps Offboard after a disarm in Offboard
    f.events.clear()
    f.run(3.0)  # the client has stopped streaming
    assert not any("Failsafe" in getattr(e, "text", "") for e in f.events)
    assert f.ap.mode is FlightMode.OFFBOARD and f.ap.last_failsafe_us is None and not f.ap.armed
    # Arming in Offboard still needs a live stream; with one, the vehicle arms and the failsafe is armed too.
    assert f.command(cmd(400, 1.0)) is MavResult.TEMPORARILY_REJECTED
    f.ap.offer_attitude_target(CUT, f.time_us)
    assert f.command(cmd(400, 1.0)) is MavResult.ACCEPTED
    f.run(1.5)
    assert any("Failsafe activated" in getattr(e, "text", "") for e in f.events)


def test_that_a_disarm_after_land_reverts_to_the_mode_the_user_chose_like_px4():
    f = make_flight(air=True, height_m=1.0, COM_DISARM_LAND=0.5)
    f.ap.offer_attitude_target(HOVER, f.time_us)
    assert f.command(cmd(SET_MODE, 1, 6, 0)) is MavResult.ACCEPTED  # the user picks Offboard...
    assert f.command(cmd(LAND)) is MavResult.ACCEPTED  # ...then Land, which prevents arming
    f.run_until(lambda f: not f.ap.armed, 15.0)
    assert f.ap.mode is FlightMode.OFFBOARD  # UserModeIntention::onDisarm: back to Offboard, not Hold
    f.events.clear()
    f.run(2.0)
    assert not any("Failsafe" in getattr(e, "text", "") for e in f.events)
    g = make_flight(air=True, height_m=1.0, COM_DISARM_LAND=0.5)
    g.command(cmd(LAND))
    g.run_until(lambda g: not g.ap.armed, 15.0)
    assert g.ap.mode is FlightMode.HOLD  # the boot mode was the last armable one chosen


# ---------------------------------------------------------------- 4. heartbeat on the wall clock
async def slow_heartbeats() -> list[float]:
    async with MockRuntime(scenario(), links=["udpin://127.0.0.1:0"], speed=0.02) as mock:
        gcs = await open_client(mock.port)
        try:
            gcs.send(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4))
            await asyncio.sleep(2.4)
            return [t for t, m in gcs.received if m.get_type() == "HEARTBEAT"]
        finally:
            assert gcs.transport is not None
            gcs.transport.close()


@pytest.mark.integration
def test_that_heartbeats_keep_a_wall_clock_period_at_a_low_speed_factor():
    # At 0.02x the boot-clock 1 Hz heartbeat would come every 50 s of wall time: MAVSDK drops a link after 3 s.
    stamps = asyncio.run(asyncio.wait_for(slow_heartbeats(), timeout=10.0))
    assert len(stamps) >= 3
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    assert max(gaps) < runtime_module.HEARTBEAT_WALL_PERIOD_S + 0.3, gaps  # slack for a VM stall


# ---------------------------------------------------------------- 5. home and the local frame
def test_that_home_is_the_resting_point_and_local_position_reads_zero_on_the_ground():
    mock = MockRuntime(scenario((0.4, -0.3, -2.0)), links=["udpin://127.0.0.1:0"], spawn="ground")
    gear = mock.scenario.vehicle.gear_height_m
    assert mock.home_ned_m == pytest.approx((0.4, -0.3, -gear))
    lp = mock._build("LOCAL_POSITION_NED").fields
    assert (lp["x"], lp["y"], lp["z"]) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    odo = mock._build("ODOMETRY").fields
    assert (odo["x"], odo["y"], odo["z"]) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    gp = mock._build("GLOBAL_POSITION_INT").fields
    assert gp["relative_alt"] == 0
    assert gp["alt"] == round((mock.config.origin.alt_amsl_m + gear) * 1000.0)
    home = mock._build("HOME_POSITION").fields
    assert (home["x"], home["y"], home["z"]) == (0.0, 0.0, 0.0) and home["altitude"] == gp["alt"]
    air = MockRuntime(scenario((0.4, -0.3, -2.0)), links=["udpin://127.0.0.1:0"], spawn="air")
    assert air.home_ned_m == pytest.approx((0.4, -0.3, -gear))  # the ground point below an air spawn
    assert air._build("LOCAL_POSITION_NED").fields["z"] == pytest.approx(-(2.0 - gear))
    assert air._build("GLOBAL_POSITION_INT").fields["relative_alt"] == round((2.0 - gear) * 1000.0)


def test_that_local_position_setpoints_are_in_the_home_relative_frame():
    f = make_flight(air=True, height_m=5.0)
    home = (2.0, -1.0, -0.15)
    f.ap.config = type(f.ap.config)(f.ap.config.vehicle, f.ap.config.origin, home)
    sp = PositionTarget(1, 0b1001_1111_1000, (1.0, 1.0, -4.0), (NAN, NAN, NAN), (NAN, NAN, NAN), 0.0, NAN)
    assert f.ap.offer_position_target(sp, f.time_us)
    f.command(cmd(SET_MODE, 1, 6, 0))

    def each(f: Flight) -> None:
        f.ap.offer_position_target(sp, f.time_us)

    f.run(12.0, each=each)
    assert f.state.position_ned_m == pytest.approx((3.0, 0.0, -4.15), abs=0.1)  # home + local


async def land_on_ground_and_read_local(tmp_path: Path) -> tuple[dict[str, Any], Any]:
    report = tmp_path / "r.json"
    # Fidelity ideal: this is about the local frame's origin; at px4 the estimate's height drift after a
    # flight is added (tests/mock/test_fidelity_px4.py, rest_z_after_flight_m).
    async with MockRuntime(scenario((0.4, -0.3, -2.0)), links=["udpin://127.0.0.1:0"], speed=8.0, spawn="air",
                           report_path=report, param_overrides={"COM_DISARM_LAND": 0.5}, fidelity="ideal") as mock:
        gcs = await open_client(mock.port)
        try:
            assert (await gcs.command_long(LAND)).result == 0
            await mock.wait_until(lambda: not mock.autopilot.armed, 10.0, "landed and disarmed")
            # Sent after the disarm by the mock's clock (under load the client's socket queue lags behind).
            ms = mock.time_us // 1000
            lp = await gcs.wait_for("LOCAL_POSITION_NED", lambda m: m.time_boot_ms >= ms, 5.0)
            gp = await gcs.wait_for("GLOBAL_POSITION_INT", lambda m: m.time_boot_ms >= ms, 5.0)
        finally:
            assert gcs.transport is not None
            gcs.transport.close()
    return json.loads(report.read_text())[0], (lp, gp)


@pytest.mark.integration
def test_that_a_landed_vehicle_reads_zero_height_while_the_report_keeps_ground_truth(tmp_path):
    r, (lp, gp) = asyncio.run(asyncio.wait_for(land_on_ground_and_read_local(tmp_path), timeout=30.0))
    assert abs(lp.z) < 0.01 and abs(gp.relative_alt) <= 10  # PX4 reads ~0 on the ground, not -0.15 m
    assert abs(lp.x) < 0.05 and abs(lp.y) < 0.05  # landed where home is
    assert r["landed"] is True
    assert r["touchdown_error_m"] == pytest.approx(0.5, abs=0.02)  # true (0.4, -0.3) from the target


# ---------------------------------------------------------------- 6. addressed messages for someone else
async def not_for_us() -> None:
    async with MockRuntime(scenario(), links=["udpin://127.0.0.1:0"], speed=4.0, spawn="air") as mock:
        gcs = await open_client(mock.port)
        mav = gcs.mav
        try:
            others = [
                mav.command_long_encode(2, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0),
                mav.command_int_encode(1, 7, 5, 21, 0, 0, 0, 0, 0, 0, 0, 0, 0),
                mav.set_attitude_target_encode(0, 2, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5),
                mav.set_position_target_local_ned_encode(0, 1, 9, 1, 0b110111000111, 0, 0, 0, 1, 0, 0, 0, 0, 0,
                                                         0, 0),
                mav.param_request_list_encode(3, 1),
                mav.param_request_read_encode(2, 0, b"MPC_LAND_SPEED", -1),
                mav.param_set_encode(2, 1, b"MPC_LAND_SPEED", 0.5, 9),
            ]
            for m in others:
                gcs.send(m)
            await asyncio.sleep(0.3)
            assert mock.stats.not_for_us == len(others)
            assert not gcs.of_type("COMMAND_ACK") and not gcs.of_type("PARAM_VALUE")
            assert mock.autopilot.armed and mock.autopilot.last_setpoint_us is None
            assert mock.params.get("MPC_LAND_SPEED") == pytest.approx(0.7)
        finally:
            assert gcs.transport is not None
            gcs.transport.close()


@pytest.mark.integration
def test_that_every_message_addressed_to_another_system_is_ignored_and_counted():
    asyncio.run(asyncio.wait_for(not_for_us(), timeout=20.0))
