"""Measure candidate gains of the landing law on the full vehicle model, to choose the product's defaults.

  python tools/tune_law.py [--grid] [SCENARIO_OR_DIR ...]

Flies every scenario (default: configs/scenarios plus a built-in grid of starts spanning 2–18 m height and
up to 15 m out, from rest and moving) with each candidate (k, λ_xy, λ_z) and the ideal measurements with the
default noise, and prints per candidate: landed count, worst and 95th-percentile touchdown error and vertical
speed, collisions and mean flight time. The product preset (configs/law/product.yaml) is the candidate
this table justifies.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import itertools
import multiprocessing
import statistics
import sys
from dataclasses import replace
from pathlib import Path

from offboard.config import LawConfig, load_law
from offboard.sim.ideal import IdealSource
from offboard.sim.lockstep import SimConfig, fly
from sitl_mock.result import LandingResult
from sitl_mock.scenario import Scenario, load_scenario, parse_scenario, scenario_files


def grid_scenarios() -> list[Scenario]:
    """Starts over the x–h plane, at rest and with the paper's v2 = (−1, 0, +1) NED, and a lateral one."""
    out = []
    for x, h, v in itertools.product((-15.0, -8.0, -3.0, 0.0, 4.0, 10.0), (2.0, 6.0, 12.0, 18.0),
                                     ((0.0, 0.0, 0.0), (-1.0, 0.0, 1.0), (1.5, -2.0, -1.0))):
        doc = {"name": f"grid-x{x:g}-h{h:g}-v{v[0]:g}{v[1]:g}{v[2]:g}",
               "vehicle": {"position_ned_m": [x, 0.5 * x, -h], "velocity_ned_m_s": list(v)},
               "target": {"position_ned_m": [0.0, 0.0, 0.0]}, "time_limit_s": 180.0}
        out.append(parse_scenario(doc, "<grid>"))
    return out


def _fly(args: tuple[Scenario, LawConfig]) -> LandingResult:
    s, law = args
    return fly(s, law, lambda sc: IdealSource(sc, sc.noise), SimConfig(record_every_s=None)).result


def _p95(xs: list[float]) -> float:
    return sorted(xs)[max(0, round(0.95 * len(xs)) - 1)] if xs else float("nan")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("paths", nargs="*", type=Path)
    parser.add_argument("--k", type=float, nargs="+", default=[1.0, 2.0, 3.0, 4.0])
    parser.add_argument("--lxy", type=float, nargs="+", default=[1.0, 2.0, 3.0])
    parser.add_argument("--lz", type=float, nargs="+", default=[1.0])
    parser.add_argument("--no-grid", action="store_true", help="only the given scenarios")
    args = parser.parse_args()
    scenarios = [] if args.no_grid else grid_scenarios()
    scenarios += [load_scenario(p) for p in scenario_files(args.paths or [Path("configs/scenarios")])]
    base = load_law("paper")
    print(f"{len(scenarios)} scenarios")
    print(f"{'k':>4} {'lxy':>4} {'lz':>4} {'landed':>8} {'err_max':>8} {'err_p95':>8} {'vz_max':>7} {'vz_p95':>7} "
          f"{'v_max':>6} {'coll':>4} {'t_mean':>6}")
    with multiprocessing.get_context("fork").Pool() as pool:
        for k, lxy, lz in itertools.product(args.k, args.lxy, args.lz):
            law = replace(base, name=f"k{k:g}", gains=replace(base.gains, k_m_s=k, lambda_xy_1_s=lxy,
                                                               lambda_z_1_s=lz))
            rs = pool.map(_fly, [(s, law) for s in scenarios])
            landed = [r for r in rs if r.landed]
            errs = [r.touchdown_error_m or 0.0 for r in landed]
            vzs = [r.touchdown_vertical_speed_m_s or 0.0 for r in landed]
            vs = [r.touchdown_speed_m_s or 0.0 for r in landed]
            print(f"{k:4g} {lxy:4g} {lz:4g} {len(landed):>4}/{len(rs):<3} {max(errs, default=0):8.3f} "
                  f"{_p95(errs):8.3f} {max(vzs, default=0):7.3f} {_p95(vzs):7.3f} {max(vs, default=0):6.3f} "
                  f"{sum(r.collided for r in rs):4d} {statistics.mean(r.time_s for r in rs):6.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
