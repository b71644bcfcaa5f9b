"""The product on a real PX4 SITL SIH (skipped without ``PX4_SITL_BUILD``): the camera side-car renders SIH's
ground truth, the client flies ``offboard mission``'s steps — arm, take off, visual landing on the pad — through
MAVSDK on PX4's offboard-API link, and the side-car's ground-truth report judges the touchdown."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from offboard.camera_io import UdpFrameSource
from offboard.client_config import load_client_config
from offboard.link import Link
from offboard.mission import MissionReport, parse_mission, run_mission
from tests.px4.sitl import Px4Sitl

pytestmark = [pytest.mark.px4, pytest.mark.integration, pytest.mark.slow]
REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "configs" / "scenarios" / "fig1" / "fig1-v1-x-5-h7.yaml"  # home 5 m south of the pad
MISSION = {"name": "px4-visual-landing", "steps": ["arm", {"takeoff": {"altitude_m": 7.0}}, {"land": {"pad": 1}}]}


@contextlib.contextmanager
def _sidecar(px4: Px4Sitl, camera_port: int, report: Path) -> Iterator[subprocess.Popen[bytes]]:
    cmd = [sys.executable, "-m", "sitl_mock.sidecar_cli", "--connect", px4.sidecar_url, "--scenario", str(SCENARIO),
           "--camera-udp", f"127.0.0.1:{camera_port}", "--report", str(report)]
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    try:
        yield proc
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_that_the_client_lands_visually_on_px4_sitl(px4_sitl: Px4Sitl, tmp_path: Path) -> None:
    cfg = load_client_config()
    report = tmp_path / "truth.json"

    async def run() -> MissionReport:
        frames = UdpFrameSource("127.0.0.1", 0)
        await frames.start()
        try:
            with _sidecar(px4_sitl, frames.local_port, report):
                link = await Link.connect(px4_sitl.mavsdk_url, 30.0)
                try:
                    await link.wait_for(lambda t: t.attitude is not None and t.health_ok, 60.0, "PX4 healthy")
                    rep = await run_mission(link, frames, cfg, parse_mission(MISSION, "px4"), log_dir=tmp_path)
                finally:
                    await link.close()
                await asyncio.sleep(1.0)  # the side-car writes its report after every result
            return rep
        finally:
            frames.close()

    rep = asyncio.run(asyncio.wait_for(run(), 300.0))
    assert rep.ok, rep
    truth = json.loads(report.read_text())
    landed = [r for r in truth if r["landed"]]
    assert landed and not landed[0]["collided"], truth
    print(f"\nPX4 SITL visual landing (side-car truth): {landed[0]['touchdown_error_m']:.3f} m from the pad, "
          f"{landed[0]['touchdown_vertical_speed_m_s']:.3f} m/s vertical")
    assert landed[0]["touchdown_error_m"] < 0.10, truth
    assert abs(landed[0]["touchdown_vertical_speed_m_s"]) < 0.3, truth
