"""``offboard demo``: the whole product on one machine — the bundled mock autopilot in a child process with its
camera stream, the client flying a visual landing through MAVSDK over loopback UDP, and the mock's
ground-truth report of how it went. Ports come from the OS; nothing is left running afterwards.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from offboard.camera_io import UdpFrameSource
from offboard.client_config import ClientConfig
from offboard.landing import LandingReport, Outcome, TickSink, visual_landing
from offboard.link import Link
from offboard.mockproc import MockProcess
from offboard.pipeline import HoverEstimator

log = logging.getLogger(__name__)

SETTLE_TIMEOUT_S = 15.0  # the mock's vehicle healthy, armed and in the air after start
AFTER_LANDING_S = 1.0  # let the mock's report catch the disarm


@dataclass(frozen=True)
class DemoResult:
    """The client's report and the mock's ground truth (its --report results)."""

    landing: LandingReport
    truth: list[dict[str, Any]] = field(default_factory=list)

    @property
    def touchdown(self) -> dict[str, Any] | None:
        """The ground truth of the landing: the first result after the air spawn (a hop on the pad after the
        thrust cut would add a second, short one)."""
        return self.truth[0] if self.truth else None

    @property
    def ok(self) -> bool:
        """Landed by the client's account and by the truth's: within 10 cm, below 0.3 m/s, no collision."""
        t = self.touchdown
        return bool(self.landing.ok and t is not None and t.get("landed") and not t.get("collided")
                    and (t.get("touchdown_error_m") or math.inf) < 0.10
                    and abs(t.get("touchdown_vertical_speed_m_s") or math.inf) < 0.3)


async def fly_against_mock(config: ClientConfig, scenario: Path | None, report: Path, tlog: Path | None,
                           pad: int = 1, speed: float = 1.0, params: dict[str, float] | None = None,
                           make_hover: Callable[[float], HoverEstimator] | None = None,
                           on_tick: TickSink | None = None, status: Callable[[str], None] | None = None
                           ) -> DemoResult:
    """Start the mock (air spawn at the scenario's start), land with the client, stop the mock."""
    frames = UdpFrameSource("127.0.0.1", 0)
    await frames.start()
    try:
        mock = MockProcess(scenario, frames.local_port, report, tlog, spawn="air", speed=speed, params=params)
        async with mock:
            assert mock.port is not None
            link = await Link.connect(f"udpout://127.0.0.1:{mock.port}", config.timeouts.connect_s)
            try:
                await link.wait_for(lambda t: t.attitude is not None and t.armed is True
                                    and t.landed_state == "IN_AIR", SETTLE_TIMEOUT_S,
                                    "an armed vehicle in the air with attitude telemetry")
                landing = await visual_landing(link, frames, config, pad, make_hover=make_hover, on_tick=on_tick,
                                               status=status)
                if landing.outcome is Outcome.LANDED:
                    await asyncio.sleep(AFTER_LANDING_S / speed)
            finally:
                await link.close()
        return DemoResult(landing, mock.results())
    finally:
        frames.close()
