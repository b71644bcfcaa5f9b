"""The scenario's ``pads:`` list: pads on the ground with layouts that exist, ids distinct between pads, pads
apart; a bad one refused with one message naming the file and the key. ``target:`` alone stays pad 1."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest

from sitl_mock.config import ConfigError
from sitl_mock.scenario import load_scenario, parse_scenario

REPO = Path(__file__).resolve().parents[2]

TWO_PADS = {
    "name": "two-pads",
    "vehicle": {"position_ned_m": [-6.0, 2.0, -8.0]},
    "pads": [
        {"position_ned_m": [0.0, 0.0, 0.0], "layout": "board-4m"},
        {"position_ned_m": [12.0, -3.0, 0.0], "layout": "board-4m", "marker_ids": [130, 131, 6, 7, 8, 9, 10]},
    ],
    "obstacles": [{"center_ned_m": [-3.0, 1.0, -4.0], "radius_m": 0.8}],
}


def _edit(**changes):
    doc = copy.deepcopy(TWO_PADS)
    for dotted, value in changes.items():
        keys = [int(k) if k.isdigit() else k for k in dotted.split("__")]
        node = doc
        for k in keys[:-1]:
            node = node[k]
        if value is KeyError:
            del node[keys[-1]]
        else:
            node[keys[-1]] = value
    return doc


def test_that_pads_load_in_order_with_their_layouts_and_ids():
    s = parse_scenario(TWO_PADS, "p.yaml")
    assert [p.number for p in s.pads] == [1, 2]
    assert s.target_ned_m == (0.0, 0.0, 0.0)  # pad 1 is the target
    assert s.pads[1].position_ned_m == (12.0, -3.0, 0.0)
    assert s.pads[0].layout is not None and s.pads[0].layout.ids == (45, 16, 1, 2, 3, 4, 5)
    assert s.pads[1].layout is not None and s.pads[1].layout.ids == (130, 131, 6, 7, 8, 9, 10)
    assert s.pads[1].layout_name == "board-4m"
    assert [m.size_m for m in s.pads[1].layout.markers] == [m.size_m for m in s.pads[0].layout.markers]


def test_that_a_target_alone_is_pad_1_without_a_layout_and_every_bundled_scenario_still_loads():
    for path in sorted((REPO / "configs" / "scenarios").rglob("*.yaml")):
        s = load_scenario(path)
        assert len(s.pads) == 1 and s.pads[0].layout is None and s.pads[0].position_ned_m == s.target_ned_m


BAD = [
    ({"pads__1__position_ned_m": [12.0, -3.0, 0.5]}, "pads.1.position_ned_m: a pad must lie on the ground plane"),
    ({"pads__0__layout": "no-such-pad"}, "pads.0.layout: no pad layout 'no-such-pad'"),
    ({"pads__1__marker_ids": KeyError}, "pads.1.marker_ids: marker id 45 is also on pad 1"),
    ({"pads__1__marker_ids": [130, 131, 6]}, "pads.1.marker_ids: layout board-4m has 7 markers, got 3 ids"),
    ({"pads__1__marker_ids": [130, 131, 6, 6, 8, 9, 10]}, "pads.1.marker_ids.3: id 6 is used twice"),
    ({"pads__1__marker_ids": [130, 131, 6, 7, 8, 9, 250]}, "pads.1.marker_ids.6: must be in 0..249"),
    ({"pads__1__marker_ids": [130, 131, 1, 7, 8, 9, 10]}, "pads.1.marker_ids: marker id 1 is also on pad 1"),
    ({"pads__1__position_ned_m": [4.0, 1.0, 0.0]}, "pads.1.position_ned_m: pad 2 overlaps pad 1"),
    ({"pads__1__colour": "red"}, "pads.1.colour: unknown key"),
    ({"pads__1__layout": KeyError}, "pads.1.layout: missing key"),
    ({"pads": []}, "pads: needs at least one pad"),
    ({"target": {"position_ned_m": [0.0, 0.0, 0.0]}}, "pads: give either target or pads, not both"),
    ({"pads": KeyError}, "target: missing key"),
    ({"obstacles": [{"center_ned_m": [12.0, -3.0, -0.5], "radius_m": 0.4}]},
     "pads.1.position_ned_m: pad 2 is under obstacle 0"),
]


@pytest.mark.parametrize(("changes", "message"), BAD, ids=[m for _, m in BAD])
def test_that_a_bad_pad_is_refused_naming_the_file_and_key(changes, message):
    with pytest.raises(ConfigError) as err:
        parse_scenario(_edit(**changes), "p.yaml")
    assert str(err.value).startswith(f"p.yaml: {message}"), str(err.value)
