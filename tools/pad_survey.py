"""Which markers of a pad layout decode from where: single rendered frames searched by a fresh target detector.

    python tools/pad_survey.py ranges [--layout NAME ...]
    python tools/pad_survey.py starts [--layout NAME ...] [--spec SPEC.yaml] [--only NAME ...] [-v]

``ranges``: the pad alone (no spheres) seen by the fisheye-320 straight down, at 60° and at 45° elevation, from
0.2 to 50 m up, three yaws per point; per point the ids decoded and the pad centre's bearing error (deg).

``starts``: the scenarios a generator spec draws (default: the regression campaign, configs/campaigns/
regression.yaml), their pad printed with each ``--layout`` in turn: one frame at each start and 1.5, 2 and 3
times as high above it (the acquisition climb's way up, ×3 at most), level, at the start's yaw, spheres and
render settings as drawn; per layout how many of those points decode and in how many scenarios at least one
does, with the bearing errors. A fresh detector searches the whole frame and the frame upsampled ×2, as the
client does at a start; in flight the window, the rectified view and the tracking make it see more (so a
start that decodes nothing here may still land). Nothing here flies: a few seconds per hundred scenarios.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads

import argparse
import copy
import math
import statistics
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from offboard.camera_model import camera_from_section as client_camera
from offboard.camera_model import load_camera as load_client_camera
from offboard.sim.camera_source import make_camera_source
from offboard.sim.generate import generate
from offboard.sim.scenario_set import load_generator
from offboard.vision.attitude import matrix
from offboard.vision.target import MarkerDetector, TargetConfig, target_config_for
from sitl_mock.camera_model import load_camera
from sitl_mock.camera_stream import camera_section
from sitl_mock.geometry import quat_from_euler
from sitl_mock.pad_layout import load_pad_layout
from sitl_mock.render import Renderer, RenderSettings, Scene, ScenePad
from sitl_mock.scenario import parse_scenario
from sitl_mock.vehicle import VehicleState

REPO = Path(__file__).resolve().parent.parent
REGRESSION = REPO / "configs" / "campaigns" / "regression.yaml"
HEIGHTS_M = (0.2, 0.3, 0.5, 1.0, 2.0, 3.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 50.0)
CLIMB = (1.0, 1.5, 2.0, 3.0)


def probe(renderer: Renderer, target: TargetConfig, camera: Any, position_ned_m: tuple[float, float, float],
          yaw_deg: float, pad_ned_m: tuple[float, float, float]) -> tuple[list[int], float] | None:
    """(ids decoded, centre bearing error in deg) in the level frame seen from here, or None."""
    q = quat_from_euler(0.0, 0.0, math.radians(yaw_deg))
    frame = renderer.render(VehicleState(0.0, position_ned_m, (0.0, 0.0, 0.0), q, (0.0, 0.0, 0.0), 0.0, False))
    det = MarkerDetector(target, camera)
    r_nc = matrix(q) @ camera.body_from_camera
    if det.detect(frame, r_nc) is None or det.centre_cam is None:
        return None
    to = np.array(pad_ned_m) - np.array(position_ned_m)
    to /= np.linalg.norm(to)
    return sorted(det.markers), math.degrees(math.acos(min(1.0, float((r_nc @ det.centre_cam) @ to))))


def ranges(layout: str) -> None:
    pad = (0.0, 0.0, 0.0)
    renderer = Renderer(load_camera("fisheye-320"), Scene(pad, (), (ScenePad(pad, load_pad_layout(layout)),)),
                        RenderSettings())
    camera = load_client_camera("fisheye-320")
    target = target_config_for(layout)
    print(f"layout {layout}: ids decoded and centre bearing error (deg), three yaws per point")
    for elevation in (90.0, 60.0, 45.0):
        for h in HEIGHTS_M:
            cells = []
            for yaw in (0.0, 30.0, 60.0):
                d = h / math.tan(math.radians(elevation))
                az = math.radians(yaw + 20.0)
                found = probe(renderer, target, camera, (-d * math.cos(az), -d * math.sin(az), -h), yaw, pad)
                cells.append("-" if found is None else f"{found[0]} {found[1]:.2f}")
            print(f"  elevation {elevation:2.0f}° {h:5.1f} m: " + " | ".join(cells))


def starts(layouts: list[str], spec: Path, only: set[str], verbose: bool) -> None:
    items = [g for g in generate(load_generator(spec)) if not only or g.name in only]
    points: dict[str, list[int]] = {lay: [0] * len(CLIMB) for lay in layouts}
    scenarios: dict[str, int] = dict.fromkeys(layouts, 0)
    errors: dict[str, list[float]] = {lay: [] for lay in layouts}
    for g in items:
        line = []
        for lay in layouts:
            doc = copy.deepcopy(g.document)
            doc["pads"][0]["layout"] = lay
            scenario = parse_scenario(doc, f"{spec} ({g.name})")
            source = make_camera_source(scenario)
            camera = client_camera(camera_section(scenario), scenario.source)
            x, y, z = scenario.start.position_ned_m
            pad = scenario.pads[0].position_ned_m
            seen = []
            for k, f in enumerate(CLIMB):
                found = probe(source.renderer, source.estimator.config.target, camera, (x, y, z * f),
                              scenario.start.yaw_deg, pad)
                seen.append("-" if found is None else f"{len(found[0])}:{found[1]:.2f}")
                if found is not None:
                    points[lay][k] += 1
                    errors[lay].append(found[1])
            scenarios[lay] += any(s != "-" for s in seen)
            line.append(f"{lay} {' '.join(seen)}")
        if verbose:
            print(f"{g.name} {g.tags['obstacle_class']:13s} {g.tags['start_height_m']:5.1f} m: " + " | ".join(line))
    print(f"{len(items)} scenarios of {spec}; frames at the start and {', '.join(f'{f:g}' for f in CLIMB[1:])} "
          "times as high: decoded / scenarios with any decoded / centre bearing error median, p90, max (deg)")
    for lay in layouts:
        e = sorted(errors[lay])
        stats = (f"{statistics.median(e):.2f}, {e[int(0.9 * (len(e) - 1))]:.2f}, {e[-1]:.2f}" if e else "-")
        print(f"  {lay:12s} {' '.join(str(n) for n in points[lay])} / {scenarios[lay]} / {stats}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mode", choices=("ranges", "starts"))
    ap.add_argument("--layout", action="append", help="pad layout(s) of configs/pads/ (default: board-4m, cross-4m)")
    ap.add_argument("--spec", type=Path, default=REGRESSION, help="generator or campaign spec (starts)")
    ap.add_argument("--only", nargs="*", default=[], help="scenario names to keep (starts)")
    ap.add_argument("-v", "--verbose", action="store_true", help="one line per scenario (starts)")
    a = ap.parse_args()
    layouts = a.layout or ["board-4m", "cross-4m"]
    if a.mode == "ranges":
        for lay in layouts:
            ranges(lay)
    else:
        starts(layouts, a.spec, set(a.only), a.verbose)
    return 0


if __name__ == "__main__":
    sys.exit(main())
