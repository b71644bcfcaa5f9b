"""Batch sweeps: fly many scenarios with one or more laws and collect their results.

Scenario files that cannot be flown are refused one by one (their result says why) and the sweep goes
on. Large sweeps use every core through a process pool; each flight is deterministic, so a sweep gives the
same results however it is split.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TextIO

from offboard.config import ConfigError as ClientConfigError
from offboard.config import LawConfig, load_law
from offboard.sim.ideal import IdealSource
from offboard.sim.lockstep import Flight, MeasurementSource, SimConfig, fly
from sitl_mock.config import ConfigError
from sitl_mock.result import LandingResult, refused
from sitl_mock.scenario import Scenario, load_scenario, scenario_files

log = logging.getLogger(__name__)

POOL_THRESHOLD = 8  # flights; below this a pool's start-up costs more than it saves
MEASUREMENT_SOURCES = ("ideal", "camera")


def source_factory(kind: str) -> tuple[Callable[[Scenario], MeasurementSource], float]:
    """The measurement source factory for a kind, and the rate (Hz) it measures at."""
    if kind == "ideal":
        return (lambda s: IdealSource(s, s.noise)), SimConfig.measurement_rate_hz
    if kind == "camera":
        from offboard.sim.camera_source import CAMERA_RATE_HZ, make_camera_source

        return make_camera_source, CAMERA_RATE_HZ
    raise ValueError(f"unknown measurement source {kind!r} (choose from {', '.join(MEASUREMENT_SOURCES)})")


@dataclass(frozen=True)
class Job:
    """One flight of a sweep: a scenario file, a law preset and a measurement source."""

    path: Path
    law: str
    measurements: str
    record: bool


def run_job(job: Job) -> Flight:
    """Fly one job; a scenario or preset that cannot be used becomes a refused result, never an exception."""
    try:
        law = load_law(job.law)
        scenario = load_scenario(job.path)
        make_source, rate_hz = source_factory(job.measurements)
        cfg = SimConfig(measurement_rate_hz=rate_hz, record_every_s=0.1 if job.record else None)
        flight = fly(scenario, law, make_source, cfg)
    except (ConfigError, ClientConfigError, ValueError) as exc:
        # ValueError: a combination the loaders cannot see alone (e.g. a vehicle whose hover thrust does not
        # fit the law's thrust limits); refused like a bad file, never a crash of the whole sweep.
        return Flight(replace(refused(job.path.stem, str(job.path), str(exc)), law=job.law,
                              measurements=job.measurements))
    return flight


class Progress:
    """A one-line progress bar on a terminal; a line every 10 % otherwise."""

    def __init__(self, total: int, stream: TextIO = sys.stderr, enabled: bool = True) -> None:
        self.total, self.stream, self.enabled = total, stream, enabled and total > 1
        self.start = time.monotonic()
        self.done = 0
        self._tty = stream.isatty()
        self._next_report = 0.1

    def tick(self) -> None:
        """One more flight done."""
        self.done += 1
        if not self.enabled:
            return
        frac = self.done / self.total
        elapsed = time.monotonic() - self.start
        if self._tty:
            bar = "#" * int(30 * frac)
            self.stream.write(f"\r[{bar:<30}] {self.done}/{self.total} {elapsed:5.1f} s")
            if self.done == self.total:
                self.stream.write("\n")
            self.stream.flush()
        elif frac >= self._next_report or self.done == self.total:
            self.stream.write(f"{self.done}/{self.total} flights, {elapsed:.1f} s\n")
            self._next_report += 0.1


def run_sweep(
    paths: Sequence[Path],
    laws: Sequence[str],
    measurements: str = "ideal",
    record: bool = False,
    workers: int | None = None,
    progress: bool = True,
) -> list[Flight]:
    """Fly every scenario under ``paths`` with every law; results in (scenario, law) order."""
    files = scenario_files(list(paths))
    jobs = [Job(p, law, measurements, record) for p in files for law in laws]
    bar = Progress(len(jobs), enabled=progress)
    n_workers = workers if workers is not None else (os.cpu_count() or 1)
    flights: list[Flight] = []
    if n_workers > 1 and len(jobs) >= POOL_THRESHOLD:
        ctx = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else "spawn")
        with ctx.Pool(processes=min(n_workers, len(jobs))) as pool:
            for f in pool.imap(run_job, jobs, chunksize=max(1, len(jobs) // (8 * n_workers))):
                flights.append(f)
                bar.tick()
    else:
        for job in jobs:
            flights.append(run_job(job))
            bar.tick()
    return flights


def results_table(results: Iterable[LandingResult]) -> str:
    """A compact fixed-width table, one row per flight."""
    head = f"{'scenario':<28} {'law':<8} {'end':<10} {'err_m':>6} {'v_m_s':>6} {'vz_m_s':>6} {'t_s':>6} {'clear_m':>7}"
    rows = [head, "-" * len(head)]

    def num(x: float | None, fmt: str = "6.3f") -> str:
        return format(x, fmt) if x is not None else "-".rjust(int(fmt.split(".")[0]))

    for r in results:
        rows.append(
            f"{r.scenario[:28]:<28} {r.law[:8]:<8} {r.reason.value:<10} {num(r.touchdown_error_m)} "
            f"{num(r.touchdown_speed_m_s)} {num(r.touchdown_vertical_speed_m_s)} {r.time_s:6.1f} "
            f"{num(r.min_clearance_m, '7.2f')}"
        )
    return "\n".join(rows)


def summary(results: Sequence[LandingResult]) -> str:
    """Per law: landed count, worst touchdown error and vertical speed, collisions, refusals."""
    lines = []
    for law in dict.fromkeys(r.law for r in results):
        rs = [r for r in results if r.law == law]
        landed = [r for r in rs if r.landed]
        worst_err = max((r.touchdown_error_m or 0.0 for r in landed), default=float("nan"))
        worst_vz = max((r.touchdown_vertical_speed_m_s or 0.0 for r in landed), default=float("nan"))
        lines.append(
            f"{law}: landed {len(landed)}/{len(rs)}, worst error {worst_err:.3f} m, worst vertical speed "
            f"{worst_vz:.3f} m/s, collisions {sum(r.collided for r in rs)}, refused "
            f"{sum(r.reason.value == 'refused' for r in rs)}"
        )
    return "\n".join(lines)


def results_json(results: Iterable[LandingResult]) -> list[dict[str, Any]]:
    """The JSON list of results."""
    return [r.to_json() for r in results]


def check_laws(laws: Sequence[str]) -> list[LawConfig]:
    """Load every law preset once up front so a bad preset fails the sweep before it starts."""
    return [load_law(name) for name in laws]
