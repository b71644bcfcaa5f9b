"""What the suites that drive an autopilot through MAVSDK share: a bounded poll and a connected system.

Used against the mock (tests/mock, tests/compat) and against PX4 SITL (tests/px4). Every wait is bounded.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from typing import Any

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

POLL_S = 0.05
DISCOVER_TIMEOUT_S = 5.0


async def eventually(probe: Callable[[], Awaitable[Any]], ok: Callable[[Any], bool], timeout_s: float,
                     what: str, poll_s: float = POLL_S) -> Any:
    """Poll ``probe`` (wall time, every ``poll_s``) until ``ok`` holds for its value, and return that value;
    TimeoutError naming ``what`` and the last value after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        last = await probe()
        if ok(last):
            return last
        await asyncio.sleep(poll_s)
    raise TimeoutError(f"{what} not within {timeout_s} s (last: {last})")


@asynccontextmanager
async def mavsdk_system(url: str, timeout_s: float = DISCOVER_TIMEOUT_S) -> AsyncIterator[Any]:
    """A ground-station MAVSDK instance connected to ``url`` and the first autopilot it finds within
    ``timeout_s``; the instance is destroyed on exit."""
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await mavsdk.add_any_connection(url)
        system = await mavsdk.first_autopilot(timeout_s=timeout_s)
        assert system is not None, f"MAVSDK found no autopilot on {url} within {timeout_s} s"
        yield system
    finally:
        mavsdk.destroy()
