"""Acceptance: the watchdog (the control loop blocked, not crashed, mid-descent) and the pilot's takeover (a second
MAVLink client switches the mode to Hold mid-descent), against the mock over loopback UDP."""

from __future__ import annotations

import asyncio
import math
import socket
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from offboard.camera_io import UdpFrameSource
from offboard.client_config import load_client_config
from offboard.landing import Outcome, visual_landing
from offboard.link import Link
from offboard.pipeline import Tick
from sitl_mock.px4_enums import FlightMode
from sitl_mock.scenario import load_scenario

from .mock_thread import mock_in_thread

pytestmark = [pytest.mark.integration, pytest.mark.slow]
REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "configs" / "scenarios" / "fig1" / "fig1-v1-x-5-h7.yaml"
TEST_TIMEOUT_S = 90.0
TICK_S = 0.02  # one setpoint period at 50 Hz


def _after_offboard(mode_log):
    """The mode changes after the (first) switch into OFFBOARD."""
    i = next(k for k, c in enumerate(mode_log) if c.mode is FlightMode.OFFBOARD)
    return mode_log[i + 1:]


def _mid_descent(tick: Tick) -> bool:
    return tick.law is not None and tick.law.mode.value == "track" and tick.time_s > 4.0


async def _fly(mock_port: int, frames: UdpFrameSource, hook, **timeouts: float):
    cfg = load_client_config().with_timeouts(**timeouts)
    link = await Link.connect(f"udpout://127.0.0.1:{mock_port}", 10.0)
    try:
        await link.wait_for(lambda t: t.attitude is not None and t.armed and t.landed_state == "IN_AIR", 10.0,
                            "armed in the air")
        report = await visual_landing(link, frames, cfg, 1, block_hook=hook)
        return report, link.telemetry
    finally:
        await link.close()


def test_that_a_blocked_control_loop_is_taken_out_of_offboard_by_the_watchdog_and_lands(tmp_path):
    scenario = load_scenario(SCENARIO)

    async def run():
        frames = UdpFrameSource("127.0.0.1", 0)
        await frames.start()
        try:
            with mock_in_thread(scenario, frames.local_port, report_path=tmp_path / "r.json") as mock:
                blocked: dict[str, float] = {}

                def hook(tick: Tick) -> None:
                    if "t" not in blocked and _mid_descent(tick):
                        blocked["t"], blocked["mock_us"] = time.monotonic(), mock.time_us
                        time.sleep(3.0)  # blocks the event loop: no frame, no setpoint, no telemetry in Python

                report, _ = await _fly(mock.port, frames, hook, watchdog_s=0.5)
                assert report.outcome is Outcome.WATCHDOG, report
                changes = _after_offboard(mock.autopilot.mode_log)
                assert changes and changes[0].mode is FlightMode.LAND, changes
                left_after_s = (changes[0].time_us - blocked["mock_us"]) * 1e-6
                assert left_after_s <= 0.5 + TICK_S + 0.05, left_after_s  # timeout + one tick (+ UDP, scheduling)
                deadline = time.monotonic() + 30.0
                while mock.autopilot.armed and time.monotonic() < deadline:
                    await asyncio.sleep(0.1)
                assert not mock.autopilot.armed, "not disarmed after the watchdog's Land"
                # Never back in Offboard while armed. On the disarm PX4 (UserModeIntention::onDisarm) returns to the
                # last mode the user chose, Offboard here, disarmed: whether _fly returned before or after that
                # instant is the machine's timing (it failed CI once), so the disarmed entry is allowed.
                assert all(c.mode is not FlightMode.OFFBOARD or not c.armed for c in changes), changes
                result = mock.results[0]
                assert result.landed and not result.collided, result
                assert abs(result.touchdown_vertical_speed_m_s) < 1.0, result  # a controlled (Land mode) touchdown
        finally:
            frames.close()

    asyncio.run(asyncio.wait_for(run(), TEST_TIMEOUT_S))


def test_that_the_client_stops_commanding_at_once_when_a_pilot_takes_over(tmp_path):
    scenario = load_scenario(SCENARIO)

    async def run():
        frames = UdpFrameSource("127.0.0.1", 0)
        await frames.start()
        gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        gcs.bind(("127.0.0.1", 0))
        try:
            with mock_in_thread(scenario, frames.local_port) as mock:
                mav = mavlink2.MAVLink(None, 255, 190)
                sent: dict[str, float] = {}

                def hook(tick: Tick) -> None:
                    if "t" not in sent and _mid_descent(tick):
                        # A ground station's "Hold": DO_SET_MODE AUTO.LOITER (PX4 main 4, sub 3).
                        msg = mav.command_long_encode(1, 1, 176, 0, 1, 4, 3, math.nan, math.nan, math.nan, math.nan)
                        sent["t"] = time.monotonic()
                        gcs.sendto(msg.pack(mav), ("127.0.0.1", mock.port))

                report, telemetry = await _fly(mock.port, frames, hook)
                assert report.outcome is Outcome.TAKEOVER, report
                assert not report.failsafe, "the client must not switch modes after a takeover"
                seen = [t for t, m in telemetry.mode_changes if t > sent["t"] and m != "OFFBOARD"]
                assert seen, telemetry.mode_changes
                # Our own stream stopped within 0.1 s of the heartbeat that showed the new mode.
                assert report.setpoints_sent > 0
                assert report.last_setpoint_after_takeover_s <= 0.1, report
                last_setpoint_us = mock.autopilot.last_setpoint_us
                await asyncio.sleep(2.0)
                assert mock.autopilot.last_setpoint_us == last_setpoint_us, "setpoints still arriving after takeover"
                changes = _after_offboard(mock.autopilot.mode_log)
                assert changes and changes[0].mode is FlightMode.HOLD, changes
                assert all(c.mode is not FlightMode.OFFBOARD for c in changes), changes
                assert mock.autopilot.armed and not mock.state.on_ground  # the pilot's Hold: hovering
        finally:
            gcs.close()
            frames.close()

    asyncio.run(asyncio.wait_for(run(), TEST_TIMEOUT_S))
