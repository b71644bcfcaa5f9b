"""The camera side-car against our mock over loopback UDP (ports from the OS, bounded waits, all stopped).

The mock offers HIL_STATE_QUATERNION on request, as PX4 SIH does, and the side-car takes the state from it (the
true state at either fidelity). The fallback-path tests (ATTITUDE_QUATERNION + LOCAL_POSITION_NED) drop the
side-car's SET_MESSAGE_INTERVAL for HIL_STATE_QUATERNION on the way in and run the mock at fidelity ``ideal``:
at ``px4`` LOCAL_POSITION_NED is the estimate, carrying the estimator's error as PX4's does, so the fallback
path then films (and judges) the estimate, not the true state these tests compare with.
"""

from __future__ import annotations

import asyncio
import json
import math
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from offboard.camera_io import UdpFrameSource
from sitl_mock.autopilot_types import CommandRequest
from sitl_mock.mavlink_io import Codec, InCommand
from sitl_mock.runtime import MockRuntime
from sitl_mock.scenario import parse_scenario
from sitl_mock.sidecar import CameraSidecar
from sitl_mock.telemetry import OutMsg
from sitl_mock.truth import predict

pytestmark = pytest.mark.integration
FRAME_TIMEOUT_S = 5.0
NAN = math.nan


def scenario(height_m=3.0):
    return parse_scenario({
        "name": "sidecar-mock",
        "vehicle": {"position_ned_m": [-1.0, 0.5, -height_m]},
        "target": {"position_ned_m": [0.0, 0.0, 0.0]},
        "camera": {"file": "pinhole-320", "render": {"marker_size_m": 0.5}},
    }, "(test)")


def no_hil(msg) -> bool:
    """Drop the side-car's request for HIL_STATE_QUATERNION (pins the fallback path)."""
    return (isinstance(msg, InCommand) and msg.request.command == 511
            and math.isfinite(msg.request.params[0]) and int(msg.request.params[0]) == 115)


async def frames_for(source, seconds, first_timeout_s=FRAME_TIMEOUT_S):
    out = []
    first = await source.read(first_timeout_s)
    assert first is not None, "no frame from the side-car"
    out.append((first, time.monotonic()))
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        f = await source.read(1.0)
        if f is not None:
            out.append((f, time.monotonic()))
    return out


BOOT_CLOCK_TOLERANCE_US = 20_000  # the side-car's estimate of the mock's boot clock, against the clock itself


def test_that_the_fallback_path_films_the_mock_on_its_boot_clock(tmp_path: Path):
    async def run():
        sc = scenario()
        source = UdpFrameSource("127.0.0.1", 0)
        await source.start()
        try:
            async with MockRuntime(sc, links=["udpin://127.0.0.1:0"], spawn="air", fidelity="ideal") as mock:
                mock.input_filter = no_hil
                async with CameraSidecar(sc, f"udpout://127.0.0.1:{mock.port}",
                                         ("127.0.0.1", source.local_port)) as car:
                    got = await frames_for(source, 1.0)
                    boot_at_end_us = mock.time_us
                    assert car.reconstructor.source == "local"
                    assert car.reconstructor.stats.states_hil == 0
                    stamps = [f.timestamp_us for f, _ in got]
                    assert len(got) >= 5
                    # On the 30 Hz grid (a loaded machine skips slots, never shifts them) ...
                    for step in np.diff(stamps):
                        k = round(step * 30 / 1e6)
                        assert k >= 1 and abs(step - k * 1e6 / 30) <= 1.0, stamps
                    # ... of the mock's boot clock (seconds since it started), not the host's (its uptime). The
                    # side-car estimates that clock from the telemetry's millisecond stamps, so the last frame may
                    # be stamped a little ahead of the mock's clock (0.4 ms was seen under load): 20 ms allowed.
                    assert -BOOT_CLOCK_TOLERANCE_US <= boot_at_end_us - stamps[-1] < 2_000_000
                    # The picture is the mock's true state (hovering in Hold) rendered: same pixels.
                    frame, _ = got[-1]
                    expect = car.renderer.render(predict(mock.state, frame.timestamp_s))
                    diff = np.abs(frame.pixels.astype(int) - expect.astype(int))
                    assert diff.mean() < 1.0
        finally:
            source.close()
    asyncio.run(run())


def test_that_the_hil_path_rebuilds_the_mocks_true_state():
    async def run():
        sc = scenario()
        source = UdpFrameSource("127.0.0.1", 0)
        await source.start()
        try:
            # At fidelity px4 (LOCAL_POSITION_NED carries the estimator's error): the state is still the truth.
            async with MockRuntime(sc, links=["udpin://127.0.0.1:0"], spawn="air", fidelity="px4") as mock, \
                    CameraSidecar(sc, f"udpout://127.0.0.1:{mock.port}", ("127.0.0.1", source.local_port)) as car:
                await frames_for(source, 1.0)
                assert car.reconstructor.source == "hil"
                assert car.reconstructor.stats.states_hil > 0
                assert car.latest is not None
                assert car.latest.position_ned_m == pytest.approx(mock.state.position_ned_m, abs=0.02)
                assert car.latest.time_s == pytest.approx(mock.time_us * 1e-6, abs=0.2)
        finally:
            source.close()
    asyncio.run(run())


@pytest.mark.parametrize(("fidelity", "path"), [("px4", "hil"), ("ideal", "local")])
def test_that_a_landing_on_the_mock_is_judged_like_the_mock_judges_it(tmp_path: Path, fidelity: str, path: str):
    """On HIL_STATE_QUATERNION (as on PX4) at fidelity px4; on the fallback path at ideal, where the mock's
    LOCAL_POSITION_NED is the truth."""
    report = tmp_path / "report.json"

    async def run():
        sc = scenario(height_m=1.5)
        source = UdpFrameSource("127.0.0.1", 0)
        await source.start()
        try:
            async with MockRuntime(sc, links=["udpin://127.0.0.1:0"], spawn="air", fidelity=fidelity) as mock:
                if path == "local":
                    mock.input_filter = no_hil
                async with CameraSidecar(sc, f"udpout://127.0.0.1:{mock.port}", ("127.0.0.1", source.local_port),
                                         report_path=report) as car:
                    assert await source.read(FRAME_TIMEOUT_S) is not None
                    mock.autopilot.handle_command(CommandRequest(21, (NAN,) * 7), mock.time_us)  # NAV_LAND
                    await mock.wait_until(lambda: bool(mock.results), 30.0, "the mock's own landing result")
                    deadline = time.monotonic() + 5.0
                    while not car.results and time.monotonic() < deadline:
                        await asyncio.sleep(0.05)
                    assert car.reconstructor.source == path
                    return mock.results[0], list(car.results)
        finally:
            source.close()

    truth, ours = asyncio.run(run())
    assert truth.landed and ours and ours[0].landed
    assert ours[0].touchdown_error_m == pytest.approx(truth.touchdown_error_m, abs=0.03)
    assert ours[0].touchdown_vertical_speed_m_s == pytest.approx(truth.touchdown_vertical_speed_m_s, abs=0.1)
    written = json.loads(report.read_text())
    assert written[0]["reason"] == "landed" and written[0]["source"] == "sitl-camera"


def test_that_corrupt_frames_and_nan_states_are_dropped_and_a_silent_link_stops_the_stream():
    async def run():
        sc = scenario()
        source = UdpFrameSource("127.0.0.1", 0)
        await source.start()
        mock = MockRuntime(sc, links=["udpin://127.0.0.1:0"], spawn="air")
        await mock.start()
        car = CameraSidecar(sc, f"udpout://127.0.0.1:{mock.port}", ("127.0.0.1", source.local_port),
                            give_up_s=1.5)
        mock.input_filter = no_hil
        try:
            await car.start()
            assert await source.read(FRAME_TIMEOUT_S) is not None
            # Junk, a frame with a broken CRC, and a NaN attitude "from the autopilot", at the side-car's socket.
            evil = Codec(1, 1)
            good = evil.encode(OutMsg("ATTITUDE_QUATERNION", {
                "time_boot_ms": mock.time_us // 1000, "q1": NAN, "q2": 0.0, "q3": 0.0, "q4": 0.0,
                "rollspeed": 0.0, "pitchspeed": 0.0, "yawspeed": 0.0}))
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                for d in (b"\xfd\x01garbage", good[:-2] + b"\x00\x00", good):
                    s.sendto(d, ("127.0.0.1", car.local_port))
            await asyncio.sleep(0.3)
            assert car.codec.stats.total_bad >= 1
            assert car.reconstructor.stats.bad_states >= 1
            assert await source.read(1.0) is not None  # still streaming
            # The autopilot goes away: the stream stops, the side-car says so and is done within give_up_s.
            await mock.stop()
            await asyncio.wait_for(car.done.wait(), 5.0)
            assert car.stats.silences == 1 and "silent" in car.done_reason
            while await source.read(0.3) is not None:
                pass  # drain what was in flight
            assert await source.read(0.5) is None
        finally:
            await car.stop()
            await mock.stop()
            source.close()
    asyncio.run(run())
