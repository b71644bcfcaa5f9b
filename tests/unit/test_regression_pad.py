"""The regression campaign's pad (configs/campaigns/regression.yaml: cross-4m) changed nothing else: the spec
with board-4m in its place draws the same scenarios but for the pad's layout (the same pads, starts, spheres,
camera noise), so the campaign is as hard as before; its variants fly the same pad."""

from __future__ import annotations

from pathlib import Path

from offboard.sim.generate import generate, parse_generator
from offboard.sim.scenario_set import load_generator, merge, read_spec

CAMPAIGNS = Path(__file__).resolve().parents[2] / "configs" / "campaigns"


def test_that_the_regression_campaign_flies_the_cross_with_board_4m_s_draws():
    spec = load_generator(CAMPAIGNS / "regression.yaml")
    items = generate(spec)
    assert {g.document["pads"][0]["layout"] for g in items} == {"cross-4m"}
    data = read_spec(CAMPAIGNS / "regression.yaml")["generate"]
    before = generate(parse_generator(merge(data, {"pad": {"layout": "board-4m"}}), "board.yaml", "generate."))
    assert len(before) == len(items) >= 200
    for new, old in zip(items, before, strict=True):
        assert old.document["pads"][0]["layout"] == "board-4m"
        old.document["pads"][0]["layout"] = "cross-4m"
        assert new.document == old.document, new.name
        assert {**old.tags, "pad_layout": "cross-4m"} == new.tags
    for variant in ("regression-wind.yaml", "regression-hover.yaml"):
        assert {g.document["pads"][0]["layout"] for g in generate(load_generator(CAMPAIGNS / variant))} == {"cross-4m"}
