"""What a visual landing needs from PX4 without RC, checked on the real PX4 SITL SIH with its default
parameters (skipped without ``PX4_SITL_BUILD``): it arms and takes off with no RC, accepts attitude offboard
(thrust at MPC_THR_HOVER holds height), and when the setpoint stream stops it leaves offboard by itself
(COM_OF_LOSS_T) for the COM_OBL_RC_ACT mode, with no RC parameter set: by default (COM_OBL_RC_ACT 0, Position,
which needs RC) that is Return; with COM_OBL_RC_ACT 4 it is Land."""

from __future__ import annotations

import asyncio
import os
import socket
import time

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import FlightMode

from tests.mavsdk_util import eventually
from tests.px4.sitl import Px4Sitl

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2

pytestmark = [pytest.mark.px4, pytest.mark.integration, pytest.mark.slow]
OFFBOARD_MAIN_MODE = 6
WATCH_S = 8.0


def px4_modes_after_cut(port: int, seconds: float) -> list[tuple[float, int, int]]:
    """(time since the cut, main mode, sub mode) of each PX4 heartbeat on the offboard link's port."""
    out = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("0.0.0.0", port))
        s.settimeout(0.2)
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            try:
                data, _ = s.recvfrom(65536)
            except TimeoutError:
                continue
            parser = mavlink2.MAVLink(None, 0, 0)
            parser.robust_parsing = True
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                    out.append((time.monotonic() - t0, (m.custom_mode >> 16) & 0xFF, (m.custom_mode >> 24) & 0xFF))
    return out


async def offboard_then_cut(px4: Px4Sitl) -> tuple[float, float, str]:
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await mavsdk.add_any_connection(px4.mavsdk_url)
        system = await mavsdk.first_autopilot(timeout_s=10.0)
        assert system is not None
        tel, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
        await eventually(tel.health, lambda h: h.is_home_position_ok and h.is_local_position_ok
                         and h.is_global_position_ok and h.is_armable, 30.0, "health all ok")
        await action.arm()
        await action.takeoff()
        await eventually(tel.position_velocity_ned, lambda p: -p.position.down_m > 1.5, 30.0, "climb")
        await eventually(tel.flight_mode, lambda m: FlightMode(m) is FlightMode.HOLD, 30.0, "Hold after takeoff")
        await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.5))
        await offboard.start()
        await eventually(tel.flight_mode, lambda m: FlightMode(m) is FlightMode.OFFBOARD, 3.0, "OFFBOARD")
        h0 = -(await tel.position_velocity_ned()).position.down_m
        await asyncio.sleep(3.0)
        h1 = -(await tel.position_velocity_ned()).position.down_m
        mode = FlightMode(await tel.flight_mode()).name
        return h0, h1, mode
    finally:
        mavsdk.destroy()  # the setpoint stream stops here


AUTO, RETURN, LAND = 4, 5, 6  # PX4 main mode AUTO and its sub modes


@pytest.mark.parametrize("expected", [
    pytest.param((AUTO, RETURN), id="default-COM_OBL_RC_ACT-0-falls-back-to-Return"),
    pytest.param((AUTO, LAND), id="COM_OBL_RC_ACT-4-Land", marks=pytest.mark.px4_params(COM_OBL_RC_ACT=4)),
])
def test_that_px4_flies_attitude_offboard_without_rc_and_leaves_it_when_the_stream_stops(
        px4_sitl: Px4Sitl, expected: tuple[int, int]) -> None:
    h0, h1, mode = asyncio.run(offboard_then_cut(px4_sitl))
    assert mode == "OFFBOARD"
    assert abs(h1 - h0) < 1.5, (h0, h1)  # thrust 0.5 ≈ SIH's hover thrust
    beats = px4_modes_after_cut(14540 + px4_sitl.instance, WATCH_S)
    assert beats, "no heartbeat after MAVSDK went away"
    left = [(t, main, sub) for t, main, sub in beats if main != OFFBOARD_MAIN_MODE]
    assert left, f"still in offboard {WATCH_S} s after the stream stopped: {beats}"
    # COM_OBL_RC_ACT 0 (Position) needs RC; without it PX4 falls back to Return (which climbs to RTL_RETURN_ALT):
    # a landing client wants Land (4) or Hold (5).
    assert (left[0][1], left[0][2]) == expected, beats
    print(f"left offboard {left[0][0]:.2f} s after the cut for main/sub mode {left[0][1]}/{left[0][2]}; "
          f"height {h0:.2f} -> {h1:.2f} m in 3 s of thrust 0.5")
