"""The camera side-car on a real PX4 SITL SIH (skipped without ``PX4_SITL_BUILD``): hover over a pad placed
1 m north and 0.5 m east of home, frames on PX4's boot clock at 30 Hz from SIH's ground truth, the marker where
PX4's own reported position puts it, and the landing judged."""

from __future__ import annotations

import asyncio
import math
import statistics

import pytest

from tests.px4.sidecar_flight import PAD_EAST_M, PAD_NORTH_M, hover_over_pad, summary
from tests.px4.sitl import Px4Sitl

pytestmark = [pytest.mark.px4, pytest.mark.integration, pytest.mark.slow]
FRAME_STEP_S = 1.0 / 30.0


def test_that_the_sidecar_films_px4s_hover_over_the_pad(px4_sitl: Px4Sitl) -> None:
    n = asyncio.run(hover_over_pad(px4_sitl, hover_s=4.0))
    info = summary(n)
    assert n.state_source == "hil", info  # SIH's ground truth, not the EKF's estimate
    assert n.hil_interval_accepted, info  # asked for at 50 Hz (PX4's default on that link is 25 Hz)
    # Stamps on the 30 Hz grid of PX4's boot clock: every step a whole number of frame periods, mostly one.
    assert n.frames >= 30, info
    for step in n.stamp_steps_s:
        k = round(step / FRAME_STEP_S)
        assert k >= 1 and abs(step - k * FRAME_STEP_S) < 2e-6, info
    # nolockstep: PX4's boot clock is the host's monotonic clock, so a frame arrives after its stamp, soon.
    if "nolockstep" in str(px4_sitl.process.args):
        assert 0.0 < statistics.median(n.latency_s) < 0.5, info
        assert n.clock_offset_ms is not None and abs(n.clock_offset_ms) < 50.0, info
    # The pad is drawn where PX4's reported pose puts it (EKF and truth differ by a few cm to decimetres): its
    # global position estimate about its own estimate at rest, not relative_alt (home's altitude moves in flight;
    # tests/px4/sidecar_flight.py's module doc).
    assert n.marker_px, f"marker never detected: {info}"
    # The rendering chain is exact: the marker is where SIH's truth, as the side-car rebuilt it, puts it (measured
    # within 0.5 px of the rendered state's projection; the newest state at detection may be 20-40 ms younger:
    # median 0.9 px, max 2.9 px at load 9).
    truth_errors = [math.dist(m, p) for m, p in zip(n.marker_px, n.truth_px, strict=True)]
    assert statistics.median(truth_errors) < 4.0, f"marker vs side-car truth {truth_errors} px: {info}"
    errors = [((m[0] - p[0]) ** 2 + (m[1] - p[1]) ** 2) ** 0.5 for m, p in zip(n.marker_px, n.predicted_px,
                                                                               strict=True)]
    # 25 px ≈ 0.4 m at 2.65 m; measured medians 4–16 px (the EKF's own error: its height 0.1-0.5 m off the truth).
    assert statistics.median(errors) < 25.0, (
        f"errors {[round(e, 1) for e in errors]} px, PX4's relative_alt − reported height "
        f"{[round(d, 2) for d in n.home_shift_m]} m: {info}")
    # 1 m north is image-up (camera y down), 0.5 m east image-right of the centre (160, 120) at yaw ≈ 0.
    u, v = statistics.median(m[0] for m in n.marker_px), statistics.median(m[1] for m in n.marker_px)
    assert v < 120 - 30 and u > 160 + 5, info
    # The landing is judged on the rebuilt truth: PX4 lands where it hovers, about the pad's offset away.
    assert n.results and n.results[0].landed, info
    assert n.results[0].touchdown_error_m is not None
    assert 0.3 < n.results[0].touchdown_error_m < 1.5 * (PAD_NORTH_M**2 + PAD_EAST_M**2) ** 0.5 + 1.0, info
