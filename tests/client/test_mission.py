"""Missions: the file format's strictness (unit) and a mission flown against the mock (integration)."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from offboard.camera_io import UdpFrameSource
from offboard.client_config import load_client_config
from offboard.link import Link
from offboard.mission import MissionError, load_mission, parse_mission, run_mission
from offboard.mockproc import MockProcess

REPO = Path(__file__).resolve().parents[2]


def test_that_a_mission_file_is_parsed_with_defaults():
    m = parse_mission({"name": "m", "steps": ["arm", {"takeoff": {"altitude_m": 5}},
                                             {"land": {"pad": 2, "timeout_s": 50}}]}, "m.yaml")
    assert [s.kind for s in m.steps] == ["arm", "takeoff", "land"]
    assert m.steps[1].args == {"altitude_m": 5.0} and m.steps[2].timeout_s == 50.0
    assert str(m.steps[2]) == "step 3 (land: pad=2)"


@pytest.mark.parametrize(("doc", "message"), [
    ({"steps": [{"fly": {}}]}, "steps.1: unknown step 'fly'"),
    ({"steps": [{"takeoff": {}}]}, "steps.1.takeoff.altitude_m: missing key"),
    ({"steps": [{"takeoff": {"altitude_m": "high"}}]}, "steps.1.takeoff.altitude_m: expected a number"),
    ({"steps": ["arm", {"goto": {"north_m": 1, "east_m": 2, "up_m": float("nan")}}]}, "steps.2.goto.up_m: must be"),
    ({"steps": [{"land": {"pad": 1, "speed": 2}}]}, "steps.1.land.speed: unknown key"),
    ({"steps": [{"land": {"pad": 1.5}}]}, "steps.1.land.pad: expected a whole number"),
    ({"steps": []}, "steps: expected a non-empty list"),
    ({"name": "x", "step": []}, "step: unknown key"),
    ([1, 2], "(top level)"),
])
def test_that_a_malformed_mission_is_refused_naming_the_step_and_key(doc, message):
    with pytest.raises(MissionError, match=message.replace("(", r"\(").replace(")", r"\)")):
        parse_mission(doc, "m.yaml")


def test_that_an_unreadable_or_invalid_yaml_mission_is_refused(tmp_path):
    with pytest.raises(MissionError, match="cannot read"):
        load_mission(tmp_path / "none.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("steps: [arm\n")
    with pytest.raises(MissionError, match="not valid YAML"):
        load_mission(bad)


@pytest.mark.integration
@pytest.mark.slow
def test_that_a_mission_lands_visually_on_pad_1_then_on_pad_2(tmp_path):
    # configs/missions/two-pads.yaml on its world: ground start, arm, take off, visual landing on pad 1,
    # take off again, fly to 5 m short of pad 2, visual landing on pad 2; both judged by the mock's truth.
    mission = load_mission(REPO / "configs" / "missions" / "two-pads.yaml")
    cfg = load_client_config()

    async def run():
        frames = UdpFrameSource("127.0.0.1", 0)
        await frames.start()
        try:
            mock = MockProcess(REPO / "configs" / "missions" / "two-pads-world.yaml", frames.local_port,
                               tmp_path / "report.json", spawn="ground")
            async with mock:
                link = await Link.connect(f"udpout://127.0.0.1:{mock.port}", 10.0)
                try:
                    await link.wait_for(lambda t: t.attitude is not None and t.health_ok, 10.0, "healthy")
                    rep = await run_mission(link, frames, cfg, mission, log_dir=tmp_path)
                finally:
                    await link.close()
            return rep, mock.results()
        finally:
            frames.close()

    rep, truth = asyncio.run(asyncio.wait_for(run(), 300.0))
    assert rep.ok, rep
    assert [r.pad for r in rep.landings] == [1, 2]
    landed = [r for r in truth if r["landed"] and r["time_s"] > 1.0]  # hops after a thrust cut are short
    assert len(landed) == 2, truth
    for r, pad in zip(landed, (1, 2), strict=True):
        assert r["extra"]["pad"] == pad, r  # the mock judges each touchdown from the nearest pad
        assert r["touchdown_error_m"] < 0.10 and abs(r["touchdown_vertical_speed_m_s"]) < 0.3, r
    assert (tmp_path / "landing-2-pad-2.csv").exists()
