"""``sitl-mock``: run the mock autopilot until SIGINT/SIGTERM.

    sitl-mock [--scenario FILE] [--spawn ground|air] [--speed X] [--mavlink URL ...]
              [--report OUT.json] [--tlog FILE] [--config FILE] [--param NAME=VALUE ...] [-v]
              [--camera-udp HOST:PORT [--camera FILE]]

Like PX4 SITL it sends to 127.0.0.1:14540 (offboard API: ``udpin://0.0.0.0:14540`` in MAVSDK) and
127.0.0.1:14550 (a ground station) unless ``--mavlink`` URLs replace them; ``udpin://127.0.0.1:0`` binds a
port of the OS's choice and answers whoever talks to it (the bound port is printed). Exit status: 0 after a
clean shutdown, 2 for a bad argument, configuration or scenario.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before anything can load numpy (camera plug-ins)

import argparse
import asyncio
import logging
import signal
import sys
from pathlib import Path

from sitl_mock.config import ConfigError
from sitl_mock.mock_config import load_mock_config
from sitl_mock.px4_params import ParamError, ParamStore
from sitl_mock.runtime import MockRuntime
from sitl_mock.scenario import Scenario, load_scenario, parse_scenario

# The built-in scenario: the start of a landing from 10 m over the target, no obstacles.
DEFAULT_SCENARIO = {
    "name": "mock-default-10m",
    "vehicle": {"position_ned_m": [0.0, 0.0, -10.0]},
    "target": {"position_ned_m": [0.0, 0.0, 0.0]},
}


def default_scenario() -> Scenario:
    """The scenario flown without ``--scenario``."""
    return parse_scenario(DEFAULT_SCENARIO, "(built-in scenario)")


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME=VALUE")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: {value!r} is not a number") from None


def _speed(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.01 <= x <= 100.0:
        raise argparse.ArgumentTypeError(f"speed {x} outside [0.01, 100]")
    return x


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for the docs and tests)."""
    ap = argparse.ArgumentParser(prog="sitl-mock", description="A PX4-SITL-like mock autopilot over MAVLink.")
    ap.add_argument("--scenario", type=Path, help="scenario YAML (default: a built-in 10 m landing start)")
    ap.add_argument("--spawn", choices=("ground", "air"), default="ground",
                    help="ground: disarmed on the ground below the start; air: armed, hovering in Hold at it")
    ap.add_argument("--speed", type=_speed, default=1.0, help="clock speed factor (default 1)")
    ap.add_argument("--mavlink", action="append", metavar="URL",
                    help="udpout://HOST:PORT or udpin://HOST:PORT (repeatable; replaces the defaults)")
    ap.add_argument("--report", type=Path, help="write landing results (JSON array) here")
    ap.add_argument("--tlog", type=Path, help="record all MAVLink traffic to this .tlog")
    ap.add_argument("--config", type=Path, help="mock settings (default configs/mock.yaml)")
    ap.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
                    help="override a PX4 parameter at boot (repeatable)")
    ap.add_argument("-v", "--verbose", action="store_true", help="log status texts and flight results")
    ap.add_argument("--camera-udp", type=_host_port, metavar="HOST:PORT",
                    help="stream rendered camera frames (docs/camera.md datagrams) to this UDP address")
    ap.add_argument("--camera", metavar="FILE",
                    help="camera file (name under configs/camera/ or path) for --camera-udp; default: the "
                         "scenario's camera section, else fisheye-320 with a 4 m pad, as the client's defaults")
    return ap


def _host_port(text: str) -> tuple[str, int]:
    from sitl_mock.camera_stream import parse_host_port

    try:
        return parse_host_port(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


async def _serve(runtime: MockRuntime) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    await runtime.start()
    print("sitl-mock running; links: " + ", ".join(runtime.link_descriptions()), flush=True)
    try:
        await stop.wait()
    finally:
        await runtime.stop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
    print(f"sitl-mock stopped after {runtime.time_us / 1e6:.1f} s of mock time, "
          f"{len(runtime.results)} flight result(s)", flush=True)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``sitl-mock`` console script."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        scenario = load_scenario(args.scenario) if args.scenario else default_scenario()
        config = load_mock_config(args.config)
        for opt, path in (("--report", args.report), ("--tlog", args.tlog)):
            if path is not None and not path.resolve().parent.is_dir():
                raise ValueError(f"{opt} {path}: directory {path.resolve().parent} does not exist")
        overrides = dict(args.param)
        ParamStore({**config.px4_params, **overrides})  # refuse bad --param before opening sockets
        runtime = MockRuntime(scenario, config, spawn=args.spawn, speed=args.speed, links=args.mavlink,
                              report_path=args.report, tlog_path=args.tlog, param_overrides=overrides)
        streamer = None
        if args.camera_udp is not None:
            from sitl_mock.camera_stream import streamer_for_scenario  # loads numpy/OpenCV only when asked

            streamer = streamer_for_scenario(scenario, args.camera_udp, args.camera)
            runtime.add_tick_observer(streamer)
    except (ConfigError, ParamError, ValueError) as exc:
        print(f"sitl-mock: {exc}", file=sys.stderr)
        return 2
    try:
        asyncio.run(_serve(runtime))
    except OSError as exc:
        print(f"sitl-mock: cannot open a link: {exc}", file=sys.stderr)
        return 2
    finally:
        if streamer is not None:
            streamer.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
