"""tools/plot_flight.py: a lockstep flight's log and a pymavlink-written tlog become a PNG."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mav

from offboard.config import load_law
from offboard.flightlog import read_flight_log
from offboard.sim.ideal import IdealSource
from offboard.sim.lockstep import SimConfig, fly
from sitl_mock.scenario import parse_scenario

REPO = Path(__file__).resolve().parents[2]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _tool():
    spec = importlib.util.spec_from_file_location("plot_flight", REPO / "tools" / "plot_flight.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["plot_flight"] = module
    spec.loader.exec_module(module)
    return module


def _stamp(t_s: float) -> bytes:
    return int((1.7e9 + t_s) * 1e6).to_bytes(8, "big")


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """A short ideal-measurement landing with estimation, its flight log, a report, and its path."""
    out = tmp_path_factory.mktemp("flight")
    doc = {"name": "plot", "vehicle": {"position_ned_m": [-3.0, 1.0, -4.0]}, "target": {"position_ned_m": [0, 0, 0]},
           "vehicle_params": {"hover_thrust": 0.6}, "time_limit_s": 30.0}
    s = parse_scenario(doc, "<plot>")
    cfg = SimConfig(record_every_s=0.05, assumed_hover_thrust=0.5, imu_rate_hz=250.0, estimate_hover=True,
                    flight_log=out / "flight.csv")
    f = fly(s, load_law("product"), lambda sc: IdealSource(sc, sc.noise), cfg)
    assert f.result.landed
    (out / "report.json").write_text(json.dumps([f.result.to_json()]), encoding="utf-8")
    return out, f


def test_the_lockstep_flight_log_has_one_row_per_control_tick(flight):
    out, f = flight
    log = read_flight_log(out / "flight.csv")
    n = len(log["time_s"])
    assert n == pytest.approx(f.result.time_s * 50.0, abs=2)  # 50 Hz control
    assert set(log["phase"].tolist()) <= {"fly", "cut", "landed"} and "track" in set(log["law_mode"].tolist())
    assert log["hover_thrust"][0] == 0.5 and log["hover_thrust"][-1] == pytest.approx(0.6, abs=0.03)
    assert log["hover_valid"][-1]


def test_it_draws_the_log_with_a_local_position_tlog(flight, tmp_path):
    out, f = flight
    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    tlog = tmp_path / "local.tlog"
    with tlog.open("wb") as fh:
        for s in f.trajectory:
            p, v = s.position_ned_m, s.velocity_ned_m_s
            msg = mav.MAVLink_local_position_ned_message(int(s.time_s * 1000), p[0], p[1], p[2] + 0.15, *v)
            fh.write(_stamp(s.time_s) + msg.pack(link))
    tool = _tool()
    truth = tool.read_tlog(tlog)
    assert truth is not None and truth.label.startswith("autopilot estimate")
    assert len(truth.time_s) == len(f.trajectory)
    png = tmp_path / "out" / "flight.png"
    assert tool.main([str(out / "flight.csv"), "--tlog", str(tlog), "--report", str(out / "report.json"),
                      "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == PNG_MAGIC and png.stat().st_size > 20_000


def test_it_prefers_hil_state_quaternion_as_the_truth(flight, tmp_path):
    _, f = flight
    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    tlog = tmp_path / "hil.tlog"
    lat0, lon0, alt0 = 47.397742, 8.545594, 488.0
    with tlog.open("wb") as fh:
        home = mav.MAVLink_home_position_message(int(lat0 * 1e7), int(lon0 * 1e7), int(alt0 * 1000), 0.0, 0.0, 0.0,
                                                 [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
        fh.write(_stamp(0.0) + home.pack(link))
        for s in f.trajectory:
            p, v = s.position_ned_m, s.velocity_ned_m_s
            lat = lat0 + p[0] / 111_319.49
            msg = mav.MAVLink_hil_state_quaternion_message(
                int(s.time_s * 1e6), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(lat * 1e7), int(lon0 * 1e7),
                int((alt0 - p[2] - 0.15) * 1000), int(v[0] * 100), int(v[1] * 100), int(v[2] * 100), 0, 0, 0, 0, 0)
            fh.write(_stamp(s.time_s) + msg.pack(link))
            local = mav.MAVLink_local_position_ned_message(int(s.time_s * 1000), 99.0, 99.0, 99.0, 0.0, 0.0, 0.0)
            fh.write(_stamp(s.time_s) + local.pack(link))
    truth = _tool().read_tlog(tlog)
    assert truth is not None and truth.label.startswith("truth")
    start = f.trajectory[0].position_ned_m
    assert truth.position_ned_m[0, 0] == pytest.approx(start[0], abs=0.05)
    assert truth.position_ned_m[0, 2] == pytest.approx(start[2] + 0.15, abs=0.01)


def test_without_a_tlog_it_still_draws_and_a_bad_log_is_refused(flight, tmp_path, capsys):
    out, _ = flight
    tool = _tool()
    png = tmp_path / "alone.png"
    assert tool.main([str(out / "flight.csv"), "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == PNG_MAGIC
    bad = tmp_path / "bad.csv"
    bad.write_text("not,a,log\n", encoding="utf-8")
    assert tool.main([str(bad), "--out", str(tmp_path / "x.png")]) == 2
    assert "not a flight log" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()
