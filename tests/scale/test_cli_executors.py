"""`offboard sweep` on the executors: the same table and rows, a missing engine or a bad address a usage error."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from offboard.cli import main
from offboard.sim.executors import ExecutorError, make_executor
from offboard.sim.results_store import read_rows
from tests.scale.helpers import write_sites


def test_that_a_missing_engine_is_named_with_its_install_command(monkeypatch, tmp_path: Path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray → ImportError
    monkeypatch.setitem(sys.modules, "distributed", None)
    for kind in ("ray", "dask"):
        with pytest.raises(ExecutorError, match=r"oflow-landing\[cluster\]"):
            make_executor(kind)
    sites = write_sites(tmp_path, 1)
    assert main(["sweep", str(sites), "-q", "--executor", "ray"]) == 2
    assert "pip install" in capsys.readouterr().err
    assert main(["sweep", str(sites), "-q", "--address", "127.0.0.1:1"]) == 2


def test_that_the_sweep_writes_its_rows_and_gives_the_same_results_in_a_pool(tmp_path: Path):
    sites = write_sites(tmp_path, 5)
    serial, pooled = tmp_path / "s.json", tmp_path / "p.json"
    rows = tmp_path / "rows.csv"
    assert main(["sweep", str(sites), "--json", str(serial), "-q", "--workers", "1", "--out", str(rows)]) == 0
    assert main(["sweep", str(sites), "--json", str(pooled), "-q", "--workers", "2", "--batch", "1"]) == 0
    assert json.loads(serial.read_text()) == json.loads(pooled.read_text())
    got = read_rows(rows)
    assert len(got) == 10 and {r["law"] for r in got} == {"product", "paper"}


@pytest.mark.slow
def test_that_the_sweep_on_dask_gives_the_local_results(tmp_path: Path, dask_cluster):
    sites = write_sites(tmp_path, 3)
    local, dask = tmp_path / "l.json", tmp_path / "d.json"
    assert main(["sweep", str(sites), "--json", str(local), "-q", "--workers", "1"]) == 0
    assert main(["sweep", str(sites), "--json", str(dask), "-q", "--executor", "dask", "--address",
                 dask_cluster.scheduler_address]) == 0  # type: ignore[attr-defined]
    assert json.loads(local.read_text()) == json.loads(dask.read_text())
