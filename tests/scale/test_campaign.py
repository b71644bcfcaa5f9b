"""Campaign specs, their expansion into flights, results files (CSV and Parquet), resume, summary, compare."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from offboard.cli import main
from offboard.sim.campaign import expand, load_campaign, parse_campaign, resolve_laws, run_campaign
from offboard.sim.executors import LocalExecutor
from offboard.sim.results_store import (
    ResultsStore,
    bootstrap_difference,
    newcombe_interval,
    read_rows,
    summarize,
    wilson_interval,
)
from sitl_mock.config import ConfigError
from tests.scale.helpers import result_columns, write_campaign, write_sites


def test_that_a_campaign_expands_into_every_combination_with_stable_unique_keys(tmp_path: Path):
    spec = load_campaign(write_campaign(tmp_path, seeds=2, sites=3, hover=(0.5, 0.52), laws=("product", "paper")))
    flights = expand(spec, resolve_laws(spec.laws))
    assert len(flights) == 2 * 2 * 3 * 2
    assert len({f.key for f in flights}) == len(flights)
    assert [f.index for f in flights] == list(range(len(flights)))
    again = expand(spec, resolve_laws(spec.laws))
    assert [f.key for f in again] == [f.key for f in flights]
    f = flights[0]
    assert f.document["vehicle_params"]["hover_thrust"] == 0.5 and f.document["noise"]["seed"] == 0
    assert f.assumed_hover_thrust == 0.5 and f.law.name == "product"
    assert {fl.seed for fl in flights} == {0, 1}
    assert "vehicle_params.hover_thrust=0.52" in flights[-1].condition


@pytest.mark.parametrize(("doc", "message"), [
    ({"scenarios": ["sites"]}, "name: missing key"),
    ({"name": "x", "scenarios": ["nope"]}, "no such file"),
    ({"name": "x", "scenarios": ["sites"], "seeds": 0}, "seeds"),
    ({"name": "x", "scenarios": ["sites"], "grid": {"colour": [1]}}, "grid.colour"),
    ({"name": "x", "scenarios": ["sites"], "grid": {"wind.velocity_ned_m_s": []}}, "non-empty"),
    ({"name": "x", "scenarios": ["sites"], "grid": {"noise.seed": [1, 2]}}, "seeds key"),
    ({"name": "x", "scenarios": ["sites"], "measurements": "radar"}, "measurements"),
    ({"name": "x", "scenarios": ["sites"], "speed": 3}, "speed: unknown key"),
])
def test_that_a_bad_campaign_spec_is_refused_naming_the_key(tmp_path: Path, doc, message):
    write_sites(tmp_path, 1)
    with pytest.raises(ConfigError, match=message):
        parse_campaign(doc, "c.yaml", tmp_path)


def test_that_a_grid_value_the_scenario_refuses_is_a_refused_row_and_the_others_fly(tmp_path: Path):
    write_sites(tmp_path, 2)
    spec = parse_campaign({"name": "x", "scenarios": ["sites"], "grid": {"vehicle_params.mass_kg": [1.5, -1.0]}},
                          "c.yaml", tmp_path)
    flights = expand(spec, resolve_laws(spec.laws))
    out = tmp_path / "r.csv"
    run_campaign(flights, LocalExecutor(1), out, progress=False)
    rows = read_rows(out)
    assert sorted(r["reason"] for r in rows) == ["landed", "landed", "refused", "refused"]
    assert all("mass_kg" in r["detail"] for r in rows if r["reason"] == "refused")


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_that_results_round_trip_and_a_rerun_skips_the_flights_already_written(tmp_path: Path, fmt: str):
    if fmt == "parquet":
        pytest.importorskip("pyarrow")
    spec = load_campaign(write_campaign(tmp_path, seeds=1, sites=2))
    flights = expand(spec, resolve_laws(spec.laws))
    out = tmp_path / f"results.{fmt}"
    assert run_campaign(flights[:2], LocalExecutor(1), out, progress=False) == (0, 2)
    assert run_campaign(flights, LocalExecutor(1), out, progress=False) == (2, len(flights) - 2)
    rows = read_rows(out)
    assert sorted(r["flight_key"] for r in rows) == sorted(f.key for f in flights)
    r = rows[0]
    assert isinstance(r["landed"], bool) and isinstance(r["touchdown_error_m"], float)
    assert r["p:vehicle_params.hover_thrust"] in (0.5, 0.52) and r["seed"] == 0
    assert r["start_height_m"] > 0 and r["wall_s"] > 0 and r["realtime_factor"] > 1 and ":" in r["worker"]
    assert run_campaign(flights, LocalExecutor(1), out, progress=False) == (len(flights), 0)


def test_that_a_csv_line_cut_short_by_a_kill_is_flown_again(tmp_path: Path):
    spec = load_campaign(write_campaign(tmp_path, seeds=1, sites=2, hover=(0.5,)))
    flights = expand(spec, resolve_laws(spec.laws))
    out = tmp_path / "results.csv"
    run_campaign(flights, LocalExecutor(1), out, progress=False)
    whole = result_columns(out)
    text = out.read_text()
    out.write_text(text[: len(text) - 20])  # the last row loses its end, as when killed mid-write
    assert run_campaign(flights, LocalExecutor(1), out, progress=False) == (1, 1)
    assert result_columns(out) == whole and len(read_rows(out)) == 2


def test_that_another_campaigns_results_are_not_resumed(tmp_path: Path):
    spec = load_campaign(write_campaign(tmp_path, seeds=1, sites=1, hover=(0.5,)))
    out = tmp_path / "results.csv"
    run_campaign(expand(spec, resolve_laws(spec.laws)), LocalExecutor(1), out, progress=False)
    other = parse_campaign({"name": "y", "scenarios": ["sites"], "grid": {"wind.gust_amplitude_m_s": [0.5]}},
                           "c.yaml", tmp_path)
    flights = expand(other, resolve_laws(other.laws))
    from offboard.sim.results_store import param_kinds

    with pytest.raises(ValueError, match="another campaign"):
        ResultsStore(out, param_kinds(flights))


def test_that_the_statistics_are_the_textbook_ones():
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    # Newcombe (1998), example (method 10): 56/70 vs 48/80 → difference 0.2 in [0.0524, 0.3339].
    lo, hi = newcombe_interval(48, 80, 56, 70)
    assert lo == pytest.approx(0.0524, abs=1e-3) and hi == pytest.approx(0.3339, abs=1e-3)
    a = [i / 40 for i in range(41)]
    d, (lo, hi) = bootstrap_difference(a, [x + 0.5 for x in a], 50)
    assert d == pytest.approx(0.5) and 0.0 < lo < 0.5 < hi
    d, (lo, hi) = bootstrap_difference(a, a, 50)
    assert d == 0.0 and lo < 0.0 < hi


def test_that_the_campaign_command_writes_results_summary_and_plots_and_compare_reads_them(tmp_path: Path,
                                                                                           capsys):
    spec = write_campaign(tmp_path, seeds=2, sites=2, hover=(0.5,), laws=("product",))
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["campaign", str(spec), "--out", str(a), "--format", "csv", "-q", "--workers", "1"]) == 0
    text = spec.read_text().replace("product", "paper")
    spec_b = tmp_path / "campaign_b.yaml"
    spec_b.write_text(text)
    assert main(["campaign", str(spec_b), "--out", str(b), "--format", "csv", "-q", "--workers", "1"]) == 0
    assert (a / "results.csv").exists() and (a / "success_rate.png").stat().st_size > 5000
    assert (a / "histograms.png").stat().st_size > 5000
    summary = json.loads((a / "summary.json").read_text())
    assert summary[0]["flights"] == 4 and summary[0]["landed"] == 4
    assert summary[0]["error_m"]["p50"] is not None and len(summary[0]["success_ci95"]) == 2
    assert "product" in (a / "summary.txt").read_text()
    capsys.readouterr()
    assert main(["compare", str(a), str(b)]) == 0
    out = capsys.readouterr().out
    assert "success rate" in out and "95% CI" in out and "error p50" in out
    assert main(["compare", str(a), str(tmp_path / "nothing")]) == 2
    rows = summarize(read_rows(a / "results.csv"))
    assert rows[0].law == "product"


class _LosesTheFirstItem(LocalExecutor):
    """Runs items here, but reports the first as lost (its worker died on every attempt)."""

    def run(self, fn, items):
        from offboard.sim.executors import WorkerLost

        for i, item in enumerate(items):
            yield i, (WorkerLost(4, "test: worker died") if i == 0 else fn(item))


def test_that_flights_whose_workers_always_died_are_not_written_and_a_rerun_flies_them(tmp_path: Path, caplog):
    spec = load_campaign(write_campaign(tmp_path, seeds=1, sites=3, hover=(0.5,)))
    flights = expand(spec, resolve_laws(spec.laws))
    out = tmp_path / "results.csv"
    assert run_campaign(flights, _LosesTheFirstItem(1), out, batch_size=1, progress=False) == (0, 2)
    assert "1 flights were not flown" in caplog.text
    assert len(read_rows(out)) == 2
    assert run_campaign(flights, LocalExecutor(1), out, progress=False) == (2, 1)
    assert sorted(r["flight_key"] for r in read_rows(out)) == sorted(f.key for f in flights)
