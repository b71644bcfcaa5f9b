"""Smoke test against a real PX4 SITL SIH: MAVSDK discovers it, health is OK, it arms, takes off to
MIS_TAKEOFF_ALT, lands and disarms. Skipped without ``PX4_SITL_BUILD`` (tests/px4/conftest.py)."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from typing import Any

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import FlightMode, LandedState

from tests.px4.sitl import Px4Sitl

pytestmark = [pytest.mark.px4, pytest.mark.integration, pytest.mark.slow]

DISCOVER_TIMEOUT_S = 10.0
HEALTH_TIMEOUT_S = 30.0
TAKEOFF_TIMEOUT_S = 30.0
LAND_TIMEOUT_S = 40.0


async def eventually(probe: Callable[[], Awaitable[Any]], ok: Callable[[Any], bool], timeout_s: float,
                     what: str) -> Any:
    """Poll ``probe`` until ``ok``; TimeoutError naming ``what`` and the last value."""
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        last = await probe()
        if ok(last):
            return last
        await asyncio.sleep(0.1)
    raise TimeoutError(f"{what} not within {timeout_s} s (last: {last})")


async def takeoff_and_land(px4: Px4Sitl) -> None:
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await mavsdk.add_any_connection(px4.mavsdk_url)
        system = await mavsdk.first_autopilot(timeout_s=DISCOVER_TIMEOUT_S)
        assert system is not None, f"MAVSDK found no autopilot on {px4.mavsdk_url}"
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
    finally:
        mavsdk.destroy()


def test_that_mavsdk_flies_px4_sitl_up_and_down(px4_sitl: Px4Sitl) -> None:
    asyncio.run(takeoff_and_land(px4_sitl))
    assert "Ready for takeoff" in px4_sitl.log_text()
