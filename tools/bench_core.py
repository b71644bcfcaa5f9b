"""Benchmark of the core: lockstep real-time factor of one landing, a campaign of random landings, and the
per-frame cost of camera mode split into render and estimate.

  python tools/bench_core.py [--sweep-size 1000] [--repeat 15] [--workers N] [--executor local|ray|dask]
                             [--camera] [--skip-sweep]

Prints the machine, then:
- the real-time factor (simulated seconds per wall second) of a landing that lasts about 22 s, ideal
  measurements, the paper's law, in this process: best and median of --repeat runs, and the best and median
  per second of this process's CPU time. On a shared machine the best is the figure to compare (other loads
  only ever slow a run down), and the CPU-time figures the steadier ones; pin it to one core with
  ``taskset -c 1`` and run the other checkout's tools/bench_core.py the same way, alternately, to get a ratio
  (64530ea's prints the wall-clock median only);
- the wall time of --sweep-size random landings (starts 1–20 m high, up to 15 m out, speeds up to 2 m/s,
  the product's law) through the campaign machinery (offboard/sim/campaign.py) on the chosen executor —
  every core of this machine by default — and flights per second;
- with --camera: one camera-mode landing (fig1-v1-x-5-h7), its real-time factor (wall clock and per CPU second,
  with the cores the process may use and the load average) and the median and p90 milliseconds per frame of the
  renderer and of the estimator, and the rest of the loop per frame (the flight's set-up included: it is the
  first in its process). Issue 10's target, ≥ 10x on one core: ``taskset -c 0 python tools/bench_core.py
  --camera --skip-sweep --repeat 1``.
Targets (issue 11): ≥ 1000× for the single landing; 10⁴ landings (``--sweep-size 10000``) < 60 s on 2 cores.
It says whether the kernels (the vehicle's physics, the ideal measurement, the setpoint conversion's
arithmetic) ran compiled (numba, the ``fast`` extra) or as plain Python (``OFLOW_JIT=0``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import random
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import describe

from offboard.config import load_law
from offboard.sim.campaign import FlightSpec, run_flights
from offboard.sim.executors import close_executor, make_executor
from offboard.sim.lockstep import SimConfig, fly
from offboard.sim.sweep import source_factory
from sitl_mock.scenario import load_scenario, parse_scenario

LONG_START = {"name": "bench-20s", "vehicle": {"position_ned_m": [-35.0, 0.0, -20.0]},
              "target": {"position_ned_m": [0.0, 0.0, 0.0]}}
CAMERA_SCENARIO = Path(__file__).resolve().parents[1] / "configs" / "scenarios" / "fig1" / "fig1-v1-x-5-h7.yaml"


def kernels() -> str:
    """Whether the simulator's kernels run compiled (sitl_mock/jit.py) or as plain Python."""
    from sitl_mock import jit

    if not jit.ENABLED:
        return "plain Python (numba not installed, or OFLOW_JIT=0)"
    import numba

    return f"compiled with numba {numba.__version__} (OFLOW_JIT=0 for plain Python)"


def bench_single(repeat: int) -> tuple[float, float, float, float, float]:
    """(best and median wall-clock real-time factor, best and median per CPU second, simulated seconds) of
    the long landing with the paper's law."""
    s = parse_scenario(LONG_START, "<bench>")
    law = load_law("paper")
    make, rate = source_factory("ideal")
    factors, cpu_factors, sim_s = [], [], 0.0
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        r = fly(s, law, make, SimConfig(measurement_rate_hz=rate, record_every_s=None)).result
        factors.append(r.time_s / (time.perf_counter() - t0))
        cpu_factors.append(r.time_s / (time.process_time() - c0))
        sim_s = r.time_s
    return max(factors), statistics.median(factors), max(cpu_factors), statistics.median(cpu_factors), sim_s


def random_flights(n: int) -> list[FlightSpec]:
    """n random landings with the product law, as a campaign's flights (documents, no files)."""
    rng = random.Random(42)
    law = load_law("product")
    specs = []
    for i in range(n):
        h = rng.uniform(1.0, 20.0)
        doc = {"name": f"r{i:05d}",
               "vehicle": {"position_ned_m": [rng.uniform(-15, 15), rng.uniform(-15, 15), -h],
                           "velocity_ned_m_s": [rng.uniform(-2, 2) for _ in range(3)]},
               "target": {"position_ned_m": [0.0, 0.0, 0.0]}}
        specs.append(FlightSpec(f"r{i:05d}", i, f"<bench r{i:05d}>", doc, law, "ideal"))
    return specs


def bench_sweep(n: int, executor_kind: str, address: str | None, workers: int | None
                ) -> tuple[float, int, float, str, float, float]:
    """(wall seconds, landed count, simulated seconds, executor, worker CPU seconds, this process's CPU
    seconds) of n random landings."""
    specs = random_flights(n)
    ex = make_executor(executor_kind, address, workers)
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        outcomes = list(run_flights(specs, ex))
        wall, driver_cpu = time.perf_counter() - t0, time.process_time() - c0
        desc = ex.describe()
    finally:
        close_executor(ex)
    return (wall, sum(o.flight.result.landed for o in outcomes), sum(o.flight.result.time_s for o in outcomes), desc,
            sum(o.cpu_s for o in outcomes), driver_cpu)


class _Timed:
    """Times one method of a wrapped object (the renderer's render, the estimator's process)."""

    def __init__(self, inner: Any, method: str) -> None:
        self._inner, self._method = inner, method
        self.samples_ms: list[float] = []  # wall clock
        self.cpu_ms: list[float] = []  # this process's CPU time (what other loads on the machine do not inflate)
        self._call = getattr(inner, method)

    def __getattr__(self, name: str) -> Any:
        if name == self._method:
            return self._timed
        return getattr(self._inner, name)

    def _timed(self, *args: Any) -> Any:
        t0, c0 = time.perf_counter(), time.process_time()
        out = self._call(*args)
        self.cpu_ms.append((time.process_time() - c0) * 1e3)
        self.samples_ms.append((time.perf_counter() - t0) * 1e3)
        return out


def bench_camera() -> dict[str, float]:
    """One camera-mode landing: real-time factor and the per-frame cost split into render and estimate."""
    from offboard.sim.camera_source import CAMERA_RATE_HZ, make_camera_source

    scenario = load_scenario(CAMERA_SCENARIO)
    timers: dict[str, _Timed] = {}

    def make(s: Any) -> Any:
        src = make_camera_source(s)
        timers["render"] = _Timed(src.renderer, "render")
        timers["estimate"] = _Timed(src.estimator, "process")
        src.renderer = timers["render"]  # type: ignore[assignment]
        src.estimator = timers["estimate"]  # type: ignore[assignment]
        return src

    t0, c0 = time.perf_counter(), time.process_time()
    r = fly(scenario, load_law("product"), make, SimConfig(measurement_rate_hz=CAMERA_RATE_HZ,
                                                           record_every_s=None)).result
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    render, est = timers["render"].samples_ms, timers["estimate"].samples_ms
    frames = len(render)

    def p90(x: list[float]) -> float:
        return sorted(x)[int(0.9 * (len(x) - 1))]

    render_cpu, est_cpu = timers["render"].cpu_ms, timers["estimate"].cpu_ms
    return {"sim_s": r.time_s, "wall_s": wall, "cpu_s": cpu, "factor": r.time_s / wall, "frames": frames,
            "render_p50": statistics.median(render), "render_p90": p90(render),
            "estimate_p50": statistics.median(est), "estimate_p90": p90(est),
            "rest_ms": (wall * 1e3 - sum(render) - sum(est)) / frames,
            "render_cpu": sum(render_cpu) / frames, "estimate_cpu": sum(est_cpu) / frames,
            "rest_cpu": (cpu * 1e3 - sum(render_cpu) - sum(est_cpu)) / frames, "landed": float(r.landed)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sweep-size", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--executor", choices=("local", "ray", "dask"), default="local")
    parser.add_argument("--address", default=None)
    parser.add_argument("--camera", action="store_true", help="also time a camera-mode landing per frame")
    parser.add_argument("--skip-sweep", action="store_true")
    args = parser.parse_args()
    print(f"machine: {describe()}")
    print(f"kernels: {kernels()}")
    best, median, best_cpu, median_cpu, sim_s = bench_single(args.repeat)
    print(f"single landing: {sim_s:.1f} s simulated, real-time factor best {best:.0f}x, median {median:.0f}x "
          f"of {args.repeat}, per CPU second best {best_cpu:.0f}x, median {median_cpu:.0f}x (one process; "
          f"target >= 1000x)", flush=True)
    if args.camera:
        c = bench_camera()
        # The cores it may run on and the load average over its run: camera mode's figures swing with both.
        print(f"camera landing: {c['sim_s']:.1f} s simulated in {c['wall_s']:.1f} s ({c['factor']:.1f}x; "
              f"{c['cpu_s']:.1f} CPU s, {c['sim_s'] / c['cpu_s']:.1f}x per CPU second; "
              f"{len(os.sched_getaffinity(0))} core(s), load {os.getloadavg()[0]:.1f}), "
              f"{c['frames']:.0f} frames: render {c['render_p50']:.2f} ms (p90 {c['render_p90']:.2f}), "
              f"estimate {c['estimate_p50']:.2f} ms (p90 {c['estimate_p90']:.2f}), rest of the loop "
              f"{c['rest_ms']:.2f} ms per frame; CPU time per frame: render {c['render_cpu']:.2f} ms, estimate "
              f"{c['estimate_cpu']:.2f} ms, the rest {c['rest_cpu']:.2f} ms", flush=True)
    if not args.skip_sweep:
        wall, landed, total, desc, cpu, driver = bench_sweep(args.sweep_size, args.executor, args.address,
                                                             args.workers)
        print(f"campaign: {args.sweep_size} landings in {wall:.1f} s wall on {desc} "
              f"({args.sweep_size / wall:.0f} flights/s), {landed} landed, {total:.0f} s simulated; the flights "
              f"took {cpu:.1f} CPU s in the workers ({1e3 * cpu / args.sweep_size:.1f} ms each, "
              f"{total / cpu:.0f}x real time per core), the driver {driver:.1f} CPU s "
              f"(target: 10000 in < 60 s on 2 cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
