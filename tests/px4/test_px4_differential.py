"""Differential test, mock vs real PX4 SITL SIH: the same scripted flight (tests/px4/differential.py) against
both, the traces compared item by item — the mode sequence, the COMMAND_ACK results, the timings of takeoff,
offboard loss and landing and the land descent speeds within 20 %, the rates of the key telemetry messages
within 20 %. Skipped without ``PX4_SITL_BUILD`` (the px4_sitl fixture). Run with ``-s`` for the full
side-by-side table (``tools/px4_differential.py`` prints the same). The differences that remain are listed in
docs/mock.md's "What it does not model"."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.px4 import differential as diff
from tests.px4.sitl import Px4Sitl

pytestmark = [pytest.mark.px4, pytest.mark.integration, pytest.mark.slow]


@pytest.mark.px4_params(**diff.PARAMS)
def test_that_the_mock_flies_the_scripted_run_as_px4_does(px4_sitl: Px4Sitl, tmp_path: Path) -> None:
    px4 = diff.fly(diff.Endpoint.px4(px4_sitl.instance), "px4")
    with diff.run_mock() as port:
        mock = diff.fly(diff.Endpoint.mock(port), "mock")
    rows = diff.compare(px4, mock)
    print("\n" + diff.table(rows))
    traces = tmp_path / "traces.json"  # both traces, to look into a failure (pytest keeps the last 3 runs')
    traces.write_text(json.dumps({"px4": diff.trace_json(px4), "mock": diff.trace_json(mock)}))
    print(f"traces: {traces}")
    names = {r.name for r in rows}
    for key in diff.KEY_MESSAGES:  # present on both sides, not just within tolerance of zero
        assert px4.counts[key] > 0 and mock.counts[key] > 0, key
    assert {"ACK arm", "ACK offboard stale", "ACK disarm in the air", "ACK offboard"} <= names
    bad = [f"{r.name}: PX4 {r.px4!r}, mock {r.mock!r}" for r in rows if not r.ok]
    assert not bad, "\n".join(bad)
