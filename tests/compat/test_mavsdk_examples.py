"""MAVSDK 4.x examples' flows (takeoff_and_land, telemetry, params, mission) as tests against the mock.

Each test runs the mock in-process on an OS-chosen loopback port and connects MAVSDK (mavsdk.asyncio) out to
it, as the examples connect to PX4 SITL; every wait is bounded. The flows follow MAVSDK-Python's
examples/{takeoff_and_land,telemetry,params,mission}.py, shortened (lower altitudes, fewer sleeps).
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Awaitable
from contextlib import asynccontextmanager
from typing import Any

import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.mission import MissionItem, MissionPlan
from mavsdk.plugins.telemetry import FlightMode, LandedState

from sitl_mock.cli import default_scenario
from sitl_mock.mavlink_io import InParamSet
from sitl_mock.runtime import MockRuntime
from tests.mavsdk_util import eventually, mavsdk_system

pytestmark = pytest.mark.integration
SPEED = 4.0


@asynccontextmanager
async def px4_like(**params: float) -> AsyncIterator[tuple[MockRuntime, Any]]:
    """The mock (ground spawn, SPEED×) and a MAVSDK system connected to it; both stopped on exit."""
    async with MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=SPEED,
                           param_overrides=params) as mock, mavsdk_system(f"udpout://127.0.0.1:{mock.port}") as system:
        yield mock, system


def run(coro: Awaitable[None], timeout_s: float = 60.0) -> None:
    asyncio.run(asyncio.wait_for(coro, timeout_s))  # type: ignore[arg-type]


# ---------------------------------------------------------------- takeoff_and_land.py
async def takeoff_and_land() -> None:
    async with px4_like() as (mock, system):
        tel, action = TelemetryAsync(system), ActionAsync(system)
        await eventually(tel.health, lambda h: h.is_global_position_ok and h.is_home_position_ok, 5.0, "health")
        await action.arm()
        await action.takeoff()
        await eventually(tel.landed_state, lambda s: LandedState(s) is LandedState.IN_AIR, 12.0, "in air")
        await eventually(tel.flight_mode, lambda m: FlightMode(m) is FlightMode.HOLD, 12.0, "HOLD after takeoff")
        pos = await tel.position()
        assert pos.relative_altitude_m == pytest.approx(2.5, abs=0.3)  # MIS_TAKEOFF_ALT
        await action.land()
        await eventually(tel.armed, lambda a: not a, 20.0, "disarmed after landing")
        assert mock.state.on_ground
        assert [r.reason.value for r in mock.results] == ["landed"]  # one flight, no bogus ones


def test_takeoff_and_land():
    run(takeoff_and_land())


# ---------------------------------------------------------------- telemetry.py
async def telemetry() -> None:
    async with px4_like() as (_mock, system):
        tel = TelemetryAsync(system)
        await eventually(tel.position, lambda p: abs(p.latitude_deg) > 1.0, 5.0, "position")
        await eventually(tel.battery, lambda b: 0.0 < b.remaining_percent <= 100.0, 3.0, "battery")
        assert FlightMode(await tel.flight_mode()) is FlightMode.HOLD
        assert await tel.in_air() is False
        assert LandedState(await tel.landed_state()) is LandedState.ON_GROUND


def test_telemetry():
    run(telemetry(), 30.0)


# ---------------------------------------------------------------- params.py
async def params() -> None:
    async with px4_like() as (mock, system):
        param = ParamAsync(system)
        all_params = await param.get_all_params()
        names = {p.name for p in all_params.int_params} | {p.name for p in all_params.float_params}
        assert names == {s.name for s in mock.params}
        # An out-of-range value: PX4 stores it and answers at once (no retries, no TIMEOUT).
        sets: list[str] = []
        mock.input_filter = lambda m: isinstance(m, InParamSet) and bool(sets.append(m.name))
        await param.set_param_int("COM_OBL_RC_ACT", 42)
        assert sets == ["COM_OBL_RC_ACT"]  # one PARAM_SET: answered the first time, not retried
        assert await param.get_param_int("COM_OBL_RC_ACT") == 42
        assert mock.params.raw("COM_OBL_RC_ACT") == 42 and mock.stats.params_out_of_range == 1
        await param.set_param_float("MPC_XY_CRUISE", 2.0)  # below PX4's documented minimum of 3: stored too
        assert await param.get_param_float("MPC_XY_CRUISE") == pytest.approx(2.0)


def test_params():
    run(params(), 30.0)


# ---------------------------------------------------------------- mission.py
async def mission() -> None:
    async with px4_like(RTL_RETURN_ALT=6.0) as (mock, system):
        tel, action, mis = TelemetryAsync(system), ActionAsync(system), MissionAsync(system)
        await eventually(tel.health, lambda h: h.is_global_position_ok and h.is_home_position_ok, 5.0, "health")
        home = await tel.home()
        lat0, lon0 = home.latitude_deg, home.longitude_deg
        d = 6.0 / 111_320.0  # about 6 m in latitude
        items = [
            MissionItem(lat0 + d, lon0, 4.0, 3.0, True, float("nan"), float("nan"),
                        MissionItem.CameraAction.NONE, float("nan"), float("nan"), 1.0, float("nan"),
                        float("nan"), MissionItem.VehicleAction.NONE),
            MissionItem(lat0 + d, lon0 + d * 1.5, 4.0, 3.0, True, float("nan"), float("nan"),
                        MissionItem.CameraAction.NONE, float("nan"), float("nan"), 1.0, float("nan"),
                        float("nan"), MissionItem.VehicleAction.NONE),
        ]
        await mis.set_return_to_launch_after_mission(True)
        await mis.upload_mission(MissionPlan(items))
        plan = await mis.download_mission()
        assert len(plan.mission_items) == 2
        assert plan.mission_items[1].latitude_deg == pytest.approx(lat0 + d, abs=1e-7)
        assert plan.mission_items[1].relative_altitude_m == pytest.approx(4.0)
        await action.arm()
        await mis.start_mission()
        await eventually(tel.flight_mode, lambda m: FlightMode(m) is FlightMode.MISSION, 3.0, "MISSION")
        await eventually(mis.is_mission_finished, bool, 40.0, "mission finished")
        await eventually(tel.armed, lambda a: not a, 40.0, "returned, landed and disarmed")
        assert mock.state.on_ground
        p = mock.state.position_ned_m
        home_ned = mock.home_ned_m
        assert abs(p[0] - home_ned[0]) < 0.6 and abs(p[1] - home_ned[1]) < 0.6  # landed at home
        await mis.clear_mission()
        assert len((await mis.download_mission()).mission_items) == 0


def test_mission():
    run(mission(), 90.0)
