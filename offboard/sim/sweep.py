"""Batch sweeps: fly many scenarios with one or more laws and collect their results.

Scenario files that cannot be flown are refused one by one (their result says why) and the sweep goes
on. Flights run on an executor (offboard/sim/executors.py): a local process pool by default, or a Ray or
Dask cluster; the scenario documents are read here and travel to the workers. Each flight is deterministic,
so a sweep gives the same results however and wherever it is split.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from offboard.config import LawConfig, load_law
from offboard.sim.campaign import (
    MEASUREMENT_SOURCES,
    FlightSpec,
    Outcome,
    Progress,
    read_documents,
    run_flights,
    source_factory,
)
from offboard.sim.executors import Executor, LocalExecutor
from offboard.sim.lockstep import Flight
from sitl_mock.result import LandingResult

log = logging.getLogger(__name__)

POOL_THRESHOLD = 8  # flights; below this a pool's start-up costs more than it saves

__all__ = ["MEASUREMENT_SOURCES", "POOL_THRESHOLD", "check_laws", "results_json", "results_table", "run_sweep",
           "source_factory", "summary", "sweep_specs"]


def sweep_specs(paths: Sequence[Path], laws: Sequence[LawConfig], measurements: str = "ideal",
                record: bool = False) -> list[FlightSpec]:
    """One flight per (scenario file, law), in that order."""
    specs: list[FlightSpec] = []
    for source, doc, error in read_documents(paths):
        for law in laws:
            seed = None
            if isinstance(doc, dict) and isinstance(doc.get("noise"), dict):
                s = doc["noise"].get("seed")
                seed = s if isinstance(s, int) and not isinstance(s, bool) else None
            specs.append(FlightSpec(f"{source}|{law.name}", len(specs), source, doc, law, measurements, seed,
                                    None, record, (), error))
    return specs


def run_sweep(
    paths: Sequence[Path],
    laws: Sequence[str],
    measurements: str = "ideal",
    record: bool = False,
    workers: int | None = None,
    progress: bool = True,
    executor: Executor | None = None,
    out: Path | None = None,
    batch_size: int | None = None,
) -> list[Flight]:
    """Fly every scenario under ``paths`` with every law; results in (scenario, law) order.

    ``executor``: where to fly (default: a local pool of ``workers`` processes, one per core, or this
    process for fewer than POOL_THRESHOLD flights). ``out``: also write a results row per flight there
    (.csv or a Parquet dataset), as they arrive.
    """
    specs = sweep_specs(paths, [load_law(n) for n in laws], measurements, record)
    if executor is None:
        executor = LocalExecutor(workers if len(specs) >= POOL_THRESHOLD else 1)
    bar = Progress(len(specs), enabled=progress)
    store: Any = None
    on_outcomes = None
    if out is not None:
        from offboard.sim.results_store import ResultsStore, make_row

        store = ResultsStore(out, [], resume=False)

        def on_outcomes(outcomes: list[Outcome]) -> None:
            store.append(make_row(specs[o.index], o, o.scenario_columns, []) for o in outcomes)

    flights: list[Flight | None] = [None] * len(specs)
    try:
        for o in run_flights(specs, executor, on_outcomes=on_outcomes, batch_size=batch_size, progress=bar):
            flights[o.index] = o.flight
    finally:
        if store is not None:
            store.close()
    return [f for f in flights if f is not None]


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
