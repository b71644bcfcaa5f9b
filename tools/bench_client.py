"""Benchmark: the live client's latency and setpoint stream, flying visual landings against the bundled mock.

    python tools/bench_client.py [--scenario FILE] [--flights N]

Per flight and overall: frame complete on the host → its setpoint sent to the autopilot (median and p99, ms;
the estimator, the law and the setpoint conversion in between), the setpoint rate achieved and the largest
gap between two sends. Targets (issue 9, on this project's 2-core VM): ≤ 5 ms median, ≤ 15 ms p99. The mock
renders in the same machine, so a loaded machine shows in the p99: run it on a quiet one, and say which.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import asyncio
import logging
import math
import statistics
import sys
import tempfile
from pathlib import Path

from machine import describe

from offboard.client_config import load_client_config
from offboard.demo import fly_against_mock

REPO = Path(__file__).resolve().parents[1]


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, math.ceil(q * len(s)) - 1))] if s else math.nan


async def _run(scenario: Path, flights: int) -> int:
    cfg = load_client_config()
    all_lat: list[float] = []
    gaps: list[float] = []
    rates: list[float] = []
    failures = 0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(flights):
            result = await fly_against_mock(cfg, scenario, Path(tmp) / f"r{i}.json", None)
            rep = result.landing
            t = result.touchdown
            print(f"flight {i + 1}: {rep.outcome.value}, {rep.frames} frames, latency median "
                  f"{rep.latency_ms_median:.2f} ms, p99 {rep.latency_ms_p99:.2f} ms, setpoints "
                  f"{rep.setpoint_rate_hz:.1f} Hz, largest gap {rep.max_setpoint_gap_s * 1e3:.0f} ms"
                  + (f", touchdown {t['touchdown_error_m']:.3f} m" if t else ""), flush=True)
            failures += not result.ok
            all_lat.extend(rep.latencies_ms)
            gaps.append(rep.max_setpoint_gap_s)
            rates.append(rep.setpoint_rate_hz)
    print(f"machine: {describe()}")
    print(f"frame → setpoint sent: median {statistics.median(all_lat):.2f} ms, p99 {_pct(all_lat, 0.99):.2f} ms "
          f"over {len(all_lat)} frames (targets 5 / 15 ms)")
    print(f"setpoint stream: {min(rates):.1f}–{max(rates):.1f} Hz, largest gap {max(gaps) * 1e3:.0f} ms")
    return 1 if failures else 0


def main(argv: list[str] | None = None) -> int:
    """CLI entry point."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", type=Path, default=REPO / "configs/scenarios/fig1/fig1-v1-x-5-h7.yaml")
    ap.add_argument("--flights", type=int, default=3)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    return asyncio.run(_run(args.scenario, args.flights))


if __name__ == "__main__":
    sys.exit(main())
