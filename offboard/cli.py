"""The ``offboard`` command line. A composition root: it wires the client to an autopilot, and the client's law
to sitl_mock's simulator.

  offboard land [--connect URL] [--camera URL] [--config FILE] [--pad N] [--json OUT]
  offboard mission FILE [--connect URL] [--camera URL] [--config FILE] [--json OUT]
  offboard demo [--scenario FILE] [--out DIR] [--speed X]
  offboard sweep SCENARIO_OR_DIR... [--law NAME ...] [--measurements ideal|camera] [--json OUT] [--plot OUT.png]
                 [--executor local|ray|dask] [--address ADDR] [--out RESULTS.parquet|.csv]
  offboard campaign SPEC.yaml --out DIR [--executor local|ray|dask] [--address ADDR] [--fresh]
  offboard generate SPEC.yaml --out DIR [--count N] [--seed S]
  offboard compare RESULTS_A RESULTS_B

Exit status of land, mission, demo: 0 when every landing succeeded, 1 when one did not (the message says
how it ended and where the vehicle was left), 2 for bad arguments, a bad configuration, scenario or
mission file, or an autopilot or camera that cannot be reached.
Exit status of sweep: 0 when every flight landed without collision, 1 when some did not, 2 for refused
scenarios or bad arguments. Of campaign: 0 when every flight is in the results (however it ended), 1 when some
could not be flown (workers kept dying; a rerun retries them), 2 for a bad spec, 130 when interrupted.
Of generate: 0 when the set is written, 2 for a bad spec or spheres that cannot be placed.
"""

from __future__ import annotations

import os

# numpy's BLAS threads fight OpenCV's on small machines; must be set before numpy loads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import logging
import sys
from collections.abc import Awaitable, Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

DEFAULT_LAWS = ("product", "paper")
DEMO_SCENARIO = Path(__file__).resolve().parent.parent / "configs" / "scenarios" / "fig1" / "fig1-v1-x-5-h7.yaml"

T = TypeVar("T")

if TYPE_CHECKING:
    from offboard.camera_io import FrameSource
    from offboard.client_config import ClientConfig
    from offboard.landing import LandingReport
    from offboard.link import Link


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
    from offboard.sim.campaign import expand, load_campaign, materialize, resolve_laws, run_campaign
    from offboard.sim.executors import close_executor
    from offboard.sim.results_store import plot_summary, read_rows, summarize, summary_table
    from sitl_mock.config import ConfigError

    try:
        spec = materialize(load_campaign(args.spec), args.out / "scenarios", replace_set=args.fresh)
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
    from offboard.sim.breakdown import write_breakdown

    print(write_breakdown(rows, out_dir, plots=not args.no_plots))
    missing = len(specs) - skipped - flown
    if missing:
        print(f"offboard campaign: {missing} flights not flown (their workers kept dying); run the same command "
              "again to retry them", file=sys.stderr)
        return 1
    return 0


def _generate(args: argparse.Namespace) -> int:
    from offboard.sim.scenario_set import load_generator, write_set
    from sitl_mock.config import ConfigError

    try:
        spec = load_generator(args.spec, args.count, args.seed)
        items = write_set(spec, args.out)
    except ConfigError as exc:
        print(f"offboard generate: {exc}", file=sys.stderr)
        return 2
    classes: dict[str, int] = {}
    for g in items:
        classes[str(g.tags["obstacle_class"])] = classes.get(str(g.tags["obstacle_class"]), 0) + 1
    print(f"{len(items)} scenarios of {spec.name} (seed {spec.seed}) in {args.out}: "
          + ", ".join(f"{k} {v}" for k, v in sorted(classes.items())))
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
def _client_config(args: argparse.Namespace) -> ClientConfig:
    from offboard.client_config import load_client_config

    cfg = load_client_config(args.config)
    if getattr(args, "connect", None):
        cfg = replace(cfg, connect_url=args.connect)
    if getattr(args, "camera", None):
        cfg = replace(cfg, camera_url=args.camera)
    return cfg


def _print_report(rep: LandingReport, as_json: Path | None) -> None:
    verdict = "LANDED" if rep.ok else f"NOT LANDED ({rep.outcome.value})"
    print(f"{verdict}: {rep.detail}; pad {rep.pad}, {rep.duration_s:.1f} s, {rep.frames} frames, "
          f"{rep.setpoints_sent} setpoints at {rep.setpoint_rate_hz:.1f} Hz (largest gap "
          f"{rep.max_setpoint_gap_s * 1e3:.0f} ms), hover thrust {rep.hover_thrust_final:.3f}, mode {rep.final_mode}"
          + (f", failsafe {rep.failsafe}" if rep.failsafe else ""))
    if as_json is not None:
        as_json.parent.mkdir(parents=True, exist_ok=True)
        as_json.write_text(json.dumps(rep.as_dict(), indent=1) + "\n", encoding="utf-8")


def _status_printer(quiet: bool) -> Callable[[str], None] | None:
    if quiet:
        return None
    tty = sys.stdout.isatty()

    def show(line: str) -> None:
        if tty:
            print("\r" + line, end="", flush=True)
        else:
            print(line, flush=True)

    return show


async def _on_link(prog: str, cfg: ClientConfig, frames: FrameSource, body: Callable[[Link], Awaitable[T]]
                   ) -> T | None:
    """Open the camera, connect to the autopilot, wait for its attitude and arming state, run ``body``; close
    both whatever happens. None (after printing why) when the camera, the link or the autopilot fail."""
    from offboard.camera_io import CameraSourceError
    from offboard.link import Link, LinkError

    try:
        await frames.start()
    except CameraSourceError as exc:
        print(f"{prog}: camera {cfg.camera_url}: {exc}", file=sys.stderr)
        return None
    try:
        link = await Link.connect(cfg.connect_url, cfg.timeouts.connect_s)
    except LinkError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        frames.close()
        return None
    try:
        await link.wait_for(lambda t: t.attitude is not None and t.armed is not None, cfg.timeouts.connect_s,
                            "attitude and arming state")
        return await body(link)
    except LinkError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return None
    finally:
        await link.close()
        frames.close()


def _land(args: argparse.Namespace) -> int:
    import asyncio

    from offboard.camera_io import CameraSourceError, open_frame_source
    from offboard.config import ConfigError
    from offboard.landing import visual_landing

    try:
        cfg = _client_config(args)
        frames = open_frame_source(cfg.camera_url)
    except (ConfigError, CameraSourceError) as exc:
        print(f"offboard land: {exc}", file=sys.stderr)
        return 2

    async def body(link: Link) -> LandingReport:
        return await visual_landing(link, frames, cfg, args.pad, status=_status_printer(args.quiet),
                                    log_path=args.log)

    rep = asyncio.run(_on_link("offboard land", cfg, frames, body))
    if rep is None:
        return 2
    print()
    _print_report(rep, args.json)
    return 0 if rep.ok else 1


def _mission(args: argparse.Namespace) -> int:
    import asyncio

    from offboard.camera_io import CameraSourceError, open_frame_source
    from offboard.config import ConfigError
    from offboard.mission import MissionError, MissionReport, load_mission, run_mission

    try:
        cfg = _client_config(args)
        mission = load_mission(args.file)
        for step in mission.steps:
            if step.kind == "land":
                cfg.pad(int(step.args["pad"]))
        frames = open_frame_source(cfg.camera_url)
    except (ConfigError, CameraSourceError, MissionError) as exc:
        print(f"offboard mission: {exc}", file=sys.stderr)
        return 2

    if args.log_dir is not None:
        args.log_dir.mkdir(parents=True, exist_ok=True)

    async def body(link: Link) -> MissionReport:
        return await run_mission(link, frames, cfg, mission, status=_status_printer(args.quiet),
                                 log_dir=args.log_dir)

    rep = asyncio.run(_on_link("offboard mission", cfg, frames, body))
    if rep is None:
        return 2
    print()
    for landing in rep.landings:
        _print_report(landing, None)
    print(f"mission {rep.mission}: {len(rep.completed)} of {len(mission.steps)} steps done"
          + (f"; stopped: {rep.error}" if rep.error else ""))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"mission": rep.mission, "completed": rep.completed, "error": rep.error,
                                         "landings": [r.as_dict() for r in rep.landings]}, indent=1) + "\n",
                             encoding="utf-8")
    return 0 if rep.ok else 1


def _demo(args: argparse.Namespace) -> int:
    import asyncio

    from offboard.config import ConfigError
    from offboard.demo import fly_against_mock
    from offboard.link import LinkError
    from offboard.mockproc import MockProcessError

    try:
        cfg = _client_config(args)
    except ConfigError as exc:
        print(f"offboard demo: {exc}", file=sys.stderr)
        return 2
    if not args.scenario.exists():
        print(f"offboard demo: no such scenario file: {args.scenario}", file=sys.stderr)
        return 2
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    report_path, tlog_path, log_path = out / "report.json", out / "flight.tlog", out / "log.csv"
    report_path.unlink(missing_ok=True)
    print(f"offboard demo: the bundled mock (air spawn, {args.scenario}) and the client over loopback UDP",
          flush=True)
    try:
        result = asyncio.run(fly_against_mock(cfg, args.scenario, report_path, tlog_path, speed=args.speed,
                                              status=_status_printer(args.quiet), log_path=log_path))
    except (MockProcessError, LinkError) as exc:
        print(f"offboard demo: {exc}", file=sys.stderr)
        return 2
    print()
    _print_report(result.landing, out / "landing.json")
    t = result.touchdown
    if t is None:
        print("mock ground truth: no touchdown reported")
    else:
        print(f"mock ground truth: {t['reason']}, touchdown {t['touchdown_error_m']:.3f} m from the pad, "
              f"{t['touchdown_vertical_speed_m_s']:.3f} m/s vertical, {t['touchdown_speed_m_s']:.3f} m/s total, "
              f"collided {t['collided']}")
    written = [report_path, tlog_path, out / "landing.json", log_path]
    if _plot(log_path, report_path, tlog_path, out / "flight.png"):
        written.append(out / "flight.png")
    print("wrote " + ", ".join(str(p) for p in written))
    return 0 if result.ok else 1


def _plot(log: Path, report: Path, tlog: Path, png: Path) -> bool:
    """tools/plot_flight.py on the demo's files, when the checkout has it (it reads the tlog with pymavlink,
    which the client itself never imports). A plot that fails is reported, not fatal."""
    import subprocess

    tool = Path(__file__).resolve().parent.parent / "tools" / "plot_flight.py"
    if not tool.exists() or not log.exists():
        return False
    try:
        subprocess.run([sys.executable, str(tool), str(log), "--report", str(report), "--tlog", str(tlog),
                        "--out", str(png)], check=True, capture_output=True, timeout=120)
    except (subprocess.SubprocessError, OSError) as exc:
        print(f"offboard demo: no plot: {exc}", file=sys.stderr)
        return False
    return True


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
    ca.add_argument("--fresh", action="store_true",
                    help="discard earlier results (and an earlier generated set) instead of resuming")
    ca.add_argument("--no-plots", action="store_true")
    _add_executor_args(ca)
    ca.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    ca.set_defaults(func=_campaign)
    ge = sub.add_parser("generate", help="write a random scenario set from a generator spec (docs/campaigns.md)")
    ge.add_argument("spec", type=Path, metavar="SPEC.yaml", help="a generator spec, or a campaign with generate:")
    ge.add_argument("--out", type=Path, required=True, metavar="DIR", help="scenario files and index.json")
    ge.add_argument("--count", type=int, default=None, help="scenarios (default: the spec's count)")
    ge.add_argument("--seed", type=int, default=None, help="seed (default: the spec's seed)")
    ge.set_defaults(func=_generate)
    co = sub.add_parser("compare", help="compare two campaigns' results with 95 % confidence intervals")
    co.add_argument("a", type=Path, metavar="RESULTS_A")
    co.add_argument("b", type=Path, metavar="RESULTS_B")
    co.set_defaults(func=_compare)

    ld = sub.add_parser("land", help="land now on a pad, on the autopilot at --connect, with the camera at --camera")
    ld.add_argument("--connect", metavar="URL", help="autopilot (default: configs/client.yaml connect_url)")
    ld.add_argument("--camera", metavar="URL", help="frames: udp://HOST:PORT or cv:INDEX|PATH|URL (default: config)")
    ld.add_argument("--config", type=Path, metavar="FILE", help="client configuration (default configs/client.yaml)")
    ld.add_argument("--pad", type=int, default=1, help="pad number in the configuration (default 1)")
    ld.add_argument("--json", type=Path, metavar="OUT", help="write the landing report as JSON")
    ld.add_argument("--log", type=Path, metavar="OUT.csv", help="write the per-tick flight log (docs/client.md)")
    ld.add_argument("-q", "--quiet", action="store_true", help="no status line")
    ld.set_defaults(func=_land)

    ms = sub.add_parser("mission", help="run a scripted mission (arm, takeoff, go to, visual landings, ...)")
    ms.add_argument("file", type=Path, metavar="FILE", help="mission YAML (see offboard/mission.py)")
    ms.add_argument("--connect", metavar="URL", help="autopilot (default: configs/client.yaml connect_url)")
    ms.add_argument("--camera", metavar="URL", help="frames: udp://HOST:PORT or cv:INDEX|PATH|URL (default: config)")
    ms.add_argument("--config", type=Path, metavar="FILE", help="client configuration (default configs/client.yaml)")
    ms.add_argument("--json", type=Path, metavar="OUT", help="write the mission report as JSON")
    ms.add_argument("--log-dir", type=Path, metavar="DIR", help="write each visual landing's flight log here")
    ms.add_argument("-q", "--quiet", action="store_true", help="no status line")
    ms.set_defaults(func=_mission)

    dm = sub.add_parser("demo", help="fly a visual landing against the bundled mock over loopback MAVLink")
    dm.add_argument("--scenario", type=Path, default=DEMO_SCENARIO, help=f"scenario file (default {DEMO_SCENARIO})")
    dm.add_argument("--out", type=Path, default=Path("out/demo"), help="where the report, tlog and log go")
    dm.add_argument("--speed", type=float, default=1.0, help="mock clock speed factor (default 1)")
    dm.add_argument("--config", type=Path, metavar="FILE", help="client configuration (default configs/client.yaml)")
    dm.add_argument("-q", "--quiet", action="store_true", help="no status line")
    dm.set_defaults(func=_demo)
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
