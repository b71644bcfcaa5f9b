"""The wire, checked without MAVSDK: a plain pymavlink client commands the mock, pymavlink's
``interpret_px4_mode`` decodes every mode it reports (and agrees with MAVSDK's name for it), and bad input
— junk bytes, truncated and corrupt frames, unknown ids, NaN/inf/zero-quaternion/out-of-range setpoints,
commands for another system — is counted and dropped without reaching the physics."""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import random
import struct
import time

import pytest
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import FlightMode
from pymavlink import mavutil
from pymavlink.generator.mavcrc import x25crc

from sitl_mock.mavlink_io import InPing
from sitl_mock.px4_enums import FlightMode as MockMode
from sitl_mock.runtime import MockRuntime

from .helpers import NAN, default_scenario, open_client
from .test_mavsdk_acceptance import eventually, mavsdk_to

pytestmark = pytest.mark.integration
SPEED = 4.0
# pymavlink's PX4 mode names → MAVSDK's FlightMode names.
ORACLE_TO_MAVSDK = {"LOITER": "HOLD", "TAKEOFF": "TAKEOFF", "OFFBOARD": "OFFBOARD", "RTL": "RETURN_TO_LAUNCH",
                    "LAND": "LAND"}


def oracle(hb: object) -> str:
    return str(mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode))  # type: ignore[attr-defined]


async def modes() -> None:
    async with MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=SPEED,
                           param_overrides={"RTL_RETURN_ALT": 3.0}) as mock, mavsdk_to(mock.port) as system:
        tel = TelemetryAsync(system)
        gcs = await open_client(mock.port)
        try:
            gcs.send(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4))  # a GCS says hello; the mock now answers it
            hb = await gcs.wait_for("HEARTBEAT")
            assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
            assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4 and hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
            assert oracle(hb) == "LOITER"
            seen: list[str] = []

            async def expect(name: str, after: float) -> None:
                # The next 1 Hz heartbeat (PX4 sends none extra on a change): within 1 s of mock time.
                hb = await gcs.wait_for("HEARTBEAT", lambda m: oracle(m) == name, 1.0 / SPEED + 0.5, after=after)
                assert hb is not None
                await eventually(tel.flight_mode, lambda m: FlightMode(m).name == ORACLE_TO_MAVSDK[name], 3.0,
                                 f"MAVSDK shows {ORACLE_TO_MAVSDK[name]}")
                seen.append(name)

            ack = await gcs.command_long(400, 1.0)
            assert ack.result == 0 and (ack.target_system, ack.target_component) == (255, 190)
            armed_hb = await gcs.wait_for("HEARTBEAT", lambda m: m.base_mode & 128, 1.0 / SPEED + 0.5)
            assert armed_hb.base_mode == 157  # PX4 in Hold: CUSTOM | AUTO | GUIDED | STABILIZE | ARMED
            t = time.monotonic()
            assert (await gcs.command_long(22)).result == 0
            await expect("TAKEOFF", t)
            await mock.wait_until(lambda: mock.autopilot.mode is MockMode.HOLD, 5.0, "takeoff complete")
            await expect("LOITER", t)
            # Offboard without a stream: ACCEPTED but the mode stays Hold (PX4 SITL); with one it switches.
            assert (await gcs.command_long(176, 1, 6, 0)).result == 0
            await gcs.wait_for("STATUSTEXT", lambda m: "Offboard is currently not available" in m.text, 1.0)
            assert mock.autopilot.mode is MockMode.HOLD
            async def stream() -> None:
                while True:  # a live setpoint stream at 20 Hz, like MAVSDK's
                    gcs.send(gcs.mav.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5))
                    await asyncio.sleep(0.05)

            streamer = asyncio.create_task(stream())
            try:
                await asyncio.sleep(0.06)
                t = time.monotonic()
                assert (await gcs.command_long(176, 129, 6, 0)).result == 0
                await expect("OFFBOARD", t)
            finally:  # stopped even when an assertion above fails, so no task outlives the test
                streamer.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await streamer
            t = time.monotonic()
            assert (await gcs.command_long(176, 1, 3, 0)).result == 0  # POSCTL needs a pilot: ACCEPTED, no change
            assert mock.autopilot.mode is MockMode.OFFBOARD
            assert (await gcs.command_long(20)).result == 0
            await expect("RTL", t)
            t = time.monotonic()
            assert (await gcs.command_long(21)).result == 0
            await expect("LAND", t)
            assert (await gcs.command_long(31999)).result == 3  # UNSUPPORTED
            # Every heartbeat the mock sent decodes to a mode name MAVSDK knows.
            names = {oracle(m) for m in gcs.of_type("HEARTBEAT")}
            assert names <= set(ORACLE_TO_MAVSDK), names
            assert seen == ["TAKEOFF", "LOITER", "OFFBOARD", "RTL", "LAND"]
        finally:
            assert gcs.transport is not None
            gcs.transport.close()


def test_that_pymavlink_commands_the_mock_and_decodes_every_mode_as_mavsdk_names_it():
    asyncio.run(asyncio.wait_for(modes(), timeout=40.0))


def frame_with_unknown_id(msgid: int = 9999) -> bytes:
    payload = b"\x01\x02\x03"
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 255, 190, msgid & 0xFFFF, msgid >> 16)
    crc = x25crc(header[1:] + payload)  # no CRC_EXTRA exists for an unknown id
    return header + payload + struct.pack("<H", crc.crc)


async def bad_input() -> None:
    async with MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=SPEED, spawn="air",
                           param_overrides={"COM_OF_LOSS_T": 1.0}) as mock:
        gcs = await open_client(mock.port)
        ap = mock.autopilot
        try:
            rng = random.Random(7)
            good = gcs.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(gcs.mav)
            corrupt = bytearray(good)
            corrupt[12] ^= 0x55
            for _ in range(50):
                gcs.send_raw(rng.randbytes(rng.randint(1, 300)))
            gcs.send_raw(os.urandom(0))
            gcs.send_raw(good[: len(good) // 2])  # truncated
            gcs.send_raw(bytes(corrupt))  # bad CRC
            gcs.send_raw(frame_with_unknown_id())
            bad_setpoints = [
                gcs.mav.set_attitude_target_encode(0, 1, 1, 7, [NAN, 0, 0, 0], 0, 0, 0, 0.5),
                gcs.mav.set_attitude_target_encode(0, 1, 1, 7, [math.inf, 0, 0, 0], 0, 0, 0, 0.5),
                gcs.mav.set_attitude_target_encode(0, 1, 1, 7, [0, 0, 0, 0], 0, 0, 0, 0.5),
                gcs.mav.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 1.7),
                gcs.mav.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, -0.2),
                gcs.mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0b110111000111, 0, 0, 0, NAN, 0, 0,
                                                             0, 0, 0, 0, 0),
            ]
            for m in bad_setpoints:
                gcs.send(m)
            # A command for system 2 is ignored: no ACK, counted.
            gcs.send(gcs.mav.command_long_encode(2, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0))
            await asyncio.sleep(0.3)
            assert not gcs.of_type("COMMAND_ACK")
            assert ap.armed and mock.stats.not_for_us == 1
            stats = mock.codec.stats
            assert stats.bad_frames >= 50 and stats.unknown_ids >= 1  # junk may also look like unknown ids
            # The NaN position target is rejected; the attitude targets are applied as PX4 applies them (outside
            # Offboard they reach nothing), each counted.
            assert ap.counters.rejected_setpoints == 1 and ap.counters.bad_setpoints == 5
            # Still answering, still flying level in Hold, with finite state.
            assert (await gcs.command_long(400, 1.0)).result == 0
            st = mock.state
            assert all(math.isfinite(x) for x in (*st.position_ned_m, *st.velocity_ned_m_s, *st.attitude_q))
            assert abs(st.position_ned_m[2] + 10.0) < 0.2 and ap.mode is MockMode.HOLD
            sys_status = await gcs.wait_for("SYS_STATUS", lambda m: m.errors_comm >= 52, 2.0)
            assert sys_status is not None

            # In offboard, a stream of NaN-position setpoints does not keep offboard alive.
            gcs.send(gcs.mav.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5))
            assert (await gcs.command_long(176, 1, 6, 0)).result == 0
            last = ap.last_setpoint_us
            t0 = time.monotonic()
            while ap.mode is MockMode.OFFBOARD and time.monotonic() - t0 < 2.0:
                gcs.send(gcs.mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0b110111000111, 0, 0, 0, NAN,
                                                                      0, 0, 0, 0, 0, 0, 0))
                await asyncio.sleep(0.02)
            assert ap.mode is MockMode.RTL  # COM_OBL_RC_ACT 0 (Position) without RC: PX4 falls back to Return
            assert ap.last_setpoint_us == last
        finally:
            assert gcs.transport is not None
            gcs.transport.close()


def test_that_bad_input_is_counted_and_never_reaches_the_physics():
    asyncio.run(asyncio.wait_for(bad_input(), timeout=30.0))


async def services() -> None:
    async with MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=SPEED, spawn="air") as mock:
        gcs = await open_client(mock.port)
        try:
            # TIMESYNC: a request (tc1 = 0) is answered with the mock's clock, echoing ts1.
            gcs.send(gcs.mav.timesync_encode(0, 123456789))
            ts = await gcs.wait_for("TIMESYNC", lambda m: m.ts1 == 123456789)
            assert ts.tc1 > 0 and abs(ts.tc1 / 1e3 - mock.time_us) < 0.5e6
            gcs.send(gcs.mav.ping_encode(42, 7, 0, 0))
            ping = await gcs.wait_for("PING", lambda m: m.seq == 7)
            assert (ping.target_system, ping.target_component, ping.time_usec) == (255, 190, 42)
            # The test hook drops chosen input before the autopilot sees it.
            mock.input_filter = lambda m: isinstance(m, InPing)
            gcs.send(gcs.mav.ping_encode(43, 8, 0, 0))
            with pytest.raises(TimeoutError):
                await gcs.wait_for("PING", lambda m: m.seq == 8, timeout_s=0.3)
            assert mock.stats.dropped_by_filter == 1
            mock.input_filter = None
            # Default rates (PX4's onboard link) arrive over the wire (counted per second of mock time).
            n0 = {k: len(gcs.of_type(k)) for k in ("ATTITUDE_QUATERNION", "HIGHRES_IMU", "LOCAL_POSITION_NED")}
            t0 = mock.time_us
            await asyncio.sleep(0.5)
            sim_s = (mock.time_us - t0) / 1e6
            for name, hz in (("ATTITUDE_QUATERNION", 50.0), ("HIGHRES_IMU", 50.0), ("LOCAL_POSITION_NED", 30.0)):
                assert (len(gcs.of_type(name)) - n0[name]) / sim_s == pytest.approx(hz, rel=0.1), name
            # SET_MESSAGE_INTERVAL: ATTITUDE from 100 Hz to 10 Hz (of mock time).
            assert (await gcs.command_long(511, 30, 100_000)).result == 0
            t0, n0 = mock.time_us, mock.stats.sent_by_name["ATTITUDE"]
            await asyncio.sleep(0.5)
            rate = (mock.stats.sent_by_name["ATTITUDE"] - n0) / ((mock.time_us - t0) / 1e6)
            assert rate == pytest.approx(10.0, abs=1.5)
            assert (await gcs.command_long(511, 99999, 1000)).result == 3  # not a stream: UNSUPPORTED
            # REQUEST_MESSAGE: HOME_POSITION and AUTOPILOT_VERSION, each after its ACK.
            t = time.monotonic()
            assert (await gcs.command_long(512, 242)).result == 0
            home = await gcs.wait_for("HOME_POSITION", after=t)
            assert home.latitude == round(mock.config.origin.lat_deg * 1e7)
            assert (await gcs.command_long(512, 148)).result == 0
            ver = await gcs.wait_for("AUTOPILOT_VERSION")
            assert ver.capabilities & mavutil.mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            assert ver.capabilities & mavutil.mavlink.MAV_PROTOCOL_CAPABILITY_FTP  # PX4 sets it; the mock answers FTP
            # COMMAND_INT DO_REPOSITION (what MAVSDK's goto_location sends): fly 3 m north, stay at 10 m AMSL+.
            lat, lon, alt = mock.config.origin.to_global((3.0, 0.0, -10.0))
            t = time.monotonic()
            gcs.send(gcs.mav.command_int_encode(1, 1, 0, 192, 0, 0, -1, 1, 0, NAN, round(lat * 1e7),
                                                round(lon * 1e7), alt))
            ack = await gcs.wait_for("COMMAND_ACK", lambda m: m.command == 192, after=t)
            assert ack.result == 0
            await mock.wait_until(lambda: abs(mock.state.position_ned_m[0] - 3.0) < 0.2, 5.0, "reposition")
            # Parameters: the whole list; a set with the wrong type gets PARAM_ERROR TYPE_MISMATCH (PX4 main) and
            # the value stays; one of the right type is stored and echoed.
            t = time.monotonic()
            gcs.send(gcs.mav.param_request_list_encode(1, 1))
            await gcs.wait_for("PARAM_VALUE", lambda m: m.param_index == len(mock.params) - 1, after=t)
            assert len({m.param_id for m in gcs.of_type("PARAM_VALUE")}) == len(mock.params)
            t = time.monotonic()
            gcs.send(gcs.mav.param_set_encode(1, 1, b"MPC_LAND_SPEED", 0.5, 6))  # REAL32 sent as INT32
            err = await gcs.wait_for("PARAM_ERROR", lambda m: m.param_id == "MPC_LAND_SPEED", after=t)
            assert err.error == 7 and mock.params.get("MPC_LAND_SPEED") == pytest.approx(0.7)
            t = time.monotonic()
            gcs.send(gcs.mav.param_set_encode(1, 1, b"MPC_LAND_SPEED", 0.5, 9))
            pv = await gcs.wait_for("PARAM_VALUE", lambda m: m.param_id == "MPC_LAND_SPEED", after=t)
            assert pv.param_value == pytest.approx(0.5) and mock.params.get("MPC_LAND_SPEED") == pytest.approx(0.5)
        finally:
            assert gcs.transport is not None
            gcs.transport.close()


def test_that_timesync_ping_intervals_requests_reposition_and_params_work_on_the_wire():
    asyncio.run(asyncio.wait_for(services(), timeout=30.0))
