"""Benchmark the mock's renderer: ms per frame (median, p95) at 320×240 with three spheres, on one core.

    python tools/bench_render.py [--frames N] [--camera NAME ...] [--marker-size-m M | --layout NAME] [--json OUT]

Each camera renders the same landing-like sequence: a descent from 20 m to 0.2 m over the marker with the
attitude swinging up to ±20° and the yaw turning, three spheres around the path (so they are in view for part
of it, as in a cluttered scenario). ``--marker-size-m 4`` renders camera mode's 4 m pad (default 0.5 m, the
renderer's default), which near touchdown fills a fisheye's view; ``--layout board-4m`` renders a pad layout of
configs/pads/ instead (the board: seven markers). One core: OpenBLAS and OpenCV are held to
one thread and the process is pinned to one CPU where the OS allows it. The machine is named in the output.
Wall-clock figures include time the process waited for the CPU, so on a shared machine they overstate; the
thread CPU time beside them does not count waiting (but still pays for caches shared with the other load).
Quote figures from a quiet machine. It says which of the renderer's paths ran: the compiled kernels (numba) or the
numpy/OpenCV reference (``OFLOW_JIT=0``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads

import argparse
import json
import math
import platform
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sitl_mock.camera_model import load_camera
from sitl_mock.geometry import quat_from_euler
from sitl_mock.pad_layout import load_pad_layout
from sitl_mock.render import Renderer, RenderSettings, Scene, ScenePad
from sitl_mock.vehicle import VehicleState
from sitl_mock.world import Sphere

SPHERES = (
    Sphere((3.0, 1.5, -3.0), 0.8),
    Sphere((-2.5, -2.0, -2.0), 0.6),
    Sphere((1.0, -3.5, -5.0), 1.2),
)
TARGET = (0.0, 0.0, 0.0)


def poses(n: int) -> list[VehicleState]:
    """A descent from 20 m to 0.2 m (geometric in height), drifting onto the target, attitude swinging."""
    out = []
    for i in range(n):
        f = i / max(n - 1, 1)
        h = 20.0 * (0.2 / 20.0) ** f
        k = 0.4 * h  # lateral offset shrinks with height: the camera homes in on the marker
        roll = math.radians(20.0 * math.sin(7.0 * f))
        pitch = math.radians(15.0 * math.cos(5.0 * f))
        yaw = math.radians(90.0 * f)
        q = quat_from_euler(roll, pitch, yaw)
        out.append(VehicleState(i / 30.0, (-k, 0.5 * k, -h), (0.0, 0.0, 0.0), q, (0.0, 0.0, 0.0), 0.0, False))
    return out


def machine() -> str:
    """Where the figures come from."""
    return (
        f"{platform.node()} {platform.machine()} {platform.processor() or ''} "
        f"os.cpu_count={os.cpu_count()} {platform.system()} {platform.release()} "
        f"python {platform.python_version()} numpy {np.__version__} opencv {cv2.__version__}"
    ).replace("  ", " ")


def render_path() -> str:
    """Which of the renderer's paths runs (sitl_mock/render.py): the compiled kernels or the numpy/OpenCV one."""
    from sitl_mock import render_kernels

    if render_kernels.ENABLED:
        return "compiled per-pixel kernels (numba; OFLOW_JIT=0 for the numpy/OpenCV reference)"
    return "numpy/OpenCV reference (numba not installed, or OFLOW_JIT=0)"


def bench(camera: str, frames: int, warmup: int = 10, marker_size_m: float = 0.5,
          layout: str | None = None) -> dict[str, float]:
    """Render the first frames to warm up, then time every frame of the sequence."""
    cam = load_camera(camera)
    pads = () if layout is None else (ScenePad(TARGET, load_pad_layout(layout)),)
    renderer = Renderer(cam, Scene(TARGET, SPHERES, pads), RenderSettings(marker_size_m=marker_size_m))
    seq = poses(frames)
    for s in seq[:warmup]:
        renderer.render(s)
    times_ms, cpu_ms = [], []
    for s in seq:
        c0, t0 = time.thread_time(), time.perf_counter()
        renderer.render(s)
        times_ms.append((time.perf_counter() - t0) * 1e3)
        cpu_ms.append((time.thread_time() - c0) * 1e3)
    times_ms.sort()
    return {
        "frames": float(frames),
        "median_ms": statistics.median(times_ms),
        "p95_ms": times_ms[min(len(times_ms) - 1, math.ceil(0.95 * len(times_ms)) - 1)],
        "max_ms": times_ms[-1],
        "cpu_median_ms": statistics.median(cpu_ms),
        "width": float(cam.image_width),
        "height": float(cam.image_height),
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point; prints one line per camera."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--camera", action="append", help="camera names (default: pinhole-320 and fisheye-320)")
    ap.add_argument("--marker-size-m", type=float, default=0.5, help="side of the marker (m; camera mode: 4)")
    ap.add_argument("--layout", help="a pad layout of configs/pads/ instead of the single marker")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    pinned = ""
    if hasattr(os, "sched_setaffinity"):
        cpu = sorted(os.sched_getaffinity(0))[-1]
        os.sched_setaffinity(0, {cpu})
        pinned = f", pinned to CPU {cpu}"
    print(f"machine: {machine()}")
    print(
        f"one core: OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}, "
        f"cv2 threads={cv2.getNumThreads()}{pinned}"
    )
    print(f"renderer: {render_path()}")
    results = {}
    for camera in args.camera or ["pinhole-320", "fisheye-320"]:
        r = bench(camera, args.frames, marker_size_m=args.marker_size_m, layout=args.layout)
        results[camera] = r
        pad = f"pad {args.layout}" if args.layout else f"{args.marker_size_m:g} m marker"
        print(
            f"{camera}: {int(r['width'])}x{int(r['height'])}, 3 spheres, {pad}, "
            f"{int(r['frames'])} frames: "
            f"median {r['median_ms']:.2f} ms, p95 {r['p95_ms']:.2f} ms, max {r['max_ms']:.2f} ms per frame "
            f"(target: median <= 5 ms); thread CPU time median {r['cpu_median_ms']:.2f} ms"
        )
    if args.json:
        args.json.write_text(json.dumps({"machine": machine(), "results": results}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
