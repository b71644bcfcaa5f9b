"""The runtime's contracts for other code: the tick observer (camera hook) and the PX4-SITL-style
``udpout`` link that a MAVSDK client listening with ``udpin://`` finds by itself."""

from __future__ import annotations

import asyncio
import itertools
import socket

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from sitl_mock.runtime import MockRuntime
from sitl_mock.vehicle import VehicleState

from .helpers import default_scenario
from .test_mavsdk_acceptance import eventually

pytestmark = pytest.mark.integration


async def observe() -> None:
    async with MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=4.0, spawn="air") as mock:
        seen: list[tuple[VehicleState, int]] = []
        remove = mock.add_tick_observer(lambda st, t_us: seen.append((st, t_us)))
        mock.add_tick_observer(lambda st, t_us: 1 / 0)  # a broken observer is logged and counted, not fatal
        await mock.wait_until(lambda: len(seen) >= 100, 5.0, "100 ticks observed")
        remove()
        n = len(seen)
        await asyncio.sleep(0.05)
        assert len(seen) == n
        times = [t for _, t in seen]
        assert all(b - a == mock.tick_us for a, b in itertools.pairwise(times))
        assert all(abs(st.time_s * 1e6 - t) < 1.0 for st, t in seen)  # state time = boot time (spawned at 0)
        assert mock.stats.observer_errors >= 100
        assert mock.autopilot.armed


def test_that_tick_observers_see_every_tick_with_the_boot_time():
    asyncio.run(asyncio.wait_for(observe(), timeout=20.0))


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def udpout() -> None:
    port = free_udp_port()
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")  # MAVSDK listens, like on 14540
        async with MockRuntime(default_scenario(), links=[f"udpout://127.0.0.1:{port}"], speed=4.0):
            system = await mavsdk.first_autopilot(timeout_s=5.0)
            assert system is not None
            tel = TelemetryAsync(system)
            await eventually(tel.health, lambda h: h.is_home_position_ok and h.is_armable, 5.0, "healthy")
            await ActionAsync(system).arm()  # the reply path works on the same socket
            await eventually(tel.armed, bool, 2.0, "armed")
    finally:
        mavsdk.destroy()


def test_that_a_mavsdk_client_listening_with_udpin_finds_the_mock_sending_to_it():
    asyncio.run(asyncio.wait_for(udpout(), timeout=20.0))


async def crash_inside() -> None:
    mock = MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=4.0)
    await mock.start()
    port = mock.port

    def broken(*_: object) -> None:
        raise RuntimeError("bug in the state machine")

    mock.autopilot.update = broken  # type: ignore[method-assign]
    await asyncio.sleep(0.05)
    with pytest.raises(RuntimeError, match="bug in the state machine"):
        await mock.stop()
    # The links were closed anyway: the port can be bound again.
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))


def test_that_a_crash_of_the_physics_loop_is_loud_and_still_cleans_up():
    asyncio.run(asyncio.wait_for(crash_inside(), timeout=10.0))
