"""pymavlink's log tools on a .tlog the mock wrote: flight time, GPS summary, flight modes and packet loss,
run from the installed pymavlink as subprocesses (with timeouts), the way a user would run them.

PX4 streams GPS_RAW_INT and VFR_HUD by default, and mavflighttime counts "in air" from GPS_RAW_INT's ground
speed (> 3 m/s by default): the flight here takes off, flies 60 m at MPC_XY_CRUISE (5 m/s) and lands.
"""

from __future__ import annotations

import asyncio
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from sitl_mock.cli import default_scenario
from sitl_mock.runtime import MockRuntime

from ..mock.helpers import PymavlinkClient, open_client

pytestmark = pytest.mark.integration
TOOLS_DIR = Path(sys.executable).parent  # pymavlink installs its tools next to the interpreter
TOOL_TIMEOUT_S = 60.0


def run_tool(name: str, *args: str) -> str:
    script = TOOLS_DIR / name
    if not script.exists():
        pytest.skip(f"{name} is not installed next to {sys.executable}")
    done = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True,
                          timeout=TOOL_TIMEOUT_S, check=False)
    assert done.returncode == 0, done.stderr
    return done.stdout


async def fly(tlog: Path) -> None:
    def command(gcs: PymavlinkClient, command_id: int, *params: float) -> None:
        # Sent like a ground station; the effect is checked on the mock itself (at this speed the client's
        # socket may drop frames under load, an ACK among them; the .tlog is what the mock sent).
        gcs.received.clear()
        gcs.by_type.clear()
        p = list(params) + [math.nan] * (7 - len(params))
        gcs.send(gcs.mav.command_long_encode(1, 1, command_id, 0, *p))

    async with MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=4.0, spawn="ground",
                           tlog_path=tlog, param_overrides={"MIS_TAKEOFF_ALT": 5.0}) as mock:
        gcs = await open_client(mock.port)
        try:
            await mock.wait_until(lambda: mock.time_us > 2_000_000, 5.0, "boot")
            command(gcs, 400, 1.0)
            await mock.wait_until(lambda: mock.autopilot.armed, 5.0, "armed")
            command(gcs, 22)
            await mock.wait_until(lambda: mock.autopilot.mode.name == "HOLD" and mock.state.height_m > 4.0,
                                  20.0, "takeoff done")
            lat, lon, _ = mock.config.origin.to_global((mock.state.position_ned_m[0] + 60.0,
                                                        mock.state.position_ned_m[1], 0.0))
            command(gcs, 192, 5.0, 0.0, 0.0, math.nan, lat, lon, mock.config.origin.alt_amsl_m + 5.0)
            await mock.wait_until(lambda: mock.state.position_ned_m[0] > 58.0
                                  and math.hypot(*mock.state.velocity_ned_m_s[:2]) < 0.3, 30.0, "arrived")
            command(gcs, 21)
            await mock.wait_until(lambda: not mock.autopilot.armed, 30.0, "landed and disarmed")
            await asyncio.sleep(0.2)
        finally:
            assert gcs.transport is not None
            gcs.transport.close()


@pytest.fixture(scope="module")
def tlog(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("logtools") / "flight.tlog"
    asyncio.run(fly(path))
    return path


def test_that_mavflighttime_sees_the_flight(tlog: Path):
    out = run_tool("mavflighttime.py", str(tlog))
    m = re.search(r"Total time in air: (\d+):(\d\d)", out)
    assert m is not None, out
    assert int(m.group(1)) * 60 + int(m.group(2)) >= 8, out  # ~12 s of cruise above 3 m/s
    assert "In air at" in out and "On ground at" in out


def test_that_mavsummarize_finds_gps_and_the_autonomous_flight(tlog: Path):
    out = run_tool("mavsummarize.py", str(tlog))
    assert "No GPS data" not in out and "Travelled from" in out, out
    assert "Log started at about" in out


def test_that_mavflightmodes_lists_the_modes(tlog: Path):
    out = run_tool("mavflightmodes.py", str(tlog))
    for mode in ("TAKEOFF", "LOITER", "LAND"):
        assert mode in out, out


def test_that_mavloss_counts_no_loss(tlog: Path):
    out = run_tool("mavloss.py", str(tlog))
    m = re.search(r"(\d+) packets, (\d+) lost ([\d.]+)%", out)
    assert m is not None, out
    assert int(m.group(1)) > 1000 and int(m.group(2)) == 0 and float(m.group(3)) == 0.0, out
