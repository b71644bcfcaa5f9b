"""Fly every scenario through the live loop — the mock in a child process with its camera stream, the client
through MAVSDK over loopback UDP — and print the table beside the lockstep simulator's camera-mode result for
the same scenarios (the same law, estimator and vehicle model, on a simulated clock).

    python tools/live_sweep.py [SCENARIO_OR_DIR ...] [--speed X] [--json OUT] [--keep DIR]

``--keep DIR`` keeps each flight's files in DIR/SCENARIO/ (the mock's ground-truth report and tlog, the
client's per-tick flight log) for tools/plot_flight.py; without it they go to a temporary directory.

Live runs start hovering at the scenario's start (the mock's air spawn has no initial velocity); the lockstep
runs start as the file says. Exit 0 when every live landing is within 10 cm, below 0.3 m/s vertical, without
collision and disarmed.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import asyncio
import json
import logging
import sys
import tempfile
from pathlib import Path
from typing import Any

from machine import describe

from offboard.client_config import load_client_config
from offboard.demo import fly_against_mock
from offboard.sim.sweep import run_sweep
from sitl_mock.scenario import scenario_files

REPO = Path(__file__).resolve().parents[1]
FLIGHT_TIMEOUT_S = 300.0  # one live flight, start to stop of the mock


def _fmt(x: Any, spec: str = ".3f") -> str:
    return "-" if x is None else format(x, spec)


async def _live(paths: list[Path], speed: float, keep: Path | None) -> list[dict[str, Any]]:
    cfg = load_client_config()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for path in paths:
            where = (keep if keep is not None else Path(tmp)) / path.stem
            where.mkdir(parents=True, exist_ok=True)
            r = await asyncio.wait_for(fly_against_mock(cfg, path, where / "truth.json",
                                                        where / "mock.tlog" if keep is not None else None,
                                                        speed=speed, log_path=where / "flight.csv"),
                                       FLIGHT_TIMEOUT_S)
            t = r.touchdown or {}
            rows.append({"scenario": path.stem, "ok": r.ok, "outcome": r.landing.outcome.value,
                         "detail": r.landing.detail, "error_m": t.get("touchdown_error_m"),
                         "vz_m_s": t.get("touchdown_vertical_speed_m_s"), "collided": t.get("collided"),
                         "time_s": t.get("time_s")})
            print(f"  {path.stem}: {rows[-1]['outcome']} {_fmt(rows[-1]['error_m'])} m", file=sys.stderr, flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    """CLI entry point."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("paths", nargs="*", type=Path, default=[REPO / "configs" / "scenarios"])
    ap.add_argument("--speed", type=float, default=1.0, help="mock clock speed (default 1)")
    ap.add_argument("--json", type=Path, help="write both result sets as JSON")
    ap.add_argument("--keep", type=Path, help="keep each flight's report, tlog and flight log in KEEP/SCENARIO/")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    paths = scenario_files(args.paths)
    lock = {f.result.scenario: f.result for f in run_sweep(paths, ["product"], "camera", progress=False)}
    live = asyncio.run(_live(paths, args.speed, args.keep))
    print(f"machine: {describe()}")
    print(f"{'scenario':<22} {'live':>9} {'err_m':>7} {'vz_m_s':>7}   {'lockstep':>9} {'err_m':>7} {'vz_m_s':>7}")
    for row in live:
        lk = lock.get(row["scenario"])
        print(f"{row['scenario']:<22} {('landed' if row['ok'] else row['outcome']):>9} {_fmt(row['error_m']):>7} "
              f"{_fmt(row['vz_m_s']):>7}   {(lk.reason.value if lk else '-'):>9} "
              f"{_fmt(lk.touchdown_error_m if lk else None):>7} "
              f"{_fmt(lk.touchdown_vertical_speed_m_s if lk else None):>7}")
    ok = sum(r["ok"] for r in live)
    errs = [r["error_m"] for r in live if r["error_m"] is not None]
    print(f"live: {ok}/{len(live)} within 10 cm and 0.3 m/s, worst error {_fmt(max(errs) if errs else None)} m")
    if args.json is not None:
        args.json.write_text(json.dumps({"live": live, "lockstep": [r.__dict__ for r in lock.values()]},
                                        indent=1, default=str) + "\n", encoding="utf-8")
    return 0 if ok == len(live) else 1


if __name__ == "__main__":
    sys.exit(main())
