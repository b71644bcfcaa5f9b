"""Ground truth and records: --report's landing results (via result.LandingMonitor), --tlog in the standard
format pymavlink (like QGroundControl and MAVExplorer) reads back, and the sitl-mock console entry point."""

from __future__ import annotations

import asyncio
import json
import os
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from sitl_mock.runtime import MockRuntime
from sitl_mock.scenario import parse_scenario

from .helpers import open_client

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[2]


def scenario(obstacles: list[dict[str, object]] | None = None, height_m: float = 3.0):
    return parse_scenario({"name": "report-test", "vehicle": {"position_ned_m": [0.4, -0.3, -height_m]},
                           "target": {"position_ned_m": [0.0, 0.0, 0.0]}, "obstacles": obstacles or []},
                          "(test)")


async def land_and_record(tmp_path: Path) -> None:
    report, tlog = tmp_path / "out.json", tmp_path / "flight.tlog"
    async with MockRuntime(scenario(), links=["udpin://127.0.0.1:0"], speed=5.0, spawn="air",
                           report_path=report, tlog_path=tlog) as mock:
        gcs = await open_client(mock.port)
        try:
            assert (await gcs.command_long(21)).result == 0
            await mock.wait_until(lambda: not mock.autopilot.armed, 10.0, "landed and disarmed")
        finally:
            assert gcs.transport is not None
            gcs.transport.close()
    results = json.loads(report.read_text())
    assert len(results) == 1
    r = results[0]
    assert r["scenario"] == "report-test" and r["landed"] is True and r["collided"] is False
    assert r["touchdown_error_m"] == pytest.approx(0.5, abs=0.02)  # landed where it was, 0.5 m off target
    # PX4 crawls at MPC_LAND_CRWL below MPC_LAND_ALT3 on SIH's distance sensor (fidelity px4).
    assert r["touchdown_vertical_speed_m_s"] == pytest.approx(0.3, abs=0.05)
    assert r["min_clearance_m"] is None and r["reason"] == "landed"

    log = mavutil.mavlink_connection(str(tlog))
    names: dict[str, int] = {}
    stamps = []
    while (m := log.recv_match()) is not None:
        names[m.get_type()] = names.get(m.get_type(), 0) + 1
        stamps.append(m._timestamp)
    assert names.get("COMMAND_LONG") == 1 and names.get("COMMAND_ACK") == 1  # both directions recorded
    assert names["HEARTBEAT"] >= 3 and names["ATTITUDE_QUATERNION"] > 100
    assert stamps == sorted(stamps) and abs(stamps[0] - time.time()) < 120


def test_that_report_and_tlog_record_the_landing(tmp_path):
    asyncio.run(asyncio.wait_for(land_and_record(tmp_path), timeout=30.0))


async def collide(tmp_path: Path) -> None:
    report = tmp_path / "out.json"
    s = scenario([{"center_ned_m": [0.4, -0.3, -1.5], "radius_m": 0.5}], height_m=4.0)
    async with MockRuntime(s, links=["udpin://127.0.0.1:0"], speed=5.0, spawn="air", report_path=report) as mock:
        gcs = await open_client(mock.port)
        try:
            assert (await gcs.command_long(21)).result == 0
            await mock.wait_until(lambda: bool(mock.results), 10.0, "collision")
            await gcs.wait_for("STATUSTEXT", lambda m: "Crash" in m.text, 2.0)
        finally:
            assert gcs.transport is not None
            gcs.transport.close()
        assert not mock.autopilot.armed  # a crash stops the motors
    r = json.loads(report.read_text())[0]
    assert r["collided"] is True and r["landed"] is False and r["min_clearance_m"] < 0.0


def test_that_a_collision_is_reported_and_ends_the_flight(tmp_path):
    asyncio.run(asyncio.wait_for(collide(tmp_path), timeout=30.0))


def run_cli(*args: str, timeout: float = 20.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sitl_mock.cli", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=timeout, check=False)


def test_that_the_cli_refuses_bad_arguments_with_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nvehicle: {position_ned_m: [0, 0, -5]}\ntarget: {position_ned_m: [0, 0, 0]}\nwat: 1\n")
    r = run_cli("--scenario", str(bad))
    assert r.returncode == 2 and "bad.yaml: wat: unknown key" in r.stderr
    r = run_cli("--mavlink", "tcp://1.2.3.4:5")
    assert r.returncode == 2 and "udpin://" in r.stderr
    r = run_cli("--param", "COM_OBL_RC_ACT=9")
    assert r.returncode == 2 and "COM_OBL_RC_ACT" in r.stderr
    r = run_cli("--report", str(tmp_path / "missing" / "r.json"))
    assert r.returncode == 2 and "does not exist" in r.stderr


async def talk_to(port: int) -> int:
    gcs = await open_client(port)
    try:
        gcs.send(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4))
        hb = await gcs.wait_for("HEARTBEAT", timeout_s=5.0)
        return int(hb.custom_mode)
    finally:
        assert gcs.transport is not None
        gcs.transport.close()


def test_that_the_cli_serves_on_an_os_chosen_port_and_stops_cleanly_on_sigint(tmp_path):
    report = tmp_path / "r.json"
    proc = subprocess.Popen([sys.executable, "-m", "sitl_mock.cli", "--mavlink", "udpin://127.0.0.1:0",
                             "--speed", "2", "--spawn", "air", "--report", str(report)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        assert proc.stdout is not None
        ready, _, _ = select.select([proc.stdout], [], [], 10.0)  # bounded wait for the banner
        assert ready, "sitl-mock printed nothing within 10 s"
        line = proc.stdout.readline()
        port = int(re.search(r"udpin://127\.0\.0\.1:(\d+)", line).group(1))  # type: ignore[union-attr]
        custom = asyncio.run(asyncio.wait_for(talk_to(port), timeout=10.0))
        assert mavutil.interpret_px4_mode(129, custom) == "LOITER"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10.0)
        assert proc.returncode == 0, err
        assert "stopped after" in out
        results = json.loads(report.read_text())
        assert results and results[0]["reason"] == "aborted"  # still flying when stopped
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5.0)
