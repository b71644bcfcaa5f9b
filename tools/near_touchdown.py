"""How much of the final descent is flown on a measured target bearing: camera-mode lockstep landings (renderer
+ estimator + law + vehicle model), each frame's target source recorded against the true camera height.

    python tools/near_touchdown.py [SCENARIO_OR_DIR ...] [--layout NAME] [--law NAME] [--below-m 1.0] [-v]

For each flight (default: every bundled scenario, configs/scenarios) the final descent is the part after the
camera last went down through ``--below-m`` (camera height above the ground, m); the tool prints the share of
it flown on a dead-reckoned bearing (the estimator's target source "propagated" or "held", or none at all),
weighted by the height descended in each frame, and by frames, with the landing's error. ``--layout`` prints
the scenarios' targets with that pad layout (configs/pads/; default: camera mode's, DEFAULT_PAD_LAYOUT in
sitl_mock/camera_stream.py); a scenario with a ``pads:`` list flies its own layouts, and the summary names
the layouts flown. Flights run in a process pool (one per core).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads

import argparse
import math
import multiprocessing
import sys
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import sitl_mock.camera_stream as camera_stream
from offboard.config import load_law
from offboard.measurements import Measurements
from offboard.sim.camera_source import CAMERA_RATE_HZ, CameraSource, make_camera_source
from offboard.sim.lockstep import SimConfig, fly
from offboard.vec import Vec3
from offboard.vision.target import TargetSource
from sitl_mock.scenario import Scenario, load_scenario, scenario_files
from sitl_mock.vehicle import VehicleState

REPO = Path(__file__).resolve().parent.parent


class _Recording:
    """A CameraSource that keeps (camera height, target source) per frame."""

    def __init__(self, inner: CameraSource, log: list[tuple[float, str]]) -> None:
        self.inner, self.log, self.name = inner, log, inner.name

    def measure(self, state: VehicleState, gyro_body_rad_s: Vec3) -> Measurements:
        m = self.inner.measure(state, gyro_body_rad_s)
        d = self.inner.last_diagnostics
        self.log.append((-state.position_ned_m[2], d.target_source.value if d is not None else "none"))
        return m


@dataclass(frozen=True)
class Row:
    name: str
    landed: bool
    error_m: float
    below_m: float  # descent considered (m of height)
    dead_by_height: float  # share of that descent flown on a dead-reckoned bearing (0..1), NaN if none
    dead_by_frames: float
    lowest_detection_m: float  # the lowest camera height at which the pad was detected (m)
    layout: str  # the pad layout flown: the scenario's ``pads:`` layout, else the default a target: is printed with


def _fly(args: tuple[str, str, str | None, float]) -> Row:
    path, law, layout, below = args
    if layout is not None:
        camera_stream.DEFAULT_PAD_LAYOUT = layout  # what a target: is printed with (and looked for)
    scenario: Scenario = load_scenario(Path(path))
    log: list[tuple[float, str]] = []
    flight = fly(scenario, load_law(law), lambda s: _Recording(make_camera_source(s), log),
                 SimConfig(measurement_rate_hz=CAMERA_RATE_HZ, record_every_s=None))
    r = flight.result
    start = 0
    for k in range(1, len(log)):
        if log[k - 1][0] > below >= log[k][0]:
            start = k  # the last crossing down through ``below``
    final = log[start:] if any(h > below for h, _ in log[:start + 1]) else [e for e in log if e[0] <= below]
    dead_h = total_h = 0.0
    dead_n = 0
    for k in range(1, len(final)):
        dh = max(0.0, final[k - 1][0] - final[k][0])
        total_h += dh
        if final[k][1] != TargetSource.DETECTED.value:
            dead_h += dh
    dead_n = sum(1 for _, src in final if src != TargetSource.DETECTED.value)
    lowest = min((h for h, src in log if src == TargetSource.DETECTED.value), default=math.inf)
    error = r.touchdown_error_m if r.touchdown_error_m is not None else math.nan
    pad = scenario.pads[0] if scenario.pads else None
    flown = (pad.layout_name if pad is not None and pad.layout_name is not None
             else camera_stream.default_pad_layout_name(scenario) or "single marker")
    return Row(scenario.name, bool(r.landed and not r.collided), error, total_h,
               dead_h / total_h if total_h > 0 else math.nan, dead_n / len(final) if final else math.nan, lowest,
               flown)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("paths", nargs="*", type=Path, default=[REPO / "configs" / "scenarios"])
    ap.add_argument("--layout", help="pad layout the scenarios' targets are printed with (configs/pads/)")
    ap.add_argument("--law", default="product")
    ap.add_argument("--below-m", type=float, default=1.0, help="camera height where the final descent starts")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("-v", "--verbose", action="store_true", help="one row per flight")
    a = ap.parse_args()
    files = scenario_files(a.paths)
    jobs = [(str(f), a.law, a.layout, a.below_m) for f in files]
    with multiprocessing.get_context("spawn").Pool(max(1, min(a.workers, len(jobs)))) as pool:
        rows = pool.map(_fly, jobs, chunksize=1)
    layout = ", ".join(sorted({r.layout for r in rows}))  # what was flown (a ``pads:`` file's layout wins)
    if a.verbose:
        for r in rows:
            print(f"{r.name:24s} {r.layout:12s} {'landed' if r.landed else 'NOT LANDED':10s} "
                  f"error {100 * r.error_m:5.1f} cm  "
                  f"below {a.below_m:g} m: {r.below_m:4.2f} m descended, dead-reckoned {100 * r.dead_by_height:5.1f} % "
                  f"of the height, {100 * r.dead_by_frames:5.1f} % of the frames; lowest detection "
                  f"{r.lowest_detection_m:.2f} m")
    dh = sum(r.dead_by_height * r.below_m for r in rows if r.below_m > 0)
    th = sum(r.below_m for r in rows)
    landed = sum(r.landed for r in rows)
    worst = max((r.error_m for r in rows if r.landed), default=math.nan)
    print(f"layout {layout}, law {a.law}: {landed}/{len(rows)} landed, worst error {100 * worst:.1f} cm; "
          f"below {a.below_m:g} m camera height: {100 * dh / th if th else math.nan:.1f} % of the height descended "
          f"on a dead-reckoned bearing (flights with any: {sum(r.dead_by_height > 0 for r in rows)}/{len(rows)}; "
          f"worst {100 * max(r.dead_by_height for r in rows):.1f} %); lowest detection "
          f"{max(r.lowest_detection_m for r in rows):.2f} m (worst flight)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
