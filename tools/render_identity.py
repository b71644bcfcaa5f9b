"""Check that a change to the mock's renderer leaves every frame the same, bit for bit: render a fixed set of
frames with this checkout and save them, then compare two such files (np.array_equal per sequence).

    python tools/render_identity.py --save OUT.npz [--states STATES.npz]
    python tools/render_identity.py --compare A.npz B.npz

Run ``--save`` with each checkout's own interpreter (e.g. main's and a branch's), then ``--compare``; the checkout
whose renderer draws is this file's, or the one in ``RENDER_IDENTITY_ROOT`` (to run this file against a checkout
that lacks it: ``cd OTHER && RENDER_IDENTITY_ROOT=. .venv/bin/python PATH/tools/render_identity.py --save ...``).
The frames: tools/bench_render.py's sequence (a descent from 20 m to 0.2 m, the attitude swinging) for both
default cameras, with and without its three spheres, with the 0.5 m marker, the 4 m one and the board-4m layout;
and, with ``--states``, the camera-mode landings' states recorded by ``--record-states OUT.npz`` (the fig. 1
landings, configs/scenarios/fig1/, flown by this checkout: every state its renderer was asked for), rendered
again by each checkout's renderer of the same scenario. A renderer is a pure function of the state, so the same
states must give the same frames; the landings' frames also depend on nothing but the renderer.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads

import argparse
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

sys.path.insert(0, str(Path(os.environ.get("RENDER_IDENTITY_ROOT") or Path(__file__).parent.parent).resolve()))
sys.path.insert(0, str(Path(sys.path[0]) / "tools"))

import bench_render

from sitl_mock.camera_model import load_camera
from sitl_mock.pad_layout import load_pad_layout
from sitl_mock.render import Renderer, RenderSettings, Scene, ScenePad
from sitl_mock.vehicle import VehicleState

ROOT = Path(bench_render.__file__).resolve().parent.parent  # the checkout that renders
FIG1 = ROOT / "configs/scenarios/fig1"


def _row(s: VehicleState) -> list[float]:
    return [s.time_s, *s.position_ned_m, *s.velocity_ned_m_s, *s.attitude_q, *s.rate_body_rad_s, s.thrust_n,
            float(s.on_ground)]


def _state(r: list[float]) -> VehicleState:
    return VehicleState(r[0], (r[1], r[2], r[3]), (r[4], r[5], r[6]), (r[7], r[8], r[9], r[10]),
                        (r[11], r[12], r[13]), r[14], bool(r[15]))


def _landing_states(path: Path) -> list[list[float]]:
    """Fly one camera-mode landing; every state its renderer was asked for (as _row)."""
    from offboard.config import load_law
    from offboard.sim.camera_source import CAMERA_RATE_HZ, make_camera_source
    from offboard.sim.lockstep import SimConfig, fly
    from sitl_mock.scenario import load_scenario

    rows: list[list[float]] = []

    class Recorder:
        name = "camera"

        def __init__(self, scenario: Any) -> None:
            self.source = make_camera_source(scenario)

        def measure(self, state: Any, gyro: Any) -> Any:
            rows.append(_row(state))
            return self.source.measure(state, gyro)

    fly(load_scenario(path), load_law("product"), Recorder,
        SimConfig(measurement_rate_hz=CAMERA_RATE_HZ, record_every_s=None))
    return rows


def record_states(out: Path) -> None:
    """Fly the fig. 1 camera-mode landings and save every state the renderer was asked for (per landing)."""
    arrays: dict[str, Any] = {}
    for n, path in enumerate(sorted(FIG1.glob("*.yaml"))):
        rows = _landing_states(path)
        arrays[f"states_{n}"], arrays[f"path_{n}"] = np.array(rows, np.float64), np.array(path.name)
        print(f"{path.name}: {len(rows)} states", flush=True)
    save: Any = np.savez
    save(out, **arrays)


def render_all(states: Path | None) -> dict[str, npt.NDArray[np.uint8]]:
    """The frames (per sequence k × H × W)."""
    frames: dict[str, npt.NDArray[np.uint8]] = {}
    seq = bench_render.poses(300)
    for camera in ("pinhole-320", "fisheye-320"):
        for layout, marker_m in ((None, 0.5), (None, 4.0), ("board-4m", 0.5)):
            pads = () if layout is None else (ScenePad(bench_render.TARGET, load_pad_layout(layout)),)
            for spheres in (bench_render.SPHERES, ()):
                r = Renderer(load_camera(camera), Scene(bench_render.TARGET, spheres, pads),
                             RenderSettings(marker_size_m=marker_m))
                name = f"bench {camera} {layout or f'{marker_m:g} m marker'} {len(spheres)} spheres"
                frames[name] = np.stack([r.render(s) for s in seq])
    if states is not None:
        from offboard.sim.camera_source import make_camera_source
        from sitl_mock.scenario import load_scenario

        data = np.load(states)
        n = 0
        while f"states_{n}" in data:
            name = str(data[f"path_{n}"])
            renderer = make_camera_source(load_scenario(FIG1 / name)).renderer
            frames[f"landing {name}"] = np.stack([renderer.render(_state(r)) for r in data[f"states_{n}"].tolist()])
            n += 1
    return frames


def compare(a_path: Path, b_path: Path) -> int:
    """Prints per sequence whether the frames are equal; 0 if all are."""
    a, b = np.load(a_path), np.load(b_path)
    if sorted(a.files) != sorted(b.files):
        print(f"different sequences: {sorted(set(a.files) ^ set(b.files))}")
        return 1
    bad = 0
    for k in sorted(a.files):
        if a[k].shape == b[k].shape and np.array_equal(a[k], b[k]):
            continue
        bad += 1
        if a[k].shape != b[k].shape:
            print(f"{k}: shapes {a[k].shape} and {b[k].shape}")
            continue
        diff = np.abs(a[k].astype(np.int16) - b[k].astype(np.int16)).reshape(len(a[k]), -1)
        print(f"{k}: {int((diff.max(axis=1) > 0).sum())} of {len(diff)} frames differ, by up to {int(diff.max())} DN")
    total = sum(a[k].shape[0] for k in a.files)
    print(f"{len(a.files)} sequences, {total} frames: {'all the same' if bad == 0 else f'{bad} differ'}")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--save", type=Path, metavar="OUT.npz", help="render the frames and save them here")
    ap.add_argument("--states", type=Path, metavar="STATES.npz", help="with --save: also the recorded landings")
    ap.add_argument("--record-states", type=Path, metavar="OUT.npz", help="fly the fig. 1 landings, save states")
    ap.add_argument("--compare", type=Path, nargs=2, metavar=("A.npz", "B.npz"))
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    if args.record_states is not None:
        record_states(args.record_states)
    if args.save is not None:
        frames: Any = render_all(args.states)
        np.savez(args.save, **frames)
        print(f"saved {len(frames)} sequences to {args.save}")
    if args.compare is not None:
        return compare(*args.compare)
    return 0


if __name__ == "__main__":
    sys.exit(main())
