"""Acceptance: the offboard-loss failsafe, with the setpoint stream really stopped.

MAVSDK re-sends the last setpoint every 50 ms by itself while it lives, so the only honest way to stop the
stream from the client side is to stop MAVSDK: the test destroys the Mavsdk instance that flew offboard
(its sockets close, nothing more is sent), checks in the mock that no setpoint arrived afterwards and that
the mode switched to COM_OBL_RC_ACT (Land) within COM_OF_LOSS_T plus one physics tick of the last setpoint,
then connects a second, fresh MAVSDK client to watch the vehicle land and disarm.
"""

from __future__ import annotations

import asyncio

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import FlightMode, LandedState

from sitl_mock.commander import HEALTH_CHECK_PERIOD_S
from sitl_mock.px4_enums import FlightMode as MockMode
from sitl_mock.runtime import MockRuntime
from sitl_mock.scenario import parse_scenario

from .test_mavsdk_acceptance import eventually, mavsdk_to

pytestmark = pytest.mark.integration
SPEED = 4.0
LOSS_T_S = 2.0  # 0.5 s of wall time at 4x: a scheduler stall on a loaded machine does not trip it early


async def failsafe() -> None:
    scenario = parse_scenario({"name": "failsafe-4m", "vehicle": {"position_ned_m": [0.0, 0.0, -4.0]},
                               "target": {"position_ned_m": [0.0, 0.0, 0.0]}}, "(test)")
    async with MockRuntime(scenario, links=["udpin://127.0.0.1:0"], speed=SPEED, spawn="air",
                           param_overrides={"COM_OBL_RC_ACT": 4, "COM_OF_LOSS_T": LOSS_T_S}) as mock:
        ap = mock.autopilot
        first = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            await first.add_any_connection(f"udpout://127.0.0.1:{mock.port}")
            system = await first.first_autopilot(timeout_s=5.0)
            assert system is not None
            offboard, tel = OffboardAsync(system), TelemetryAsync(system)
            await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.5))
            await offboard.start()
            await eventually(tel.flight_mode, lambda m: FlightMode(m) is FlightMode.OFFBOARD, 2.0, "OFFBOARD")
            # The stream is alive: MAVSDK keeps refreshing the offboard timer on its own.
            t0 = ap.last_setpoint_us
            await asyncio.sleep(0.5)
            assert ap.last_setpoint_us is not None and t0 is not None and ap.last_setpoint_us > t0
            assert ap.mode is MockMode.OFFBOARD
        finally:
            first.destroy()  # the stream's source is gone
        stopped_us = mock.time_us  # mock time once the client is gone
        await mock.wait_until(lambda: ap.mode is not MockMode.OFFBOARD, 5.0, "failsafe mode switch")
        switch = next(e for e in ap.mode_log if e.reason == "offboard lost")
        last = ap.last_setpoint_us
        assert last is not None
        assert switch.mode is MockMode.LAND
        # Commander notices the loss at its next 10 Hz health check (commander.HEALTH_CHECK_PERIOD_S).
        assert LOSS_T_S * 1e6 < switch.time_us - last <= (LOSS_T_S + HEALTH_CHECK_PERIOD_S) * 1e6 + mock.tick_us
        # The switch came from the loss timer after the client was gone, not from anything it did. (Measured
        # on the mock's clock: a wall-time bound from after destroy() flaked under load, since the last
        # setpoint can precede destroy() by a 50 ms streaming period plus destroy()'s own latency.)
        assert switch.time_us > stopped_us

        async with mavsdk_to(mock.port) as watcher:
            tel2 = TelemetryAsync(watcher)
            await eventually(tel2.flight_mode, lambda m: FlightMode(m) is FlightMode.LAND, 2.0, "LAND seen")
            await eventually(tel2.landed_state, lambda s: LandedState(s) is LandedState.ON_GROUND, 10.0, "landed")
            await eventually(tel2.armed, lambda a: not a, 5.0, "disarmed after landing")
        assert ap.last_setpoint_us == last  # no setpoint ever arrived again
        assert mock.results and mock.results[-1].landed


def test_that_offboard_loss_lands_and_disarms_when_the_stream_really_stops():
    asyncio.run(asyncio.wait_for(failsafe(), timeout=40.0))
