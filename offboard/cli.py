"""The ``offboard`` command line. A composition root: it wires the client's law to sitl_mock's simulator.

  offboard sweep SCENARIO_OR_DIR... [--law NAME ...] [--measurements ideal|camera] [--json OUT] [--plot OUT.png]

Exit status: 0 when every flight landed without collision, 1 when some did not, 2 for refused scenarios or
bad arguments.
"""

from __future__ import annotations

import os

# numpy's BLAS threads fight OpenCV's on small machines; must be set before numpy loads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import logging
import sys
from pathlib import Path

DEFAULT_LAWS = ("product", "paper")


def _sweep(args: argparse.Namespace) -> int:
    from offboard.config import ConfigError as LawConfigError
    from offboard.sim.sweep import check_laws, results_json, results_table, run_sweep, summary

    laws = args.law or list(DEFAULT_LAWS)
    try:
        check_laws(laws)
    except LawConfigError as exc:
        print(f"offboard sweep: {exc}", file=sys.stderr)
        return 2
    missing = [p for p in args.paths if not p.exists()]
    if missing:
        print(f"offboard sweep: no such file or directory: {missing[0]}", file=sys.stderr)
        return 2
    flights = run_sweep(args.paths, laws, args.measurements, record=args.plot is not None,
                        workers=args.workers, progress=not args.quiet)
    results = [f.result for f in flights]
    if not results:
        print("offboard sweep: no scenario files found", file=sys.stderr)
        return 2
    print(results_table(results))
    print()
    print(summary(results))
    for detail in dict.fromkeys(r.detail for r in results if r.reason.value == "refused"):
        print(f"refused: {detail}", file=sys.stderr)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results_json(results), indent=1) + "\n", encoding="utf-8")
    if args.plot is not None:
        from offboard.sim.plot import plot_flights
        from sitl_mock.scenario import load_scenario
        from sitl_mock.world import Sphere

        obstacles: list[Sphere] = []
        for path in dict.fromkeys(Path(r.source) for r in results if r.reason.value != "refused"):
            obstacles.extend(load_scenario(path).obstacles)
        plot_flights(flights, obstacles, args.plot, title=f"{len(results)} flights, {args.measurements} measurements")
    if any(r.reason.value == "refused" for r in results):
        return 2
    return 0 if all(r.landed and not r.collided for r in results) else 1


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for tests and docs)."""
    parser = argparse.ArgumentParser(prog="offboard", description="Optical-flow landing client")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)
    sw = sub.add_parser("sweep", help="fly scenarios in the lockstep simulator and report the landings")
    sw.add_argument("paths", nargs="+", type=Path, metavar="SCENARIO_OR_DIR")
    sw.add_argument("--law", action="append", metavar="NAME",
                    help="law preset (configs/law/NAME.yaml) or file; repeat to compare (default: product, paper)")
    sw.add_argument("--measurements", choices=("ideal", "camera"), default="ideal")
    sw.add_argument("--json", type=Path, metavar="OUT", help="write the results as a JSON list")
    sw.add_argument("--plot", type=Path, metavar="OUT.png", help="draw the trajectories")
    sw.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    sw.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(func=_sweep)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``offboard`` console script."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    code: int = args.func(args)
    return code


if __name__ == "__main__":
    sys.exit(main())
