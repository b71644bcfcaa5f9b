"""MAVProxy, the stock pymavlink ground station, against the mock as against PX4 SITL.

Through MAVProxy's own commands: connect (its FTP parameter download is NAKed at once, so the parameters come
by PARAM_REQUEST_LIST without MAVProxy's FTP timeout), param show/set (an out-of-range value is stored, as
PX4 stores it), wp load/list (the mission protocol), arm, takeoff with an altitude (PX4 reads MAVProxy's
param7 as AMSL: "takeoff 3" is below the vehicle, so it stays on the ground, finishes in Hold and disarms
after COM_DISARM_PRFLT), a real takeoff to an AMSL altitude, mode changes, land and auto-disarm.

Mode changes by name: MAVProxy 1.8.75's ``mode LAND`` raises inside MAVProxy for any PX4 autopilot (its mode
module passes pymavlink's px4_map tuple where a number is expected: "required argument is not a float"), so
the test changes modes with MAVProxy's ``long MAV_CMD_DO_SET_MODE 1 4 6``, the same COMMAND_LONG MAVProxy
would send, and checks MAVProxy's own "Mode X" line, which it prints from the heartbeat by name.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from sitl_mock.cli import default_scenario
from sitl_mock.px4_enums import FlightMode
from sitl_mock.runtime import MockRuntime

from .mavproxy_driver import MavProxy

pytestmark = pytest.mark.integration
SPEED = 2.0

MISSION = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t{lat:.7f}\t{lon:.7f}\t{alt:.2f}\t1
1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t3.0\t1
2\t0\t3\t16\t0\t0\t0\t0\t{lat2:.7f}\t{lon:.7f}\t3.0\t1
3\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0\t1
"""


async def shows(mp: MavProxy, name: str, value: str, timeout_s: float) -> None:
    """``param show NAME`` until MAVProxy prints VALUE (its cache updates when the PARAM_VALUE arrives)."""
    deadline = asyncio.get_running_loop().time() + timeout_s
    while True:
        t = mp.send(f"param show {name}")
        try:
            await mp.expect(rf"{name}\s+{value}\b", 1.0, after=t)
            return
        except TimeoutError:
            if asyncio.get_running_loop().time() > deadline:
                raise


async def session(tmp: Path) -> None:
    async with MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=SPEED,
                           param_overrides={"COM_DISARM_PRFLT": 2.0}) as mock:
        mp = MavProxy()
        try:
            await mp.start(mock.port, tmp)
            await mp.expect(r"online system 1", 10.0)
            await mp.expect(r"Received \d+ parameters", 6.0)  # PX4-like FTP NAK: no 5 s FTP timeout first
            assert mock.stats.ftp_requests >= 1
            assert not [line for _, line in mp.lines if "FTP" in line and "timed out" in line]
            # param show / set
            t = mp.send("param show COM_OBL_RC_ACT")
            await mp.expect(r"COM_OBL_RC_ACT\s+0\b", 5.0, after=t)
            mp.send("param set COM_OBL_RC_ACT 42")
            await mock.wait_until(lambda: mock.params.raw("COM_OBL_RC_ACT") == 42, 3.0, "COM_OBL_RC_ACT stored")
            await shows(mp, "COM_OBL_RC_ACT", "42", 6.0)  # MAVProxy's cache takes the PARAM_VALUE echo
            mp.send("param set COM_OBL_RC_ACT 4")
            await mock.wait_until(lambda: mock.params.raw("COM_OBL_RC_ACT") == 4, 3.0, "COM_OBL_RC_ACT 4")
            # wp list (empty), wp load, wp list (what was loaded)
            t = mp.send("wp list")
            await mp.expect(r"Requesting 0 waypoints", 5.0, after=t)
            o = mock.config.origin
            home_amsl = o.alt_amsl_m - mock.home_ned_m[2]
            lat, lon, _ = o.to_global(mock.home_ned_m)
            lat2, _, _ = o.to_global((mock.home_ned_m[0] + 5.0, mock.home_ned_m[1], mock.home_ned_m[2]))
            path = tmp / "mission.txt"
            path.write_text(MISSION.format(lat=lat, lon=lon, alt=home_amsl, lat2=lat2))
            t = mp.send(f"wp load {path}")
            await mp.expect(r"MISSION_ACK: TYPE_MISSION: ACCEPTED", 5.0, after=t)
            assert [it.command for it in mock.autopilot.mission] == [16, 22, 16, 21]
            t = mp.send("wp list")
            await mp.expect(r"Requesting 4 waypoints", 5.0, after=t)
            await mp.expect(r"^21 3 ", 5.0, after=t)
            # arm, "takeoff 3": param7 = 3 m AMSL, below the vehicle: PX4 clamps it, holds, disarms.
            t = mp.send("arm throttle")
            await mp.expect(r"^ARMED", 5.0, after=t)
            t = mp.send("takeoff 3")
            await mp.expect(r"Already higher than takeoff altitude", 5.0, after=t)
            # (Takeoff → Hold happens between two 1 Hz heartbeats: MAVProxy sees Hold throughout, as with PX4.)
            await mp.expect(r"^DISARMED", 2.0 / SPEED + 3.0, after=t)
            assert mock.state.on_ground and not mock.results  # no bogus flight
            # A real takeoff: 3 m above home, as AMSL.
            t = mp.send("arm throttle")
            await mp.expect(r"^ARMED", 5.0, after=t)
            t = mp.send(f"takeoff {home_amsl + 3.0:.2f}")
            await mp.expect(r"Takeoff to 3\.0 m above home", 5.0, after=t)
            await mp.expect(r"Mode TAKEOFF", 5.0, after=t)
            await mp.expect(r"Mode LOITER", 15.0, after=t)
            assert mock.home_ned_m[2] - mock.state.position_ned_m[2] == pytest.approx(3.0, abs=0.35)
            # Mode changes: POSCTL without RC is accepted and ignored (PX4), Land lands and disarms.
            t = mp.send("long MAV_CMD_DO_SET_MODE 1 3 0")
            await mp.expect(r"Switching to Position is currently not available", 5.0, after=t)
            assert mock.autopilot.mode is FlightMode.HOLD
            t = mp.send("long MAV_CMD_DO_SET_MODE 1 4 6")
            await mp.expect(r"Mode LAND", 5.0, after=t)
            await mp.expect(r"^DISARMED", 30.0, after=t)
            assert mock.state.on_ground and [r.reason.value for r in mock.results] == ["landed"]
        finally:
            await mp.stop()


def test_that_mavproxy_drives_the_mock_like_px4_sitl(tmp_path):
    asyncio.run(asyncio.wait_for(session(tmp_path), timeout=120.0))
