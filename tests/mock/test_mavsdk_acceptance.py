"""Acceptance: a MAVSDK 4.x client (mavsdk.asyncio) takes the mock for a PX4 autopilot and flies it.

Discover, health, armed, flight mode, attitude, position_velocity_ned, landed_state; arm; take off to
MIS_TAKEOFF_ALT; hold; offboard attitude then velocity; land with Action.land and see the auto-disarm;
read and set a parameter. The mock runs in-process on an OS-chosen port at 4× speed; MAVSDK connects out.
"""

from __future__ import annotations

import asyncio
import math
from contextlib import AbstractAsyncContextManager
from typing import Any

import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync, OffboardError, VelocityNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import FlightMode, LandedState

from sitl_mock.px4_enums import FlightMode as MockMode
from sitl_mock.runtime import MockRuntime
from tests.mavsdk_util import eventually, mavsdk_system

from .helpers import default_scenario

pytestmark = pytest.mark.integration
SPEED = 4.0


def mavsdk_to(port: int) -> AbstractAsyncContextManager[Any]:
    """A MAVSDK instance connected out to the mock on ``port``; destroyed on exit."""
    return mavsdk_system(f"udpout://127.0.0.1:{port}")


async def flight() -> None:
    # COM_OF_LOSS_T raised: on a loaded 2-core machine a client stall must not end offboard here (the
    # failsafe has its own test); at 4x, 3 s of mock time is 0.75 s of wall time.
    async with MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=SPEED,
                           param_overrides={"COM_OF_LOSS_T": 3.0}) as mock, \
            mavsdk_to(mock.port) as system:
        tel, action, offboard, param = (TelemetryAsync(system), ActionAsync(system), OffboardAsync(system),
                                        ParamAsync(system))
        # Health (needs HOME_POSITION, SYS_STATUS bits, local/global position).
        health = await eventually(tel.health, lambda h: h.is_home_position_ok and h.is_local_position_ok
                                  and h.is_global_position_ok and h.is_armable, 5.0, "health all ok")
        assert health.is_gyrometer_calibration_ok and health.is_accelerometer_calibration_ok
        assert await tel.armed() is False
        assert FlightMode(await tel.flight_mode()) is FlightMode.HOLD
        assert LandedState(await tel.landed_state()) is LandedState.ON_GROUND

        # Parameters: read, set, read back (INT32 bytewise and REAL32).
        assert await param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(2.5)
        await param.set_param_float("MIS_TAKEOFF_ALT", 3.0)
        assert await param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(3.0)
        assert await param.get_param_int("COM_OBL_RC_ACT") == 0
        await param.set_param_int("COM_OBL_RC_ACT", 4)
        assert mock.params.get_int("COM_OBL_RC_ACT") == 4

        # Arm and take off to MIS_TAKEOFF_ALT, which then holds.
        await action.arm()
        await eventually(tel.armed, bool, 2.0, "armed")
        await action.takeoff()
        await eventually(tel.flight_mode, lambda m: FlightMode(m) is FlightMode.TAKEOFF, 2.0, "TAKEOFF mode")
        await eventually(tel.flight_mode, lambda m: FlightMode(m) is FlightMode.HOLD, 10.0, "HOLD after takeoff")
        # PX4's jerk-limited climb is still braking when Hold takes over; the position is the estimate's
        # (fidelity px4: a few decimetres of wander), so "at MIS_TAKEOFF_ALT" is within 0.4 m.
        await eventually(tel.position_velocity_ned,
                         lambda pv: abs(pv.position.down_m + 3.0) < 0.4 and abs(pv.velocity.down_m_s) < 0.3, 10.0,
                         "hover at MIS_TAKEOFF_ALT")
        await eventually(tel.landed_state, lambda s: LandedState(s) is LandedState.IN_AIR, 1.0, "IN_AIR")
        quat = await tel.attitude_quaternion()
        assert math.isclose(math.sqrt(quat.w**2 + quat.x**2 + quat.y**2 + quat.z**2), 1.0, abs_tol=1e-4)

        # Offboard attitude: nose down 5° flies north.
        with pytest.raises(OffboardError):
            await offboard.start()  # MAVSDK refuses locally without a setpoint
        await offboard.set_attitude(Attitude(0.0, -5.0, 0.0, 0.5))
        await offboard.start()
        await eventually(tel.flight_mode, lambda m: FlightMode(m) is FlightMode.OFFBOARD, 2.0, "OFFBOARD")
        euler = await eventually(tel.attitude_euler, lambda e: abs(e.pitch_deg + 5.0) < 0.5, 3.0, "pitch -5°")
        assert abs(euler.roll_deg) < 0.5
        await eventually(tel.position_velocity_ned, lambda pv: pv.velocity.north_m_s > 0.5, 5.0, "flying north")

        # Offboard velocity: 1 m/s east, holding height.
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 1.0, 0.0, 0.0))
        await eventually(tel.position_velocity_ned,
                         lambda pv: abs(pv.velocity.east_m_s - 1.0) < 0.3 and abs(pv.velocity.north_m_s) < 0.3,
                         8.0, "1 m/s east")
        assert mock.autopilot.mode is MockMode.OFFBOARD
        await offboard.stop()
        await eventually(tel.flight_mode, lambda m: FlightMode(m) is FlightMode.HOLD, 2.0, "HOLD after offboard")

        # Land and see the auto-disarm.
        await action.land()
        await eventually(tel.landed_state, lambda s: LandedState(s) is LandedState.LANDING, 2.0, "LANDING")
        await eventually(tel.landed_state, lambda s: LandedState(s) is LandedState.ON_GROUND, 25.0, "ON_GROUND")
        await eventually(tel.armed, lambda a: not a, 5.0, "auto-disarm")
        assert mock.state.on_ground
        assert mock.stats.clock_slips == 0


def test_that_a_mavsdk_client_flies_the_mock_like_px4():
    asyncio.run(asyncio.wait_for(flight(), timeout=60.0))
