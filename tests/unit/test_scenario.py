"""Bad scenarios and configs are refused with one message naming the file and the key."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from offboard.config import ConfigError as LawConfigError
from offboard.config import load_law, parse_law
from sitl_mock.config import ConfigError
from sitl_mock.scenario import load_scenario, parse_scenario, scenario_files

REPO = Path(__file__).resolve().parents[2]

GOOD = {
    "name": "s",
    "vehicle": {"position_ned_m": [-6.0, 2.0, -8.0]},
    "target": {"position_ned_m": [0.0, 0.0, 0.0]},
    "obstacles": [{"center_ned_m": [-3.0, 1.0, -4.0], "radius_m": 0.8}],
}


def variant(**changes):
    doc = {k: (dict(v) if isinstance(v, dict) else v) for k, v in GOOD.items()}
    for dotted, value in changes.items():
        keys = dotted.split("__")
        node = doc
        for k in keys[:-1]:
            node = node[k]
        if value is KeyError:
            del node[keys[-1]]
        else:
            node[keys[-1]] = value
    return doc


def test_that_a_good_scenario_loads():
    s = parse_scenario(variant(), "good.yaml")
    assert s.obstacles[0].radius_m == 0.8 and s.start.velocity_ned_m_s == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("doc", "key"),
    [
        (variant(name=KeyError), "name"),
        (variant(vehicle__bogus=1), "vehicle.bogus"),
        (variant(vehicle__position_ned_m=[1.0, 2.0]), "vehicle.position_ned_m"),
        (variant(vehicle__position_ned_m="up"), "vehicle.position_ned_m"),
        (variant(vehicle__yaw_deg="0"), "vehicle.yaw_deg"),
        (variant(obstacles=[{"center_ned_m": [0, 0, -5], "radius_m": "big"}]), "obstacles.0.radius_m"),
        (variant(time_limit_s=float("nan")), "time_limit_s"),
        (variant(vehicle_params={"mass_kgg": 2.0}), "vehicle_params.mass_kgg"),
        (variant(vehicle_params={"mass_kg": -1.0}), "vehicle_params"),
        (variant(wind={"speed": 3}), "wind.speed"),
        (variant(noise={"bearing_deg": -1.0}), "noise.bearing_deg"),
        (variant(vehicle__position_ned_m=[0.0, 0.0, 1.0]), "vehicle.position_ned_m"),
        (variant(vehicle__position_ned_m=[-3.0, 1.0, -4.0]), "vehicle.position_ned_m"),
        (variant(obstacles=[{"center_ned_m": [5.0, 5.0, -0.5], "radius_m": 1.0}]), "obstacles.0.center_ned_m"),
        (variant(target__position_ned_m=[0.0, 0.0, -1.0]), "target.position_ned_m"),
        ([1, 2], "(top level)"),
    ],
)
def test_that_a_bad_scenario_is_refused_naming_file_and_key(doc, key):
    with pytest.raises(ConfigError) as err:
        parse_scenario(doc, "bad.yaml")
    msg = str(err.value)
    assert msg.startswith("bad.yaml: ") and key in msg
    assert "\n" not in msg


def test_that_unreadable_and_malformed_files_are_refused_naming_the_file(tmp_path):
    with pytest.raises(ConfigError, match=r"missing\.yaml: cannot read"):
        load_scenario(tmp_path / "missing.yaml")
    bad = tmp_path / "broken.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match=r"broken\.yaml: not valid YAML"):
        load_scenario(bad)


def test_that_every_bundled_scenario_and_law_preset_loads():
    files = scenario_files([REPO / "configs" / "scenarios"])
    assert files, "configs/scenarios is empty"
    for f in files:
        load_scenario(f)
    for name in ("paper", "product"):
        assert load_law(name).name == name


PRESET = yaml.safe_load((REPO / "configs" / "law" / "product.yaml").read_text())


def test_that_the_bundled_preset_parses():
    assert parse_law(PRESET, "p.yaml").gains.k_m_s == PRESET["gains"]["k_m_s"]


def test_that_a_partial_noise_section_keeps_the_other_defaults():
    s = parse_scenario(variant(noise={"bearing_deg": 2.0}), "n.yaml")
    assert s.noise.bearing_deg == 2.0
    assert s.noise.w_relative == yaml.safe_load((REPO / "configs/measurements/ideal.yaml").read_text())["w_relative"]


@pytest.mark.parametrize(
    ("doc", "key"),
    [
        ({**PRESET, "name": KeyError}, "name"),
        ({**PRESET, "gains": {**PRESET["gains"], "kk": 1.0}}, "gains.kk"),
        ({**PRESET, "gains": {**PRESET["gains"], "k_m_s": "fast"}}, "gains.k_m_s"),
        ({**PRESET, "gains": {**PRESET["gains"], "k_m_s": -1.0}}, "k_m_s"),
        ({**PRESET, "gains": {k: v for k, v in PRESET["gains"].items() if k != "k_r_m_s2"}}, "gains.k_r_m_s2"),
        ({**PRESET, "gains": {**PRESET["gains"], "lost_target": "panic"}}, "gains.lost_target"),
        ({**PRESET, "limits": {**PRESET["limits"], "max_tilt": 30}}, "limits.max_tilt"),
        ({**PRESET, "limits": {**PRESET["limits"], "min_thrust": 0.0}}, "limits"),
        ({**PRESET, "limits": {**PRESET["limits"], "max_thrust": 0.05}}, "limits"),
        ({**PRESET, "limits": {**PRESET["limits"], "max_tilt_deg": 95.0}}, "limits.max_tilt_deg"),
    ],
)
def test_that_a_bad_law_preset_is_refused_naming_file_and_key(doc, key):
    doc = {k: v for k, v in doc.items() if v is not KeyError}
    with pytest.raises(LawConfigError) as err:
        parse_law(doc, "law.yaml")
    assert str(err.value).startswith("law.yaml: ") and key in str(err.value)
