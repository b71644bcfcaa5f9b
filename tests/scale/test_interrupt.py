"""A campaign interrupted with Ctrl-C and started again finishes without flying again what was done."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from offboard.sim.campaign import expand, load_campaign, resolve_laws, run_campaign
from offboard.sim.executors import LocalExecutor
from offboard.sim.results_store import read_rows
from tests.scale.helpers import result_columns, write_campaign

REPO = Path(__file__).resolve().parents[2]
WAIT_S = 60.0
SEEDS = 100


def _campaign_cmd(spec: Path, out: Path, workers: int) -> list[str]:
    return [sys.executable, "-m", "offboard.cli", "campaign", str(spec), "--out", str(out), "--format", "csv",
            "--workers", str(workers), "--batch", "1", "--no-plots"]


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("workers", [1, 2])
def test_that_an_interrupted_campaign_resumes_where_it_stopped(tmp_path: Path, workers: int):
    # 600 flights: a compiled flight takes ~3 ms, so 36 ended in 0.1 s, before the SIGINT could land (failed CI);
    # 600 last ~1.6 s on one worker, ~0.8 s on two, the interrupt arriving ~10 ms after the third row.
    spec = write_campaign(tmp_path, seeds=SEEDS, sites=3, hover=(0.5, 0.52))
    out = tmp_path / "run"
    results = out / "results.csv"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    # SIGINT back to its default in the child: a test run started in the background of a non-interactive shell
    # inherits it ignored, and Python then installs no KeyboardInterrupt handler (the Ctrl-C would do nothing).
    proc = subprocess.Popen(_campaign_cmd(spec, out, workers), cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint)
    try:
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline and proc.poll() is None:
            if results.exists() and len(results.read_text().splitlines()) >= 4:  # header + 3 flights
                break
            time.sleep(0.01)
        assert proc.poll() is None, "the campaign ended before it could be interrupted"
        proc.send_signal(signal.SIGINT)  # what Ctrl-C does to the driver
        _, err = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    done_before = len(read_rows(results))
    total = 2 * 3 * SEEDS
    assert 3 <= done_before < total

    again = subprocess.run(_campaign_cmd(spec, out, workers), cwd=REPO, env=env, capture_output=True, text=True,
                           timeout=WAIT_S * 2)
    assert again.returncode == 0, again.stderr
    m = re.search(r"(\d+) already in .*, flying (\d+)", again.stderr)
    assert m is not None, again.stderr
    assert int(m.group(1)) == done_before and int(m.group(2)) == total - done_before

    rows = read_rows(results)
    assert len(rows) == total and len({r["flight_key"] for r in rows}) == total  # nothing flown twice
    reference = tmp_path / "reference.csv"
    c = load_campaign(spec)
    run_campaign(expand(c, resolve_laws(c.laws)), LocalExecutor(1), reference, progress=False)
    assert result_columns(results) == result_columns(reference)
