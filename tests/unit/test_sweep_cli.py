"""`offboard sweep`: table, JSON, plot, refusal of bad scenarios while the others fly."""

from __future__ import annotations

import json
from pathlib import Path

from offboard.cli import main

GOOD = """name: good
vehicle:
  position_ned_m: [-4.0, 1.0, -5.0]
target:
  position_ned_m: [0.0, 0.0, 0.0]
"""
BAD = """name: bad
vehicle:
  position_ned_m: [-4.0, 1.0, -5.0]
  speed: 3
target:
  position_ned_m: [0.0, 0.0, 0.0]
"""


def test_that_the_sweep_flies_the_good_scenarios_and_reports_the_refused_ones(tmp_path: Path, capsys):
    (tmp_path / "good.yaml").write_text(GOOD)
    (tmp_path / "bad.yaml").write_text(BAD)
    out = tmp_path / "out.json"
    png = tmp_path / "out.png"
    code = main(["sweep", str(tmp_path), "--json", str(out), "--plot", str(png), "-q", "--workers", "1"])
    captured = capsys.readouterr()
    assert code == 2
    assert "bad.yaml: vehicle.speed: unknown key" in captured.err
    results = json.loads(out.read_text())
    by = {(r["scenario"], r["law"]): r for r in results}
    assert set(by) == {("good", "product"), ("good", "paper"), ("bad", "product"), ("bad", "paper")}
    assert by[("good", "product")]["landed"] is True
    assert by[("bad", "paper")]["reason"] == "refused"
    for key in ("scenario", "landed", "collided", "touchdown_error_m", "touchdown_speed_m_s",
                "touchdown_vertical_speed_m_s", "time_s", "min_clearance_m", "reason"):
        assert key in by[("good", "product")]
    assert "good" in captured.out and "landed" in captured.out
    assert png.stat().st_size > 10_000


def test_that_a_vehicle_the_law_cannot_fly_is_refused_and_the_sweep_goes_on(tmp_path: Path, capsys):
    for i in range(8):  # enough flights for the process pool
        (tmp_path / f"g{i}.yaml").write_text(GOOD.replace("name: good", f"name: g{i}"))
    (tmp_path / "heavy.yaml").write_text(GOOD.replace("name: good", "name: heavy")
                                         + "vehicle_params:\n  hover_thrust: 0.96\n")
    out = tmp_path / "out.json"
    assert main(["sweep", str(tmp_path), "--json", str(out), "-q", "--law", "product", "--workers", "2"]) == 2
    assert "heavy.yaml: vehicle_params.hover_thrust" in capsys.readouterr().err
    results = json.loads(out.read_text())
    assert sum(r["landed"] for r in results) == 8 and len(results) == 9


def test_that_a_sweep_of_landable_scenarios_exits_zero_and_a_pool_gives_the_same_results(tmp_path: Path):
    for i in range(5):
        (tmp_path / f"g{i}.yaml").write_text(GOOD.replace("name: good", f"name: g{i}").replace("-4.0", str(-2.0 - i)))
    serial, pooled = tmp_path / "s.json", tmp_path / "p.json"
    assert main(["sweep", str(tmp_path), "--json", str(serial), "-q", "--workers", "1"]) == 0
    assert main(["sweep", str(tmp_path), "--json", str(pooled), "-q", "--workers", "2"]) == 0
    assert json.loads(serial.read_text()) == json.loads(pooled.read_text())


def test_that_an_unknown_law_or_missing_path_is_a_usage_error(tmp_path: Path, capsys):
    (tmp_path / "good.yaml").write_text(GOOD)
    assert main(["sweep", str(tmp_path), "--law", "nonesuch", "-q"]) == 2
    assert "nonesuch" in capsys.readouterr().err
    assert main(["sweep", str(tmp_path / "nope"), "-q"]) == 2
