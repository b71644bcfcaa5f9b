"""Bad input to the client's commands: a clear message naming what and where, a non-zero exit, and the vehicle
left in a safe state."""

from __future__ import annotations

import asyncio
import socket
from pathlib import Path

import pytest
import yaml

from offboard.cli import main
from offboard.mockproc import MockProcess

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "configs" / "scenarios" / "fig1" / "fig1-v1-x-5-h7.yaml"


def _config(tmp_path: Path, **timeouts: float) -> Path:
    doc = yaml.safe_load((REPO / "configs" / "client.yaml").read_text())
    doc["timeouts"].update(timeouts)
    path = tmp_path / "client.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_that_a_malformed_url_is_refused_with_its_name(tmp_path, capsys):
    assert main(["land", "--connect", "bogus://nowhere", "--camera", "udp://127.0.0.1:0",
                 "--config", str(_config(tmp_path, connect_s=2.0)), "-q"]) == 2
    assert "bogus://nowhere" in capsys.readouterr().err


def test_that_no_autopilot_is_a_clear_error_within_the_connect_timeout(tmp_path, capsys):
    url = f"udpout://127.0.0.1:{_free_udp_port()}"
    assert main(["land", "--connect", url, "--camera", "udp://127.0.0.1:0",
                 "--config", str(_config(tmp_path, connect_s=1.5)), "-q"]) == 2
    err = capsys.readouterr().err
    assert "no autopilot heartbeat within 1.5 s" in err and url in err


def test_that_a_bad_camera_url_and_a_bad_config_are_refused(tmp_path, capsys):
    assert main(["land", "--camera", "rtsp-ish", "--config", str(_config(tmp_path)), "-q"]) == 2
    assert "rtsp-ish" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("law: product\n")
    assert main(["land", "--config", str(bad), "-q"]) == 2
    assert f"{bad}: camera: missing key" in capsys.readouterr().err


def test_that_malformed_missions_and_unknown_pads_are_refused_before_flying(tmp_path, capsys):
    m = tmp_path / "m.yaml"
    m.write_text("steps:\n  - arm\n  - takeoff: {altitude_m: high}\n")
    assert main(["mission", str(m), "-q"]) == 2
    assert f"{m}: steps.2.takeoff.altitude_m: expected a number" in capsys.readouterr().err
    m.write_text("steps:\n  - land: {pad: 7}\n")
    assert main(["mission", str(m), "-q"]) == 2
    assert "no pad 7" in capsys.readouterr().err


@pytest.mark.integration
@pytest.mark.slow
def test_that_no_frames_and_a_step_the_autopilot_refuses_leave_the_vehicle_safe(tmp_path, capsys):
    cfg = _config(tmp_path, frames_s=1.0)

    async def run():
        mock = MockProcess(SCENARIO, camera_port=None, report=tmp_path / "r.json", spawn="air")
        async with mock:
            url = f"udpout://127.0.0.1:{mock.port}"
            no_frames = await asyncio.to_thread(main, ["land", "--connect", url, "--camera", "udp://127.0.0.1:0",
                                                       "--config", str(cfg), "-q"])
            m = tmp_path / "m.yaml"
            m.write_text("name: refused\nsteps:\n  - disarm: {timeout_s: 3}\n")  # disarm in the air: refused
            refused = await asyncio.to_thread(main, ["mission", str(m), "--connect", url, "--camera",
                                                     "udp://127.0.0.1:0", "--config", str(cfg), "-q"])
            for _ in range(300):  # the failsafe Land from 7 m: wait (30 s at most) for the mock's touchdown
                if mock.results():
                    break
                await asyncio.sleep(0.1)
        return no_frames, refused, mock.results()

    no_frames, refused, truth = asyncio.run(asyncio.wait_for(run(), 90.0))
    out = capsys.readouterr().out
    assert no_frames == 1 and "no camera frame within 1 s" in out
    assert refused == 1 and "step 1 (disarm)" in out and "vehicle left in land" in out
    assert truth and truth[-1]["landed"], truth  # the failsafe Land brought it down
