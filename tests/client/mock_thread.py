"""The mock autopilot with its camera stream in a thread of its own (its own event loop), for tests that
block the client's event loop on purpose or inspect the autopilot's state directly."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from sitl_mock.camera_stream import streamer_for_scenario
from sitl_mock.runtime import MockRuntime
from sitl_mock.scenario import Scenario

START_TIMEOUT_S = 10.0


@contextmanager
def mock_in_thread(scenario: Scenario, camera_port: int, **runtime_kwargs: Any) -> Iterator[MockRuntime]:
    """A started MockRuntime (air spawn, udpin on a port of the OS's choice) streaming its camera to
    127.0.0.1:``camera_port``; stopped and joined on exit."""
    loop = asyncio.new_event_loop()
    started = threading.Event()
    box: dict[str, Any] = {}
    streamer = streamer_for_scenario(scenario, ("127.0.0.1", camera_port))

    async def main() -> None:
        mock = MockRuntime(scenario, links=["udpin://127.0.0.1:0"], spawn="air", **runtime_kwargs)
        mock.add_tick_observer(streamer)
        await mock.start()
        box["mock"], box["stop"] = mock, asyncio.Event()
        started.set()
        try:
            await box["stop"].wait()
        finally:
            await mock.stop()

    def run() -> None:
        try:
            loop.run_until_complete(main())
        except BaseException as exc:  # surfaced to the test below
            box["error"] = exc
            started.set()

    thread = threading.Thread(target=run, name="mock", daemon=True)
    thread.start()
    try:
        assert started.wait(START_TIMEOUT_S), "the mock did not start"
        if "error" in box:
            raise box["error"]
        yield box["mock"]
    finally:
        if "stop" in box:
            loop.call_soon_threadsafe(box["stop"].set)
        thread.join(timeout=10.0)
        streamer.close()
        loop.close()
