"""Generated scenario sets end to end: `offboard generate`, a campaign with a ``generate:`` section (ideal
measurements), its tags in the results rows, the breakdown by tag and the failures list; the estimate_hover
axis."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import pytest
import yaml

from offboard.cli import main
from offboard.sim.breakdown import breakdown, failure_reason, failures
from offboard.sim.campaign import expand, parse_campaign, resolve_laws
from offboard.sim.results_store import read_rows
from sitl_mock.config import ConfigError

GEN: dict[str, Any] = {
    "name": "e2e", "count": 4, "seed": 3,
    "pad": {"north_m": {"uniform": [-5.0, 5.0]}, "east_m": {"uniform": [-5.0, 5.0]}},
    "start": {"distance_m": {"uniform": [3.0, 5.0]}, "height_m": {"uniform": [3.0, 5.0]}},
    "obstacles": {"classes": {"none": 1, "near_pad": 1, "line_of_sight": 1, "both": 1}},
    "time_limit_s": 40.0,
}


def write_spec(root: Path, **extra: Any) -> Path:
    path = root / "campaign.yaml"
    path.write_text(yaml.safe_dump({"name": "gen", "laws": ["product"], "measurements": "ideal", "generate": GEN,
                                    **extra}))
    return path


def test_that_generate_writes_a_set_the_sweep_flies(tmp_path: Path, capsys):
    spec = write_spec(tmp_path)
    out = tmp_path / "set"
    assert main(["generate", str(spec), "--out", str(out), "--count", "3", "--seed", "5"]) == 0
    assert "3 scenarios of e2e (seed 5)" in capsys.readouterr().out
    assert sorted(p.name for p in out.glob("*.yaml")) == ["e2e-0000.yaml", "e2e-0001.yaml", "e2e-0002.yaml"]
    assert json.loads((out / "index.json").read_text())["seed"] == 5
    assert main(["sweep", str(out), "--law", "product", "-q", "--workers", "1"]) == 0
    assert main(["generate", str(spec), "--out", str(out), "--seed", "6"]) == 2  # another set: refused
    assert "another spec" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**GEN, "start": {"height_m": 0.0}}))
    assert main(["generate", str(bad), "--out", str(tmp_path / "b")]) == 2
    assert "bad.yaml: start.height_m: every value must be > 0" in capsys.readouterr().err


def test_that_a_campaign_flies_its_generated_set_and_breaks_the_results_down_by_tag(tmp_path: Path, capsys):
    spec = write_spec(tmp_path)
    out = tmp_path / "out"
    assert main(["campaign", str(spec), "--out", str(out), "--format", "csv", "-q", "--workers", "1"]) == 0
    printed = capsys.readouterr().out
    assert "by obstacle_class" in printed and "failures" in printed
    rows = read_rows(out / "results.csv")
    assert len(rows) == 4 and all(r["landed"] and not r["collided"] for r in rows)
    index = json.loads((out / "scenarios" / "index.json").read_text())
    by_name = {s["name"]: s["tags"] for s in index["scenarios"]}
    for r in rows:
        assert r["t:obstacle_class"] == by_name[r["scenario"]]["obstacle_class"]
        assert r["t:start_height_m"] == pytest.approx(by_name[r["scenario"]]["start_height_m"])
        assert r["n_obstacles"] == r["t:n_near_pad"] + r["t:n_line_of_sight"]
    groups = json.loads((out / "breakdown.json").read_text())["groups"]
    assert groups[0]["group"] == "all flights" and groups[0]["flights"] == 4
    classes = {g["group"]: g["flights"] for g in groups if g["by"] == "obstacle_class"}
    assert sum(classes.values()) == 4 and len(classes) > 1
    assert (out / "by_tag.png").stat().st_size > 5000 and (out / "success_rate.png").exists()
    with (out / "failures.csv").open() as fh:
        assert list(csv.DictReader(fh)) == []
    # a rerun flies nothing and writes the same rows; a changed generator spec is refused, not mixed
    assert main(["campaign", str(spec), "--out", str(out), "--format", "csv", "-q", "--workers", "1"]) == 0
    assert len(read_rows(out / "results.csv")) == 4
    gen2 = {**GEN, "seed": 4}
    spec.write_text(yaml.safe_dump({"name": "gen", "laws": ["product"], "measurements": "ideal", "generate": gen2}))
    assert main(["campaign", str(spec), "--out", str(out), "--format", "csv", "-q", "--workers", "1"]) == 2
    assert "another spec" in capsys.readouterr().err
    assert main(["campaign", str(spec), "--out", str(out), "--format", "csv", "-q", "--workers", "1",
                 "--fresh"]) == 0
    assert json.loads((out / "scenarios" / "index.json").read_text())["seed"] == 4
    assert len(read_rows(out / "results.csv")) == 4


def test_that_failures_are_listed_with_their_reason():
    base = {"index": 0, "condition": "product", "source": "s.yaml", "scenario": "s", "collided": False,
            "landed": True, "touchdown_error_m": 0.01, "touchdown_vertical_speed_m_s": 0.1,
            "touchdown_speed_m_s": 0.1, "reason": "landed", "detail": "", "time_s": 9.0, "t:obstacle_class": "none"}
    rows = [base, {**base, "index": 1, "scenario": "far", "touchdown_error_m": 0.2},
            {**base, "index": 2, "scenario": "hard", "touchdown_vertical_speed_m_s": 0.4},
            {**base, "index": 3, "scenario": "late", "landed": False, "reason": "timed_out",
             "touchdown_error_m": None, "t:obstacle_class": "both"},
            {**base, "index": 4, "scenario": "hit", "landed": False, "collided": True, "reason": "collided",
             "touchdown_error_m": None, "t:obstacle_class": "both"}]
    assert [failure_reason(r) for r in rows] == [None, "landed_off", "landed_hard", "timed_out", "collided"]
    assert [f["scenario"] for f in failures(rows)] == ["far", "hard", "late", "hit"]
    groups = {(g.by, g.group): g for g in breakdown(rows)}
    assert groups[("all", "all flights")].succeeded == 1
    both = groups[("obstacle_class", "both")]
    assert both.flights == 2 and both.failures == {"collided": 1, "timed_out": 1}


def test_that_the_estimate_hover_axis_flies_with_the_hover_estimator(tmp_path: Path):
    (tmp_path / "s.yaml").write_text(yaml.safe_dump({"name": "s", "vehicle": {"position_ned_m": [-2.0, 0.0, -3.0]},
                                                     "target": {"position_ned_m": [0.0, 0.0, 0.0]}}))
    spec = parse_campaign({"name": "h", "scenarios": ["s.yaml"], "grid": {
        "vehicle_params.hover_thrust": [0.6], "assumed_hover_thrust": [0.5], "estimate_hover": [False, True]}},
        "c.yaml", tmp_path)
    flights = expand(spec, resolve_laws(spec.laws))
    assert [f.estimate_hover for f in flights] == [False, True]
    from offboard.sim.campaign import fly_spec

    off, on = (fly_spec(f)[0].result for f in flights)
    assert on.landed and on.touchdown_error_m is not None and on.touchdown_error_m < 0.1
    assert off.touchdown_error_m is None or off.touchdown_error_m > on.touchdown_error_m  # the belief's error
    with pytest.raises(ConfigError, match=r"grid\.estimate_hover"):
        parse_campaign({"name": "h", "scenarios": ["s.yaml"], "grid": {"estimate_hover": [1]}}, "c.yaml", tmp_path)
    with pytest.raises(ConfigError, match="either scenarios"):
        parse_campaign({"name": "h", "scenarios": ["s.yaml"], "generate": GEN}, "c.yaml", tmp_path)
