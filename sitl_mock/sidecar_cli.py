"""``sitl-camera``: the camera side-car for an autopilot without a camera (PX4 SITL SIH) or for the mock.

    sitl-camera --connect URL --scenario FILE --camera-udp HOST:PORT [--camera FILE] [--report OUT.json]
                [--give-up-s S] [-v]

``--connect``: PX4 SITL instance N: ``udpin://127.0.0.1:1941N`` (its SIH display link, 19410+N); sitl-mock
with a ``--mavlink udpin://127.0.0.1:PORT`` link: ``udpout://127.0.0.1:PORT``. Runs until SIGINT/SIGTERM
(exit 0) or until the autopilot has been silent for ``--give-up-s`` (exit 1; also when no state came within
``--give-up-s`` + 5 s of the start); 2 for a bad argument or scenario.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads (the renderer shares 2 cores with OpenCV)

import argparse
import asyncio
import logging
import signal
import sys
from pathlib import Path

from sitl_mock.camera_stream import parse_host_port
from sitl_mock.config import ConfigError
from sitl_mock.scenario import load_scenario
from sitl_mock.sidecar import DEFAULT_GIVE_UP_S, CameraSidecar

FIRST_STATE_GRACE_S = 5.0  # the first state may take this much longer than --give-up-s (PX4 still booting)


def _host_port(text: str) -> tuple[str, int]:
    try:
        return parse_host_port(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _positive(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not x > 0.0:
        raise argparse.ArgumentTypeError(f"{x} must be > 0")
    return x


def build_parser() -> argparse.ArgumentParser:
    """The argument parser."""
    ap = argparse.ArgumentParser(prog="sitl-camera", description="Render and stream the downward camera of an "
                                 "autopilot's vehicle (PX4 SITL SIH or sitl-mock) from its true state.")
    ap.add_argument("--connect", required=True, metavar="URL",
                    help="udpin://HOST:PORT (PX4 SITL N: udpin://127.0.0.1:1941N) or udpout://HOST:PORT (sitl-mock)")
    ap.add_argument("--scenario", required=True, type=Path, help="scenario YAML: the world (target, spheres)")
    ap.add_argument("--camera-udp", required=True, type=_host_port, metavar="HOST:PORT",
                    help="where the frame datagrams go (docs/camera.md)")
    ap.add_argument("--camera", metavar="FILE", help="camera file (name under configs/camera/ or path); default: "
                    "the scenario's camera section over fisheye-320 with a 4 m pad")
    ap.add_argument("--report", type=Path, help="write landing results (JSON array) here")
    ap.add_argument("--give-up-s", type=_positive, default=DEFAULT_GIVE_UP_S,
                    help=f"exit 1 after this long without a state (default {DEFAULT_GIVE_UP_S:g} s)")
    ap.add_argument("-v", "--verbose", action="store_true", help="log what the side-car does")
    return ap


async def _serve(sidecar: CameraSidecar) -> int:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    await sidecar.start()
    print(f"sitl-camera running; link {sidecar.link_description()}, frames to "
          f"{sidecar.streamer.address[0]}:{sidecar.streamer.address[1]}", flush=True)
    try:
        waiters = [asyncio.create_task(stop.wait()), asyncio.create_task(sidecar.done.wait())]
        await asyncio.wait(waiters, return_when=asyncio.FIRST_COMPLETED)
        for w in waiters:
            w.cancel()
    finally:
        await sidecar.stop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
    s = sidecar.streamer.stats
    print(f"sitl-camera stopped: {s.frames_sent} frames sent, {len(sidecar.results)} flight result(s)"
          + (f"; {sidecar.done_reason}" if sidecar.done_reason else ""), flush=True)
    return 1 if sidecar.done_reason else 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``sitl-camera`` console script."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        if args.report is not None and not args.report.resolve().parent.is_dir():
            raise ValueError(f"--report {args.report}: directory {args.report.resolve().parent} does not exist")
        scenario = load_scenario(args.scenario)
        sidecar = CameraSidecar(scenario, args.connect, args.camera_udp, camera_file=args.camera,
                                report_path=args.report, give_up_s=args.give_up_s,
                                first_state_timeout_s=args.give_up_s + FIRST_STATE_GRACE_S)
    except (ConfigError, ValueError) as exc:
        print(f"sitl-camera: {exc}", file=sys.stderr)
        return 2
    try:
        return asyncio.run(_serve(sidecar))
    except OSError as exc:
        sidecar.streamer.close()
        print(f"sitl-camera: cannot open the link: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
