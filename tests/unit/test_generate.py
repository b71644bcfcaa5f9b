"""The scenario-set generator (offboard/sim/generate.py, scenario_set.py): distributions, seeded
reproducibility, the placement rules over many draws, refused specs naming the key."""

from __future__ import annotations

import copy
import json
import math
import random
import re
from pathlib import Path
from typing import Any

import pytest
import yaml

from offboard.sim.generate import (
    GenerateError,
    SphereDraw,
    generate,
    parse_dist,
    parse_generator,
    segment_hits_sphere,
    sphere_violations,
)
from offboard.sim.scenario_set import load_generator, merge, read_spec, tags_by_file, write_set
from sitl_mock.config import ConfigError
from sitl_mock.scenario import parse_scenario

REPO = Path(__file__).resolve().parents[2]
REGRESSION = REPO / "configs" / "campaigns" / "regression.yaml"

SPEC: dict[str, Any] = {
    "name": "t", "count": 40, "seed": 7,
    "pad": {"layout": {"choice": ["board-4m", "single-4m"]}, "north_m": {"uniform": [-10.0, 10.0]},
            "east_m": {"uniform": [-10.0, 10.0]}},
    "start": {"distance_m": {"uniform": [0.0, 12.0]}, "height_m": {"uniform": [2.0, 20.0]},
              "speed_m_s": {"uniform": [0.0, 1.0]}, "yaw_deg": {"uniform": [-180.0, 180.0]}},
    "obstacles": {"classes": {"none": 1, "near_pad": 1, "line_of_sight": 1, "both": 1},
                  "near_pad": {"count": {"randint": [1, 3]}}},
    "vehicle_params": {"hover_thrust": {"uniform": [0.4, 0.6]}},
    "camera": {"render": {"noise_sigma_dn": {"uniform": [0.0, 2.0]}}},
}


def spec_of(doc: dict[str, Any], **kw: Any) -> Any:
    return parse_generator(doc, "gen.yaml", **kw)


def test_that_the_distributions_draw_within_their_ranges():
    rng = random.Random(1)
    u = parse_dist({"uniform": [1.0, 2.0]}, "f: k")
    assert all(1.0 <= u.draw(rng) <= 2.0 for _ in range(500))
    ri = parse_dist({"randint": [1, 3]}, "f: k")
    assert {ri.draw(rng) for _ in range(300)} == {1, 2, 3}
    n = parse_dist({"normal": [0.0, 5.0], "min": -1.0, "max": 1.0}, "f: k")
    xs = [n.draw(rng) for _ in range(500)]
    assert min(xs) == -1.0 and max(xs) == 1.0
    c = parse_dist({"choice": ["a", "b"], "weights": [1.0, 0.0]}, "f: k")
    assert {c.draw(rng) for _ in range(100)} == {"a"}
    assert parse_dist([1.0, 2.0], "f: k").draw(rng) == [1.0, 2.0]  # a list is a constant


@pytest.mark.parametrize(("value", "message"), [
    ({"uniform": [2.0, 1.0]}, "k.uniform: LO must be <= HI"),
    ({"uniform": [1.0]}, "k.uniform: expected"),
    ({"uniform": [0.0, float("inf")]}, "k.uniform: expected"),
    ({"randint": [0.5, 2]}, "k.randint: expected two integers"),
    ({"normal": [0.0, -1.0]}, "k.normal: SD must be >= 0"),
    ({"choice": []}, "k.choice: expected a non-empty list"),
    ({"choice": [1, 2], "weights": [1]}, "k.weights"),
    ({"uniform": [0, 1], "choice": [1]}, "k: give one distribution"),
    ({"uniform": [0, 1], "scale": 2}, "k.scale: unknown key"),
    ({"lo": 1}, "k: expected a value or one of"),
])
def test_that_a_bad_distribution_is_refused_naming_the_key(value: Any, message: str):
    with pytest.raises(GenerateError, match=re.escape(message)):
        parse_dist(value, "f.yaml: k")


def test_that_a_set_is_reproducible_from_its_seed_and_changes_with_it():
    a = [g.document for g in generate(spec_of(SPEC))]
    b = [g.document for g in generate(spec_of(copy.deepcopy(SPEC)))]
    assert a == b
    c = [g.document for g in generate(spec_of(SPEC, seed=8))]
    assert all(x["vehicle"] != y["vehicle"] for x, y in zip(a, c, strict=True))
    assert [g.document for g in generate(spec_of(SPEC, count=5))] == a[:5]  # scenario i does not depend on count


def test_that_a_wind_variant_keeps_the_pads_starts_and_spheres():
    windy = merge(SPEC, {"wind": {"speed_m_s": 3.0, "gust_amplitude_m_s": 1.0}})
    for calm, wind in zip(generate(spec_of(SPEC)), generate(spec_of(windy)), strict=True):
        for key in ("vehicle", "pads", "obstacles", "vehicle_params", "camera"):
            assert calm.document[key] == wind.document[key]
        v = wind.document["wind"]["velocity_ned_m_s"]
        assert math.hypot(v[0], v[1]) == pytest.approx(3.0, abs=1e-3) and wind.tags["gust_amplitude_m_s"] == 1.0
        assert calm.document["wind"]["velocity_ned_m_s"] == [0.0, 0.0, 0.0]


def test_that_every_draw_keeps_the_placement_rules_and_is_a_valid_scenario():
    spec = spec_of(SPEC, count=300)
    classes: dict[str, int] = {}
    for g in generate(spec):
        doc, tags = g.document, g.tags
        parse_scenario(doc, g.name)  # the loader's own checks: above ground, clear of spheres, pad on the ground
        classes[tags["obstacle_class"]] = classes.get(tags["obstacle_class"], 0) + 1
        pad = doc["pads"][0]["position_ned_m"]
        start = tuple(doc["vehicle"]["position_ned_m"])
        assert 2.0 <= -start[2] <= 20.0 and math.hypot(start[0] - pad[0], start[1] - pad[1]) <= 12.0 + 1e-3
        spheres = [SphereDraw(tuple(o["center_ned_m"]), o["radius_m"], "") for o in doc["obstacles"]]
        for i, s in enumerate(spheres):
            assert sphere_violations(spec, s, (pad[0], pad[1]), start, spheres[:i]) == []
            assert math.hypot(s.center_ned_m[0] - pad[0], s.center_ned_m[1] - pad[1]) - s.radius_m >= 1.0
            assert -s.center_ned_m[2] - s.radius_m >= 0.05 and math.dist(s.center_ned_m, start) - s.radius_m >= 1.0
        n_near, n_los = tags["n_near_pad"], tags["n_line_of_sight"]
        assert len(spheres) == n_near + n_los
        assert (n_near > 0) == (tags["obstacle_class"] in ("near_pad", "both"))
        assert (n_los > 0) == (tags["obstacle_class"] in ("line_of_sight", "both"))
        for s in spheres[:n_near]:  # near the pad: the silhouette 1-2 m from the centre
            assert math.hypot(s.center_ned_m[0] - pad[0], s.center_ned_m[1] - pad[1]) - s.radius_m <= 2.0 + 1e-3
        for s in spheres[n_near:]:  # across the line of sight: the start -> pad line goes through it
            assert segment_hits_sphere(start, pad, s.center_ned_m, s.radius_m)
        if n_los:
            assert tags["pad_hidden_at_start"]
        assert 0.4 <= doc["vehicle_params"]["hover_thrust"] <= 0.6 and tags["hover_thrust"] == \
            doc["vehicle_params"]["hover_thrust"]
        assert tags["pad_layout"] in ("board-4m", "single-4m")
    assert set(classes) == {"none", "near_pad", "line_of_sight", "both"} and min(classes.values()) > 40


def test_that_the_regression_spec_has_spheres_near_the_pad_and_on_the_line_of_sight_in_at_least_half():
    spec = load_generator(REGRESSION)
    assert spec.count >= 200
    items = generate(spec)
    near = sum(g.tags["n_near_pad"] > 0 for g in items)
    los = sum(g.tags["n_line_of_sight"] > 0 for g in items)
    assert near >= len(items) / 2 and los >= len(items) / 2
    assert all(g.document["wind"]["velocity_ned_m_s"] == [0.0, 0.0, 0.0] for g in items)
    assert len({g.document["vehicle"]["yaw_deg"] for g in items}) == len(items)
    assert len({tuple(g.document["pads"][0]["position_ned_m"]) for g in items}) == len(items)
    wind = load_generator(REGRESSION.parent / "regression-wind.yaml")
    assert [g.document["obstacles"] for g in generate(wind)] == [g.document["obstacles"] for g in items]


def test_that_impossible_spheres_are_an_error_not_a_hang():
    doc = merge(SPEC, {"obstacles": {"near_pad": {"distance_m": 0.5}, "max_tries": 20}})
    doc["obstacles"]["classes"] = {"near_pad": 1}  # the landing zone's 1 m: no room at 0.5 m
    message = "gen.yaml: obstacles: scenario 0: could not place the near_pad sphere 1"
    with pytest.raises(GenerateError, match=re.escape(message)):
        generate(spec_of(doc))


@pytest.mark.parametrize(("change", "key"), [
    ({"colour": 1}, "gen.yaml: colour: unknown key"),
    ({"name": "a b"}, "gen.yaml: name:"),
    ({"count": 0}, "gen.yaml: count:"),
    ({"seed": "x"}, "gen.yaml: seed:"),
    ({"start": {"height_m": {"uniform": [-1.0, 5.0]}}}, "gen.yaml: start.height_m: every value must be > 0"),
    ({"start": {"distance_m": "far"}}, "gen.yaml: start.distance_m: expected numbers"),
    ({"start": {"altitude_m": 3.0}}, "gen.yaml: start.altitude_m: unknown key"),
    ({"pad": {"layout": 3}}, "gen.yaml: pad.layout:"),
    ({"obstacles": {"classes": {"trees": 1}}}, "gen.yaml: obstacles.classes.trees: unknown class"),
    ({"obstacles": {"classes": {"none": 0, "near_pad": 0, "line_of_sight": 0, "both": 0}}},
     "gen.yaml: obstacles.classes: the weights are all 0"),
    ({"obstacles": {"near_pad": {"count": {"uniform": [1, 2]}}}},
     "gen.yaml: obstacles.near_pad.count: expected integers"),
    ({"obstacles": {"line_of_sight": {"fraction": {"uniform": [0.5, 1.5]}}}},
     "gen.yaml: obstacles.line_of_sight.fraction: every value must be <= 1"),
    ({"obstacles": {"sphere_gap_m": -1}}, "gen.yaml: obstacles.sphere_gap_m:"),
    ({"wind": {"speed_m_s": {"uniform": [-1.0, 1.0]}}}, "gen.yaml: wind.speed_m_s: every value must be >= 0"),
    ({"wind": {"gusts": 1}}, "gen.yaml: wind.gusts: unknown key"),
    ({"camera": {"render": {"noise_sigma_dn": {"uniform": [2.0, 1.0]}}}},
     "gen.yaml: camera.render.noise_sigma_dn.uniform: LO must be <= HI"),
])
def test_that_a_bad_spec_is_refused_naming_the_file_and_key(change: dict[str, Any], key: str):
    with pytest.raises(GenerateError, match=re.escape(key)):
        spec_of(merge(SPEC, change))


def test_that_a_value_the_scenario_loader_refuses_names_the_spec_and_the_key(tmp_path: Path):
    doc = merge(SPEC, {"count": 2, "vehicle_params": {"rotor_count": 4}})
    with pytest.raises(ConfigError, match=r"gen.yaml \(scenario t-0000\): vehicle_params.rotor_count: unknown key"):
        write_set(spec_of(doc), tmp_path / "set")
    assert not (tmp_path / "set").exists()


def test_that_a_set_is_written_with_its_index_and_rewritten_identically(tmp_path: Path):
    spec = spec_of(merge(SPEC, {"count": 5}))
    out = tmp_path / "set"
    items = write_set(spec, out)
    files = sorted(p.name for p in out.glob("*.yaml"))
    assert files == [f"t-{i:04d}.yaml" for i in range(5)]
    index = json.loads((out / "index.json").read_text())
    assert index["count"] == 5 and index["fingerprint"] == spec.fingerprint
    assert [s["tags"] for s in index["scenarios"]] == [json.loads(json.dumps(g.tags)) for g in items]
    assert yaml.safe_load((out / files[0]).read_text()) == items[0].document
    before = {p.name: p.read_text() for p in out.iterdir()}
    write_set(spec, out)
    assert {p.name: p.read_text() for p in out.iterdir()} == before
    tags = tags_by_file([out])
    assert tags[str(out / files[0])]["obstacle_class"] == items[0].tags["obstacle_class"]
    with pytest.raises(ConfigError, match="holds a scenario set of another spec"):
        write_set(spec_of(merge(SPEC, {"count": 5, "seed": 9})), out)


def test_that_extends_merges_key_by_key_and_a_campaign_file_gives_its_generate_section(tmp_path: Path):
    base = tmp_path / "base.yaml"
    base.write_text(yaml.safe_dump({"name": "c", "scenarios": ["x"], "generate": SPEC}))
    child = tmp_path / "child.yaml"
    child.write_text(yaml.safe_dump({"extends": "base.yaml", "name": "d",
                                     "generate": {"count": 3, "wind": {"speed_m_s": 2.0}}}))
    doc = read_spec(child)
    assert doc["name"] == "d" and doc["generate"]["count"] == 3 and doc["generate"]["seed"] == 7
    assert doc["generate"]["start"] == SPEC["start"] and "extends" not in doc
    spec = load_generator(child, seed=3)
    assert spec.count == 3 and spec.seed == 3 and spec.wind["speed_m_s"].args == (2.0,)
    loop = tmp_path / "loop.yaml"
    loop.write_text("extends: loop.yaml\nname: x\n")
    with pytest.raises(ConfigError, match="extends: more than"):
        read_spec(loop)
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"extends": "base.yaml", "generate": {"start": {"height_m": -1.0}}}))
    with pytest.raises(ConfigError, match=re.escape("bad.yaml: generate.start.height_m")):
        load_generator(bad)
