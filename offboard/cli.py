"""The ``offboard`` command line. A composition root: it wires the client's law to sitl_mock's simulator.

  offboard sweep SCENARIO_OR_DIR... [--law NAME ...] [--measurements ideal|camera] [--json OUT] [--plot OUT.png]
                 [--executor local|ray|dask] [--address ADDR] [--out RESULTS.parquet|.csv]
  offboard campaign SPEC.yaml --out DIR [--executor local|ray|dask] [--address ADDR] [--fresh]
  offboard compare RESULTS_A RESULTS_B

Exit status of sweep: 0 when every flight landed without collision, 1 when some did not, 2 for refused
scenarios or bad arguments. Of campaign: 0 when every flight is in the results (however it ended), 1 when some
could not be flown (workers kept dying; a rerun retries them), 2 for a bad spec, 130 when interrupted.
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
from typing import Any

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
    if args.executor == "local" and args.address:
        print("offboard sweep: --address is for the ray and dask executors", file=sys.stderr)
        return 2
    executor = _executor(args, "sweep") if args.executor != "local" else None
    if args.executor != "local" and executor is None:
        return 2
    try:
        flights = run_sweep(args.paths, laws, args.measurements, record=args.plot is not None,
                            workers=args.workers, progress=not args.quiet, executor=executor, out=args.out,
                            batch_size=args.batch)
    except KeyboardInterrupt:
        print("offboard sweep: interrupted", file=sys.stderr)
        return 130
    finally:
        if executor is not None:
            from offboard.sim.executors import close_executor

            close_executor(executor)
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


def _executor(args: argparse.Namespace, command: str) -> Any:
    """The executor the arguments ask for, or None (after a message) when it cannot be had."""
    from offboard.sim.executors import ExecutorError, make_executor

    try:
        return make_executor(args.executor, args.address, args.workers)
    except ExecutorError as exc:
        print(f"offboard {command}: {exc}", file=sys.stderr)
        return None


def _campaign(args: argparse.Namespace) -> int:
    from offboard.config import ConfigError as LawConfigError
    from offboard.sim.campaign import expand, load_campaign, resolve_laws, run_campaign
    from offboard.sim.executors import close_executor
    from offboard.sim.results_store import plot_summary, read_rows, summarize, summary_table
    from sitl_mock.config import ConfigError

    try:
        spec = load_campaign(args.spec)
        laws = resolve_laws(spec.laws)
    except (ConfigError, LawConfigError) as exc:
        print(f"offboard campaign: {exc}", file=sys.stderr)
        return 2
    specs = expand(spec, laws)
    if not specs:
        print("offboard campaign: no scenario files found", file=sys.stderr)
        return 2
    out_dir: Path = args.out
    results = out_dir / ("results.csv" if args.format == "csv" else "results.parquet")
    executor = _executor(args, "campaign")
    if executor is None:
        return 2

    def started(skipped: int, todo: int) -> None:
        if not args.quiet:
            print(f"campaign {spec.name}: {len(specs)} flights on {executor.describe()}; "
                  f"{skipped} already in {results}, flying {todo}", file=sys.stderr)

    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        skipped, flown = run_campaign(specs, executor, results, resume=not args.fresh, batch_size=args.batch,
                                      progress=not args.quiet, on_start=started)
    except KeyboardInterrupt:
        print(f"offboard campaign: interrupted; the flights done are in {results}, run the same command "
              "again to fly the rest", file=sys.stderr)
        return 130
    except (ValueError, RuntimeError) as exc:
        print(f"offboard campaign: {exc}", file=sys.stderr)
        return 2
    finally:
        close_executor(executor)
    keys = {s.key for s in specs}
    rows = [r for r in read_rows(results) if r["flight_key"] in keys]  # this spec's flights only
    sums = summarize(rows)
    table = summary_table(sums)
    print(table)
    (out_dir / "summary.txt").write_text(table + "\n", encoding="utf-8")
    (out_dir / "summary.json").write_text(json.dumps([s.to_json() for s in sums], indent=1) + "\n",
                                          encoding="utf-8")
    if not args.no_plots:
        plot_summary(rows, out_dir, title=spec.name)
    missing = len(specs) - skipped - flown
    if missing:
        print(f"offboard campaign: {missing} flights not flown (their workers kept dying); run the same command "
              "again to retry them", file=sys.stderr)
        return 1
    return 0


def _compare(args: argparse.Namespace) -> int:
    from offboard.sim.results_store import compare_campaigns, comparison_table, read_rows

    loaded = []
    for p in (args.a, args.b):
        path = _results_path(p)
        if path is None:
            print(f"offboard compare: no results at {p}", file=sys.stderr)
            return 2
        try:
            loaded.append(read_rows(path))
        except (OSError, ValueError, RuntimeError) as exc:
            print(f"offboard compare: {p}: {exc}", file=sys.stderr)
            return 2
    if not loaded[0] or not loaded[1]:
        print("offboard compare: a campaign without flights", file=sys.stderr)
        return 2
    print(comparison_table(str(args.a), str(args.b), compare_campaigns(loaded[0], loaded[1])))
    return 0


def _results_path(p: Path) -> Path | None:
    """A results file or dataset, or a campaign directory holding one."""
    if p.suffix == ".csv" and p.is_file():
        return p
    if p.is_dir() and any(p.glob("part-*.parquet")):
        return p
    for name in ("results.parquet", "results.csv"):
        if (p / name).exists():
            return p / name
    return None


def _add_executor_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--executor", choices=("local", "ray", "dask"), default="local",
                   help="where the flights run (default: a local process pool)")
    p.add_argument("--address", metavar="ADDR", default=None,
                   help="the cluster: Ray head host:port, Dask scheduler tcp://host:port (default: start one here)")
    p.add_argument("--workers", type=int, default=None, help="local processes (default: one per core)")
    p.add_argument("--batch", type=int, default=None, metavar="N",
                   help="flights per work item (default: 1 with the camera, up to 32 with ideal measurements)")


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
    sw.add_argument("--out", type=Path, metavar="RESULTS", help="also write one row per flight (.csv or Parquet)")
    _add_executor_args(sw)
    sw.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(func=_sweep)
    ca = sub.add_parser("campaign", help="fly a Monte-Carlo campaign (grid × sites × seeds), resumable")
    ca.add_argument("spec", type=Path, metavar="SPEC.yaml")
    ca.add_argument("--out", type=Path, required=True, metavar="DIR",
                    help="results (DIR/results.parquet or .csv), summary.txt/json and plots")
    ca.add_argument("--format", choices=("parquet", "csv"), default="parquet")
    ca.add_argument("--fresh", action="store_true", help="discard earlier results instead of resuming")
    ca.add_argument("--no-plots", action="store_true")
    _add_executor_args(ca)
    ca.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    ca.set_defaults(func=_campaign)
    co = sub.add_parser("compare", help="compare two campaigns' results with 95 % confidence intervals")
    co.add_argument("a", type=Path, metavar="RESULTS_A")
    co.add_argument("b", type=Path, metavar="RESULTS_B")
    co.set_defaults(func=_compare)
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
