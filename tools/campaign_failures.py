"""Re-fly a campaign's failed flights with a flight log and say what happened in each.

  python tools/campaign_failures.py SPEC.yaml --out CAMPAIGN_DIR [--plots DIR] [--only NAME ...] [--workers N]

Reads CAMPAIGN_DIR's results (the `offboard campaign SPEC --out CAMPAIGN_DIR` run), takes every flight that
failed (offboard/sim/breakdown.py: not landed, collided, or landed outside 10 cm / 0.3 m/s), flies it again
exactly as the campaign did (a flight is a pure function of its spec, so the result is the same; the line
says if it is not) with the client's per-tick flight log and the trajectory recorded, and prints one account
per flight: how it ended, the law's modes over time, when the pad was first and last decoded, the highest and
final height, where it ended relative to the pad, the closest approach to a sphere. With ``--plots`` it writes
DIR/NAME.csv (the flight log) and DIR/NAME.png (tools/plot_flight.py's panels, the path from the lockstep's
truth).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import math
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from offboard.flightlog import read_flight_log
from offboard.sim.breakdown import failure_reason
from offboard.sim.campaign import (
    IMU_RATE_HZ,
    FlightSpec,
    _parse,
    expand,
    load_campaign,
    materialize,
    resolve_laws,
    source_factory,
)
from offboard.sim.lockstep import SimConfig, fly
from offboard.sim.results_store import read_rows
from sitl_mock.scenario import default_vehicle_data


def _runs(times: Any, labels: Any) -> str:
    """``mode a–b s, mode b–c s, …`` from per-tick labels."""
    out: list[str] = []
    start = 0
    for i in range(1, len(labels) + 1):
        if i == len(labels) or labels[i] != labels[start]:
            out.append(f"{labels[start] or 'cut'} {times[start]:.0f}-{times[i - 1]:.0f} s")
            start = i
    return ", ".join(out)


def account(spec: FlightSpec, row: dict[str, Any], plots: Path | None) -> str:
    """Fly one failed flight again with a log; one paragraph on what it did."""
    tmp = None
    if plots is None:
        tmp = tempfile.TemporaryDirectory()
        log_path = Path(tmp.name) / "log.csv"
    else:
        log_path = plots / f"{row['scenario']}.csv"
    scenario = _parse(spec, default_vehicle_data())
    make, rate = source_factory(spec.measurements)
    cfg = SimConfig(measurement_rate_hz=rate, record_every_s=0.1, assumed_hover_thrust=spec.assumed_hover_thrust,
                    imu_rate_hz=IMU_RATE_HZ if spec.estimate_hover else None, estimate_hover=spec.estimate_hover,
                    flight_log=log_path)
    flight = fly(scenario, spec.law, make, cfg)
    r = flight.result
    same = (r.reason.value == row["reason"] and r.touchdown_error_m == row["touchdown_error_m"])
    log = read_flight_log(log_path)
    t, src, modes = log["time_s"], log["target_source"], log["law_mode"]
    seen = np.flatnonzero(src == "detected")
    tgt = scenario.target_ned_m
    traj = flight.trajectory
    heights = [-s.position_ned_m[2] for s in traj]
    end = traj[-1].position_ned_m if traj else scenario.start.position_ned_m
    off = math.hypot(end[0] - tgt[0], end[1] - tgt[1])
    lines = [f"{row['scenario']} [{row.get('t:obstacle_class', '-')}] {failure_reason(row)}: {r.reason.value} "
             f"after {r.time_s:.1f} s ({r.detail or 'no detail'})" + ("" if same else "  (RE-FLIGHT DIFFERS)"),
             f"  start {-scenario.start.position_ned_m[2]:.1f} m up, "
             f"{math.hypot(scenario.start.position_ned_m[0] - tgt[0], scenario.start.position_ned_m[1] - tgt[1]):.1f}"
             f" m out; spheres {len(scenario.obstacles)}; pad hidden at start: {row.get('t:pad_hidden_at_start')}",
             "  pad decoded: " + (f"first at {t[seen[0]]:.1f} s, last at {t[seen[-1]]:.1f} s, in "
                                   f"{100 * len(seen) / len(t):.0f} % of frames" if len(seen) else "never"),
             f"  modes: {_runs(t, modes)}",
             f"  height max {max(heights, default=0):.1f} m, at the end {-end[2]:.2f} m, {off:.2f} m from the pad "
             f"centre; closest approach to a sphere {r.min_clearance_m if r.min_clearance_m is not None else '-'}"]
    if plots is not None:
        from plot_flight import Truth, plot_flight  # tools/ is on the path when run as a script

        if traj:
            p = np.array([[s.position_ned_m[i] - tgt[i] for i in range(3)] for s in traj])
            v = np.array([s.velocity_ned_m_s for s in traj], dtype=float)
            truth = Truth("lockstep truth (relative to the pad)", np.array([s.time_s for s in traj]), p, v)
        else:
            truth = None
        report = {"touchdown_error_m": r.touchdown_error_m, "touchdown_speed_m_s": r.touchdown_speed_m_s,
                  "touchdown_vertical_speed_m_s": r.touchdown_vertical_speed_m_s, "reason": r.reason.value,
                  "detail": r.detail, "landed": r.landed}
        plot_flight(log, plots / f"{row['scenario']}.png", truth, report, 0.0, title=str(row["scenario"]))
    if tmp is not None:
        tmp.cleanup()
    return "\n".join(lines)


def _job(job: tuple[FlightSpec, dict[str, Any], Path | None]) -> str:
    return account(*job)


def main(argv: list[str] | None = None) -> int:
    """CLI entry point: 0 when every failure was re-flown, 2 for a bad spec or no results."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    ap.add_argument("spec", type=Path)
    ap.add_argument("--out", type=Path, required=True, help="the campaign's --out directory")
    ap.add_argument("--plots", type=Path, help="write NAME.csv (flight log) and NAME.png here")
    ap.add_argument("--only", action="append", help="only these scenario names")
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args(argv)
    spec = materialize(load_campaign(args.spec), args.out / "scenarios")
    flights = {f.key: f for f in expand(spec, resolve_laws(spec.laws))}
    results = next((args.out / n for n in ("results.parquet", "results.csv") if (args.out / n).exists()), None)
    if results is None:
        print(f"campaign_failures: no results in {args.out}", file=sys.stderr)
        return 2
    rows = [r for r in read_rows(results) if r["flight_key"] in flights and failure_reason(r) is not None]
    rows.sort(key=lambda r: int(r["index"]))
    if args.only:
        rows = [r for r in rows if r["scenario"] in args.only]
    if args.plots is not None:
        args.plots.mkdir(parents=True, exist_ok=True)
    print(f"{len(rows)} failures in {results}")
    jobs = [(replace(flights[r["flight_key"]], record=True), r, args.plots) for r in rows]
    with ProcessPoolExecutor(max_workers=max(1, args.workers)) as pool:
        for text in pool.map(_job, jobs):
            print(text, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
