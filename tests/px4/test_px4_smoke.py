"""Smoke test against a real PX4 SITL SIH: MAVSDK discovers it, health is OK, it arms, takes off to
MIS_TAKEOFF_ALT, lands and disarms. Skipped without ``PX4_SITL_BUILD`` (tests/px4/conftest.py)."""

from __future__ import annotations

import asyncio

import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import FlightMode, LandedState

from tests.mavsdk_util import eventually, mavsdk_system
from tests.px4.sitl import Px4Sitl

pytestmark = [pytest.mark.px4, pytest.mark.integration, pytest.mark.slow]

DISCOVER_TIMEOUT_S = 10.0
HEALTH_TIMEOUT_S = 30.0
TAKEOFF_TIMEOUT_S = 30.0
LAND_TIMEOUT_S = 40.0


async def takeoff_and_land(px4: Px4Sitl) -> None:
    async with mavsdk_system(px4.mavsdk_url, DISCOVER_TIMEOUT_S) as system:
        tel, action = TelemetryAsync(system), ActionAsync(system)
        await eventually(tel.health, lambda h: h.is_home_position_ok and h.is_local_position_ok
                         and h.is_global_position_ok and h.is_armable, HEALTH_TIMEOUT_S, "health all ok")
        await eventually(tel.landed_state, lambda s: LandedState(s) is LandedState.ON_GROUND, 5.0, "on the ground")
        await action.arm()
        await action.takeoff()
        await eventually(tel.flight_mode, lambda m: FlightMode(m) is FlightMode.TAKEOFF, 5.0, "Takeoff mode")
        await eventually(tel.flight_mode, lambda m: FlightMode(m) is FlightMode.HOLD, TAKEOFF_TIMEOUT_S,
                         "Hold after the takeoff")
        # MIS_TAKEOFF_ALT is 2.5 m above home (the EKF's local z differs from home's by decimetres).
        pos = await tel.position_velocity_ned()
        assert 1.0 < -pos.position.down_m < 3.5, pos
        await eventually(tel.landed_state, lambda s: LandedState(s) is LandedState.IN_AIR, 5.0, "in air")
        await action.land()
        await eventually(tel.landed_state, lambda s: LandedState(s) is LandedState.ON_GROUND, LAND_TIMEOUT_S,
                         "landed")
        await eventually(tel.armed, lambda armed: armed is False, 15.0, "auto-disarm")


def test_that_mavsdk_flies_px4_sitl_up_and_down(px4_sitl: Px4Sitl) -> None:
    asyncio.run(takeoff_and_land(px4_sitl))
    assert "Ready for takeoff" in px4_sitl.log_text()
