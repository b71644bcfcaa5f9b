"""Issue 8, commander/navigator/protocol half: the mock behaves as PX4 SITL does, shown over loopback UDP with
pymavlink's codec as the client (and on the pure core where timing must be exact).

Latencies are measured on the mock's boot clock (``mock.time_us`` when a message arrives), not on the wall
clock, so machine load does not enter them.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import math
import struct
from collections.abc import Awaitable
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from sitl_mock.ftp import (
    CMD_LIST_DIRECTORY,
    CMD_OPEN_FILE_RO,
    CMD_READ_FILE,
    CMD_RESET_SESSIONS,
    ERR_FILE_NOT_FOUND,
    ERR_INVALID_SESSION,
    RSP_ACK,
    RSP_NAK,
    FtpServer,
    parse_reply,
)
from sitl_mock.mission import (
    ACCEPTED,
    INVALID_SEQUENCE,
    NO_SPACE,
    UNSUPPORTED,
    MissionItem,
    MissionProtocol,
)
from sitl_mock.px4_enums import FlightMode
from sitl_mock.runtime import MockRuntime
from sitl_mock.scenario import parse_scenario
from sitl_mock.setpoints import AttitudeTarget

from .helpers import NAN, PymavlinkClient, cmd, default_scenario, make_flight, open_client

pytestmark = pytest.mark.integration
SPEED = 4.0
HOVER = (0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5)
HOVER_TARGET = AttitudeTarget(7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5)


def at(height_m: float) -> Any:
    return parse_scenario({"name": f"at-{height_m}", "vehicle": {"position_ned_m": [0.0, 0.0, -height_m]},
                           "target": {"position_ned_m": [0.0, 0.0, 0.0]}}, "(test)")


def run(coro: Awaitable[None], timeout_s: float = 40.0) -> None:
    asyncio.run(asyncio.wait_for(coro, timeout_s))  # type: ignore[arg-type]


def sent_by_mock(tlog: Path, mock: MockRuntime, name: str) -> list[tuple[int, Any]]:
    """(boot time µs, message) of every ``name`` the mock sent, from its tlog (stamped when sent)."""
    conn = mavutil.mavlink_connection(str(tlog))
    out = []
    try:
        while (m := conn.recv_match(type=name)) is not None:
            if m.get_srcSystem() == 1:
                out.append((round(m._timestamp * 1e6) - mock._unix0_us, m))
    finally:
        conn.close()
    return out


class Stamped:
    """Records the mock's boot time at which each message reached the client."""

    def __init__(self, mock: MockRuntime, gcs: PymavlinkClient) -> None:
        self.mock, self.gcs = mock, gcs
        self.stamps: list[tuple[int, Any]] = []
        original = gcs.datagram_received

        def hook(data: bytes, addr: tuple[str, int]) -> None:
            n = len(gcs.received)
            original(data, addr)
            self.stamps.extend((mock.time_us, m) for _, m in gcs.received[n:])

        gcs.datagram_received = hook  # type: ignore[method-assign]

    def of(self, name: str) -> list[tuple[int, Any]]:
        return [(t, m) for t, m in self.stamps if m.get_type() == name]


async def connected(mock: MockRuntime) -> tuple[PymavlinkClient, Stamped]:
    gcs = await open_client(mock.port)
    stamped = Stamped(mock, gcs)
    gcs.send(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4))
    await gcs.wait_for("HEARTBEAT", timeout_s=3.0)
    return gcs, stamped


def close(gcs: PymavlinkClient) -> None:
    assert gcs.transport is not None
    gcs.transport.close()


# ---------------------------------------------------------------- 1. takeoff altitude semantics
def test_that_a_nan_takeoff_altitude_is_mis_takeoff_alt_and_an_amsl_one_is_flown_to():
    f = make_flight(MIS_TAKEOFF_ALT=2.0)
    f.command(cmd(400, 1.0))
    amsl_home = f.ap.config.origin.alt_amsl_m - f.ap.config.home_ned_m[2]
    assert f.command(cmd(22, NAN, NAN, NAN, NAN, NAN, NAN, amsl_home + 4.0)) == 0
    f.run_until(lambda f: f.ap.mode is FlightMode.HOLD, 15.0)
    f.run(3.0)
    assert f.ap.config.home_ned_m[2] - f.state.position_ned_m[2] == pytest.approx(4.0, abs=0.15)
    # NaN in the air: MIS_TAKEOFF_ALT above where the vehicle is (PX4's navigator).
    assert f.command(cmd(22)) == 0
    f.run_until(lambda f: f.ap.mode is FlightMode.HOLD, 15.0)
    f.run(3.0)
    assert f.ap.config.home_ned_m[2] - f.state.position_ned_m[2] == pytest.approx(6.0, abs=0.15)


async def takeoff_below_vehicle(tmp: Path) -> None:
    report = tmp / "r.json"
    async with MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=SPEED, report_path=report,
                           param_overrides={"COM_DISARM_PRFLT": 2.0}) as mock:
        gcs, _ = await connected(mock)
        try:
            assert (await gcs.command_long(400, 1.0)).result == 0
            assert (await gcs.command_long(22, 0, 0, 0, 0, 0, 0, 3.0)).result == 0  # MAVProxy's "takeoff 3"
            await gcs.wait_for("STATUSTEXT", lambda m: m.text == "Already higher than takeoff altitude", 2.0)
            await mock.wait_until(lambda: mock.autopilot.mode is FlightMode.HOLD, 2.0, "Hold")
            assert mock.autopilot.landed and mock.state.on_ground
            assert (await gcs.command_long(400, 0.0)).result == 0  # a landed vehicle may be disarmed
            assert not mock.autopilot.armed
            # And left alone, COM_DISARM_PRFLT disarms it.
            assert (await gcs.command_long(400, 1.0)).result == 0
            assert (await gcs.command_long(22, 0, 0, 0, 0, 0, 0, 3.0)).result == 0
            await mock.wait_until(lambda: not mock.autopilot.armed, 2.0 / SPEED + 3.0, "disarmed (PRFLT)")
            disarm = next(c for c in reversed(mock.autopilot.mode_log) if not c.armed)
            arm = next(c for c in reversed(mock.autopilot.mode_log) if c.armed and c.reason == "arm command")
            assert disarm.reason == "auto-disarm: no takeoff after arming"
            assert (disarm.time_us - arm.time_us) / 1e6 == pytest.approx(2.0, abs=0.05)  # COM_DISARM_PRFLT
            assert mock.autopilot.mode is FlightMode.HOLD and mock.state.on_ground
        finally:
            close(gcs)
    assert json.loads(report.read_text()) == []  # no bogus flights


def test_that_takeoff_below_the_vehicle_stays_on_the_ground_in_hold_and_disarms(tmp_path):
    run(takeoff_below_vehicle(tmp_path))


# ---------------------------------------------------------------- 2. PARAM_SET as PX4
async def param_set() -> None:
    async with MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=SPEED) as mock:
        gcs, st = await connected(mock)
        try:
            raw = struct.unpack("<f", struct.pack("<i", 42))[0]
            gcs.send(gcs.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", raw, 6))
            pv = await gcs.wait_for("PARAM_VALUE", lambda m: m.param_id == "COM_OBL_RC_ACT", 1.0)
            assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 42
            assert mock.params.raw("COM_OBL_RC_ACT") == 42 and mock.params.get_int("COM_OBL_RC_ACT") == 7
            gcs.send(gcs.mav.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, 9))
            err = await gcs.wait_for("PARAM_ERROR", lambda m: m.param_id == "NO_SUCH_PARAM", 1.0)
            assert err.error == 1  # DOES_NOT_EXIST
            gcs.send(gcs.mav.param_set_encode(1, 1, b"MPC_XY_CRUISE", 1.0, 2))  # UINT8: unsupported type
            err = await gcs.wait_for("PARAM_ERROR", lambda m: m.param_id == "MPC_XY_CRUISE", 1.0)
            assert err.error == 6  # TYPE_UNSUPPORTED
            gcs.send(gcs.mav.param_request_read_encode(1, 1, b"NOPE_NOPE", -1))
            err = await gcs.wait_for("PARAM_ERROR", lambda m: m.param_id == "NOPE_NOPE", 1.0)
            assert err.error == 1
            assert not st.of("STATUSTEXT") or all("Param" not in m.text for _, m in st.of("STATUSTEXT"))
        finally:
            close(gcs)


def test_that_param_set_stores_out_of_range_values_and_answers_at_once_like_px4():
    run(param_set())


# ---------------------------------------------------------------- 3. mission protocol
def item(seq: int, command: int = 16, frame: int = 6, alt: float = 5.0) -> MissionItem:
    return MissionItem(seq, frame, command, (0.0, 0.0, 0.0, NAN), 47.3977, 8.5456, alt)


def test_that_the_mission_protocol_uploads_downloads_and_refuses_like_px4():
    mp = MissionProtocol()
    gcs = (255, 190)
    r = mp.on_count(gcs, 2, 0)
    assert [(x.name, x.fields["seq"]) for x in r] == [("MISSION_REQUEST_INT", 0)]
    r = mp.on_item(gcs, item(1), True)  # out of order: asked again for 0
    assert (r[0].name, r[0].fields["seq"]) == ("MISSION_REQUEST_INT", 0)
    assert mp.on_item(gcs, item(0), True)[0].fields["seq"] == 1
    r = mp.on_item(gcs, item(1, 21), True)
    assert (r[0].name, r[0].fields["type"]) == ("MISSION_ACK", ACCEPTED) and len(mp.mission) == 2
    assert mp.on_request_list(gcs, 0)[0].fields["count"] == 2
    back = mp.on_request(gcs, 1, 0, True)[0]
    assert back.name == "MISSION_ITEM_INT" and back.fields["command"] == 21 and back.fields["x"] == 473977000
    assert mp.on_request(gcs, 0, 0, False)[0].name == "MISSION_ITEM"  # float request, float answer
    assert mp.on_request(gcs, 5, 0, True)[0].fields["type"] == INVALID_SEQUENCE
    assert mp.on_count(gcs, 10_000, 0)[0].fields["type"] == NO_SPACE
    mp.on_count(gcs, 1, 0)
    assert mp.on_item(gcs, item(0, 31337), True)[0].fields["type"] == UNSUPPORTED
    assert len(mp.mission) == 2  # a failed upload keeps the old mission
    mp.on_count(gcs, 1, 0)
    off_globe = MissionItem(0, 6, 16, (0.0, 0.0, 0.0, NAN), 123.0, 8.5, 5.0)
    assert mp.on_item(gcs, off_globe, True)[0].fields["type"] == 15  # INVALID_PARAM5_X
    assert len(mp.mission) == 2
    assert mp.on_clear_all(gcs, 0)[0].fields["type"] == ACCEPTED and mp.mission == ()


async def mission_wire() -> None:
    async with MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=SPEED,
                           param_overrides={"COM_DISARM_LAND": 0.5}) as mock:
        gcs, st = await connected(mock)
        try:
            cur = await gcs.wait_for("MISSION_CURRENT", timeout_s=2.0)
            assert cur.total == 65535 and cur.mission_state == 1  # PX4: no mission
            o = mock.config.origin
            lat, lon, _ = o.to_global((mock.home_ned_m[0] + 4.0, mock.home_ned_m[1], 0.0))
            items = [(22, 0.0, 0.0, 3.0), (16, lat, lon, 3.0), (21, lat, lon, 0.0)]
            gcs.send(gcs.mav.mission_count_encode(1, 1, len(items), 0))
            for seq, (command, la, lo, alt) in enumerate(items):
                req = await gcs.wait_for("MISSION_REQUEST_INT", lambda m, s=seq: m.seq == s, 1.0)
                assert req.target_system == 255
                gcs.send(gcs.mav.mission_item_int_encode(1, 1, seq, 6, command, 0, 1, 0, 0, 0, NAN,
                                                         round(la * 1e7), round(lo * 1e7), alt, 0))
            ack = await gcs.wait_for("MISSION_ACK", timeout_s=1.0)
            assert ack.type == 0
            # Not armed: Mission mode is accepted (a valid mission), arming then flies it.
            assert (await gcs.command_long(176, 1, 4, 4)).result == 0
            assert (await gcs.command_long(400, 1.0)).result == 0
            await mock.wait_until(lambda: not mock.autopilot.armed and mock.autopilot.mission_finished, 30.0,
                                  "mission flown, landed, disarmed")
            reached = sorted({m.seq for _, m in st.of("MISSION_ITEM_REACHED")})
            assert reached == [0, 1, 2]
            p, h = mock.state.position_ned_m, mock.home_ned_m
            assert math.hypot(p[0] - h[0] - 4.0, p[1] - h[1]) < 0.6 and mock.state.on_ground
            currents = [m for _, m in st.of("MISSION_CURRENT") if m.total == 3]
            assert {m.seq for m in currents} >= {0, 1, 2}
            # Set current, then clear.
            gcs.send(gcs.mav.mission_set_current_encode(1, 1, 1))
            await gcs.wait_for("MISSION_CURRENT", lambda m: m.seq == 1 and m.total == 3, 2.0)
            t = asyncio.get_running_loop().time()
            gcs.send(gcs.mav.mission_clear_all_encode(1, 1, 0))
            assert (await gcs.wait_for("MISSION_ACK", lambda m: m.type == 0, 1.0, after=t)) is not None
            assert mock.autopilot.mission == ()
        finally:
            close(gcs)


def test_that_a_landing_mission_is_uploaded_and_flown_with_current_and_reached_reports():
    run(mission_wire(), 60.0)


# ---------------------------------------------------------------- 4. heartbeat: 1 Hz, no extra, PX4 flags
async def heartbeat_timing(tmp: Path) -> None:
    tlog = tmp / "hb.tlog"
    async with MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=SPEED, tlog_path=tlog) as mock:
        gcs, _ = await connected(mock)
        try:
            assert (await gcs.command_long(400, 1.0)).result == 0
            await asyncio.sleep(0.4)
            assert (await gcs.command_long(176, 1, 4, 6)).result == 0  # Land, on the ground
            await asyncio.sleep(1.5)
        finally:
            close(gcs)
    hbs = sent_by_mock(tlog, mock, "HEARTBEAT")
    times = [t for t, _ in hbs]
    gaps = [(b - a) / 1e6 for a, b in itertools.pairwise(times)]
    assert len(gaps) >= 3 and all(abs(g - 1.0) < 0.01 for g in gaps), gaps  # no extra heartbeat on a change
    flags = {m.base_mode for _, m in hbs}
    assert flags <= {29, 157} and 157 in flags  # Hold/Land: AUTO|GUIDED|STABILIZE (+ARMED)
    # A change is seen at the next heartbeat, never before.
    arm = next(c for c in mock.autopilot.mode_log if c.reason == "arm command")
    seen = next(t for t, m in hbs if m.base_mode & 128)
    assert 0 < seen - arm.time_us <= 1_000_000 + mock.tick_us


def test_that_heartbeats_are_strictly_1hz_with_px4_base_mode_and_changes_wait_for_the_next(tmp_path):
    run(heartbeat_timing(tmp_path))


# ---------------------------------------------------------------- 5. STATUSTEXT chunks
async def long_statustext() -> None:
    async with MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=SPEED) as mock:
        gcs, st = await connected(mock)
        try:
            assert (await gcs.command_long(176, 1, 3, 0)).result == 0  # POSCTL: a long "not available" text
            await gcs.wait_for("STATUSTEXT", lambda m: m.chunk_seq == 1, 1.0)
            chunks = [m for _, m in st.of("STATUSTEXT") if m.id == st.of("STATUSTEXT")[-1][1].id]
            assert [m.chunk_seq for m in chunks] == [0, 1]
            text = "".join(m.text for m in chunks)
            assert text == "Switching to Position is currently not available: no manual control input"
            assert len(chunks[0].text) == 50
            ids = [m.id for _, m in st.of("STATUSTEXT")]
            assert len(set(ids)) == len({(m.id, m.chunk_seq) for _, m in st.of("STATUSTEXT")}) - 1
        finally:
            close(gcs)


def test_that_a_long_statustext_is_split_into_chunks_sharing_an_id():
    run(long_statustext())


# ---------------------------------------------------------------- 6. MAVLink FTP
def test_that_ftp_naks_like_px4_for_files_it_does_not_have():
    srv = FtpServer()

    def request(seq: int, opcode: int, data: bytes = b"") -> bytes:
        return struct.pack("<HBBBBBBI", seq, 0, opcode, len(data), 0, 0, 0, 0) + data

    seq, op, req, data = parse_reply(srv.reply(request(7, CMD_OPEN_FILE_RO, b"@PARAM/param.pck?withdefaults=1")))
    assert (seq, op, req, data) == (8, RSP_NAK, CMD_OPEN_FILE_RO, bytes([ERR_FILE_NOT_FOUND]))
    assert parse_reply(srv.reply(request(8, CMD_LIST_DIRECTORY, b"/")))[3] == bytes([ERR_FILE_NOT_FOUND])
    assert parse_reply(srv.reply(request(9, CMD_READ_FILE)))[3] == bytes([ERR_INVALID_SESSION])
    assert parse_reply(srv.reply(request(10, CMD_RESET_SESSIONS)))[1] == RSP_ACK
    again = srv.reply(request(10, CMD_RESET_SESSIONS))  # a repeat gets the same answer
    assert parse_reply(again)[:2] == (11, RSP_ACK)


async def ftp_wire() -> None:
    async with MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=SPEED) as mock:
        gcs, _ = await connected(mock)
        try:
            path = b"@PARAM/param.pck?withdefaults=1"
            payload = list(struct.pack("<HBBBBBBI", 0, 0, CMD_OPEN_FILE_RO, len(path), 0, 0, 0, 0) + path)
            gcs.send(gcs.mav.file_transfer_protocol_encode(0, 1, 1, payload + [0] * (251 - len(payload))))
            rsp = await gcs.wait_for("FILE_TRANSFER_PROTOCOL", timeout_s=1.0)
            assert (rsp.target_system, rsp.target_component) == (255, 190)
            assert parse_reply(bytes(rsp.payload))[1:] == (RSP_NAK, CMD_OPEN_FILE_RO, bytes([ERR_FILE_NOT_FOUND]))
        finally:
            close(gcs)


def test_that_ftp_is_answered_on_the_wire():
    run(ftp_wire())


# ---------------------------------------------------------------- 7. bad setpoints applied, counted, reported
async def bad_setpoints(tmp: Path) -> None:
    report = tmp / "r.json"
    async with MockRuntime(at(2.0), links=["udpin://127.0.0.1:0"], speed=SPEED, spawn="air",
                           report_path=report, param_overrides={"COM_OF_LOSS_T": 3.0}) as mock:
        gcs, _ = await connected(mock)
        try:
            gcs.send(gcs.mav.set_attitude_target_encode(*HOVER))
            assert (await gcs.command_long(176, 1, 6, 0)).result == 0
            for _ in range(40):  # thrust 1.5: full thrust, stays in Offboard (PX4)
                gcs.send(gcs.mav.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 1.5))
                await asyncio.sleep(0.02)
            assert mock.autopilot.mode is FlightMode.OFFBOARD and mock.state.velocity_ned_m_s[2] < -2.0
            await gcs.wait_for("STATUSTEXT", lambda m: "bad setpoints applied" in m.text, 1.0)
            while not mock.results:  # thrust below 0: zero thrust, falls and lands: the report says how many
                gcs.send(gcs.mav.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, -0.5))
                await asyncio.sleep(0.02)
        finally:
            close(gcs)
    r = json.loads(report.read_text())[0]["extra"]
    assert r["bad_setpoints_applied"] >= 40
    assert set(r["bad_setpoint_reasons"]) == {"thrust above 1: full thrust", "thrust below 0: zero thrust"}


def test_that_bad_setpoints_are_applied_like_px4_and_counted_in_the_report_and_statustext(tmp_path):
    run(bad_setpoints(tmp_path), 60.0)


# ---------------------------------------------------------------- 8. offboard loss with COM_OBL_RC_ACT 0
def test_that_offboard_loss_with_the_default_action_returns_lands_and_disarms():
    f = make_flight(air=True, height_m=10.0)  # the default scenario's start, 10 m above the target
    hover = HOVER_TARGET
    f.ap.offer_attitude_target(hover, f.time_us)
    f.command(cmd(176, 1, 6, 0))
    f.run(0.5, each=lambda f: f.ap.offer_attitude_target(hover, f.time_us))
    stop = f.time_us
    f.run_until(lambda f: f.ap.mode is FlightMode.RTL, 1.2)
    t = f.run_until(lambda f: not f.ap.armed, 40.0)
    total_s = (f.time_us - stop) / 1e6
    assert f.state.on_ground and f.touchdowns == 1
    # PX4 SITL (issue table): Return, then disarmed 16.4 s after the loss. The mock from 10 m: 18.2 s (no climb:
    # the cone rule keeps the current altitude at home; Land's speeds; land detector; COM_DISARM_LAND).
    print(f"offboard loss (COM_OBL_RC_ACT 0) -> disarmed {total_s:.2f} s")
    assert total_s == pytest.approx(16.4, rel=0.2), (total_s, t)


# ---------------------------------------------------------------- 9. latencies as a client sees them
async def loss_latency(tmp: Path) -> None:
    tlog = tmp / "loss.tlog"
    async with MockRuntime(at(4.0), links=["udpin://127.0.0.1:0"], speed=SPEED, spawn="air", tlog_path=tlog,
                           param_overrides={"COM_OBL_RC_ACT": 4}) as mock:
        gcs, st = await connected(mock)
        try:
            gcs.send(gcs.mav.set_attitude_target_encode(*HOVER))
            assert (await gcs.command_long(176, 1, 6, 0)).result == 0
            n = len(st.of("HEARTBEAT"))
            while len(st.of("HEARTBEAT")) < n + 2:  # stream at 50 Hz of mock time until a heartbeat
                gcs.send(gcs.mav.set_attitude_target_encode(*HOVER))
                await asyncio.sleep(0.02 / SPEED)
            for _ in range(2):  # and a little after it, so the cut falls just after a heartbeat
                gcs.send(gcs.mav.set_attitude_target_encode(*HOVER))
                await asyncio.sleep(0.02 / SPEED)
            last_sp = mock.autopilot.last_setpoint_us
            await gcs.wait_for("HEARTBEAT", lambda m: (m.custom_mode >> 24) == 6, 4.0)  # Land seen
        finally:
            close(gcs)
    seen = next(t for t, m in sent_by_mock(tlog, mock, "HEARTBEAT") if (m.custom_mode >> 24) == 6)
    text = next(t for t, m in sent_by_mock(tlog, mock, "STATUSTEXT") if "Failsafe activated" in m.text)
    assert last_sp is not None
    loss_to_seen = (seen - last_sp) / 1e6
    text_to_seen = (seen - text) / 1e6
    # PX4 SITL: 1.93 s from the loss and 0.85 s from its STATUSTEXT to the mode MAVSDK sees (COM_OF_LOSS_T 1 s
    # + commander's 10 Hz check + the wait for the 1 Hz heartbeat). With the stream cut just after a heartbeat
    # the mock is in the same phase:
    print(f"offboard loss -> Land seen {loss_to_seen:.3f} s, STATUSTEXT -> seen {text_to_seen:.3f} s")
    assert loss_to_seen == pytest.approx(1.93, rel=0.2)
    assert text_to_seen == pytest.approx(0.85, rel=0.2)


def test_that_offboard_loss_is_seen_after_the_loss_timeout_the_health_check_and_the_next_heartbeat(tmp_path):
    run(loss_latency(tmp_path))


async def arm_latency(tmp: Path) -> None:
    tlog = tmp / "arm.tlog"
    async with MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=SPEED, tlog_path=tlog) as mock:
        gcs, st = await connected(mock)
        try:
            n = len(st.of("HEARTBEAT"))
            while len(st.of("HEARTBEAT")) == n:
                await asyncio.sleep(0.002)
            assert (await gcs.command_long(400, 1.0)).result == 0  # right after a heartbeat
            await gcs.wait_for("HEARTBEAT", lambda m: m.base_mode & 128, 2.0)
        finally:
            close(gcs)
    text = next(t for t, m in sent_by_mock(tlog, mock, "STATUSTEXT") if m.text.startswith("Armed"))
    beats = sent_by_mock(tlog, mock, "HEARTBEAT")
    seen = next(t for t, m in beats if m.base_mode & 128)
    before = max(t for t, _ in beats if t <= text)
    print(f"armed STATUSTEXT -> armed heartbeat {(seen - text) / 1e6:.3f} s "
          f"(heartbeat before the arm -> armed heartbeat {(seen - before) / 1e6:.3f} s)")
    # PX4 SITL: 1.0 s when armed right after a heartbeat: the new state goes out with the next 1 Hz heartbeat,
    # none extra. Asserted on the mock's own heartbeat phase, so that a test process that sends the command
    # late (a loaded machine: once 0.72 s late in CI) does not fail it.
    assert (seen - before) / 1e6 == pytest.approx(1.0, rel=0.2)
    assert 0.0 < (seen - text) / 1e6 <= 1.2


def test_that_arming_is_seen_at_the_next_heartbeat(tmp_path):
    run(arm_latency(tmp_path))


# ---------------------------------------------------------------- 10. accepted, and what PX4 then does
async def accepted_but_unavailable() -> None:
    async with MockRuntime(at(5.0), links=["udpin://127.0.0.1:0"], speed=SPEED, spawn="air") as mock:
        gcs, _ = await connected(mock)
        try:
            gcs.send(gcs.mav.set_attitude_target_encode(*HOVER))
            await asyncio.sleep(1.5 / SPEED)  # the stream is stale now (COM_OF_LOSS_T 1 s)
            assert (await gcs.command_long(176, 1, 6, 0)).result == 0
            await gcs.wait_for("STATUSTEXT", lambda m: "Offboard is currently not" in m.text, 1.0)
            assert (await gcs.command_long(176, 1, 3, 0)).result == 0
            await gcs.wait_for("STATUSTEXT", lambda m: "Position is currently not" in m.text, 1.0)
            await asyncio.sleep(1.2 / SPEED)
            assert mock.autopilot.mode is FlightMode.HOLD
        finally:
            close(gcs)
    async with MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=SPEED) as mock:
        gcs, _ = await connected(mock)
        try:
            assert (await gcs.command_long(22)).result == 0  # disarmed: ACCEPTED, mode Takeoff
            await gcs.wait_for("HEARTBEAT", lambda m: (m.custom_mode >> 24) == 2 and not m.base_mode & 128, 2.0)
            assert (await gcs.command_long(400, 1.0)).result == 0  # arming in Takeoff takes off
            await mock.wait_until(lambda: mock.autopilot.mode is FlightMode.HOLD and not mock.state.on_ground,
                                  12.0, "took off")
        finally:
            close(gcs)


def test_that_unavailable_modes_are_accepted_and_ignored_and_takeoff_disarmed_is_accepted():
    run(accepted_but_unavailable())
