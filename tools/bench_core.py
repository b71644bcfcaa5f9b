"""Benchmark of the core: lockstep real-time factor of one landing, and a 1,000-scenario sweep.

  python tools/bench_core.py [--sweep-size 1000] [--repeat 5]

Prints the machine, the real-time factor (simulated seconds per wall second, median of --repeat runs, one
process) of a landing that lasts about 20 s, and the wall time of a sweep of --sweep-size random scenarios
(starts 1–20 m high, up to 15 m out, speeds up to 2 m/s) over every core. Targets (issue 2): ≥ 200× and
< 60 s on a 2-core machine.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import describe

from offboard.config import load_law
from offboard.sim.lockstep import SimConfig, fly
from offboard.sim.sweep import run_sweep, source_factory
from sitl_mock.scenario import parse_scenario

LONG_START = {"name": "bench-20s", "vehicle": {"position_ned_m": [-35.0, 0.0, -20.0]},
              "target": {"position_ned_m": [0.0, 0.0, 0.0]}}


def bench_single(repeat: int) -> tuple[float, float]:
    """(median real-time factor, simulated seconds) of the long landing with the paper's law."""
    s = parse_scenario(LONG_START, "<bench>")
    law = load_law("paper")
    make, rate = source_factory("ideal")
    factors, sim_s = [], 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = fly(s, law, make, SimConfig(measurement_rate_hz=rate, record_every_s=None)).result
        factors.append(r.time_s / (time.perf_counter() - t0))
        sim_s = r.time_s
    return statistics.median(factors), sim_s


def bench_sweep(n: int) -> tuple[float, int, float]:
    """(wall seconds, landed count, simulated seconds) of a sweep of n random scenarios with the product law."""
    rng = random.Random(42)
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(n):
            h = rng.uniform(1.0, 20.0)
            doc = {"name": f"r{i:04d}",
                   "vehicle": {"position_ned_m": [rng.uniform(-15, 15), rng.uniform(-15, 15), -h],
                               "velocity_ned_m_s": [rng.uniform(-2, 2) for _ in range(3)]},
                   "target": {"position_ned_m": [0.0, 0.0, 0.0]}}
            (Path(tmp) / f"r{i:04d}.yaml").write_text(yaml.safe_dump(doc))
        t0 = time.perf_counter()
        flights = run_sweep([Path(tmp)], ["product"], progress=False)
        wall = time.perf_counter() - t0
    return wall, sum(f.result.landed for f in flights), sum(f.result.time_s for f in flights)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sweep-size", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    print(f"machine: {describe()}")
    factor, sim_s = bench_single(args.repeat)
    print(f"single landing: {sim_s:.1f} s simulated, real-time factor {factor:.0f}x (median of {args.repeat}, "
          f"one core; target >= 200x)")
    wall, landed, total = bench_sweep(args.sweep_size)
    print(f"sweep: {args.sweep_size} scenarios in {wall:.1f} s wall on {os.cpu_count()} cores, {landed} landed, "
          f"{total:.0f} s simulated (target < 60 s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
