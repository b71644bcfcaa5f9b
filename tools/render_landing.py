"""Draw what the estimator sees during a rendered camera-mode landing: a contact sheet PNG.

    python tools/render_landing.py SCENARIO.yaml [--law product] [--out landing.png] [--tiles 12] [--scale 2]

Flies the scenario in the lockstep simulator with the ``camera`` source and keeps, at evenly spaced times,
the frame and the estimator's diagnostics. Each tile shows the frame with:
- the tracks' flow (previous → current position, ×4): green = ground inliers, red = rejected, orange/blue =
  members of an obstacle (with its id and ḋ/d);
- the marker's detected corners (magenta) and the target bearing b projected into the image (magenta cross;
  dashed when propagated by the flow);
- w = v/h as an arrow from the image centre (cyan: its horizontal part in the camera's image axes) and its
  value in the caption, next to the truth v/h, the height and the law's lost-target state.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads

import argparse
import math
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from offboard.config import load_law
from offboard.measurements import Measurements
from offboard.sim.camera_source import CAMERA_RATE_HZ, CameraSource, make_camera_source
from offboard.sim.lockstep import SimConfig, fly
from offboard.vision.attitude import matrix
from offboard.vision.estimator import Diagnostics
from sitl_mock.scenario import Scenario, load_scenario
from sitl_mock.vehicle import VehicleState

FLOW_GAIN = 4.0


def draw(frame: np.ndarray, diag: Diagnostics, state: VehicleState, source: CameraSource, scale: int,
         target_bearing: tuple[float, float, float] | None, w: tuple[float, float, float] | None) -> np.ndarray:
    """One annotated tile (BGR)."""
    img = cv2.cvtColor(cv2.resize(frame, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST), cv2.COLOR_GRAY2BGR)
    s = float(scale)
    colours = [(255, 128, 0), (0, 165, 255), (255, 0, 255), (0, 255, 255)]
    for i in range(len(diag.track_ids)):
        p0, p1 = diag.prev_px[i], diag.curr_px[i]
        tip = p1 + (p1 - p0) * (FLOW_GAIN - 1.0)
        owner = int(diag.obstacle_of_track[i])
        ground_col = (0, 200, 0) if diag.ground_inlier[i] else (0, 0, 255)
        col = colours[owner % len(colours)] if owner >= 0 else ground_col
        cv2.line(img, (round(p1[0] * s), round(p1[1] * s)), (round(tip[0] * s), round(tip[1] * s)), col, 1, cv2.LINE_AA)
        cv2.circle(img, (round(p1[0] * s), round(p1[1] * s)), 2, col, -1, cv2.LINE_AA)
    cam = source.estimator.camera
    r_nc = matrix(state.attitude_q) @ cam.body_from_camera
    if diag.target_corners_px is not None:
        pts = np.round(diag.target_corners_px * s).astype(np.int32)  # 4 corners per detected marker
        cv2.polylines(img, list(pts.reshape(-1, 4, 1, 2)), True, (255, 0, 255), 1, cv2.LINE_AA)
    if target_bearing is not None:
        px, ok = cam.project(np.array(target_bearing) @ r_nc)
        if ok[0]:
            c = (round(px[0, 0] * s), round(px[0, 1] * s))
            cv2.drawMarker(img, c, (255, 0, 255), cv2.MARKER_CROSS if diag.target_source.value == "detected"
                           else cv2.MARKER_TILTED_CROSS, 14, 2)
    for est in diag.obstacles:
        px, ok = cam.project(np.array(est.bearing_ned) @ r_nc)
        if ok[0]:
            c = (round(px[0, 0] * s), round(px[0, 1] * s))
            cv2.putText(img, f"#{est.obstacle_id} {est.ddot_over_d_1_s:+.2f}/s", (c[0] + 4, c[1] - 4),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.4, colours[est.obstacle_id % len(colours)], 1, cv2.LINE_AA)
    h, wd = img.shape[:2]
    if w is not None:
        w_cam = np.array(w) @ r_nc  # into the camera frame: x right, y down
        centre = np.array([wd / 2.0, h / 2.0])
        tip = centre + 60.0 * s / 2.0 * w_cam[:2]
        cv2.arrowedLine(img, (round(centre[0]), round(centre[1])), (round(tip[0]), round(tip[1])), (255, 255, 0), 2,
                        cv2.LINE_AA, tipLength=0.2)
    hgt = state.height_m
    vt = tuple(v / hgt for v in state.velocity_ned_m_s)
    lines = [f"t {state.time_s:5.2f} s  h {hgt:5.2f} m  tracks {len(diag.track_ids)}",
             "w " + ("-" if w is None else "(" + ", ".join(f"{x:+.2f}" for x in w) + ")")
             + "  true (" + ", ".join(f"{x:+.2f}" for x in vt) + ")",
             f"target {diag.target_source.value}" + (f"  [{diag.status}]" if diag.status else "")]
    for k, text in enumerate(lines):
        cv2.putText(img, text, (4, 14 + 14 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, text, (4, 14 + 14 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
    return img


class _Recorder:
    """A MeasurementSource around the camera source that keeps an annotated tile every ``every_s``."""

    name = "camera"

    def __init__(self, every_s: float, max_tiles: int, scale: int) -> None:
        self.every_s, self.max_tiles, self.scale = every_s, max_tiles, scale
        self.tiles: list[np.ndarray] = []
        self._next_s = 0.0
        self._source: CameraSource | None = None

    def make(self, scenario: Scenario) -> _Recorder:
        self._source = make_camera_source(scenario)
        return self

    def measure(self, state: VehicleState, gyro_body_rad_s: tuple[float, float, float]) -> Measurements:
        src = self._source
        assert src is not None
        m = src.measure(state, gyro_body_rad_s)
        diag = src.last_diagnostics
        if state.time_s + 1e-9 >= self._next_s and len(self.tiles) < self.max_tiles and diag is not None:
            self.tiles.append(draw(np.asarray(src.last_frame), diag, state, src, self.scale, m.target_bearing_ned,
                                   m.w_ned_1_s))
            self._next_s += self.every_s
        return m


def contact_sheet(scenario: Scenario, law: str, tiles: int, scale: int) -> tuple[np.ndarray, str]:
    """Fly once to learn the duration, then again keeping `tiles` evenly spaced annotated frames."""
    cfg = SimConfig(measurement_rate_hz=CAMERA_RATE_HZ, record_every_s=None)
    first = fly(scenario, load_law(law), make_camera_source, cfg)  # deterministic: the second flight repeats it
    every = max(first.result.time_s / tiles, 1e-3)
    recorder = _Recorder(every, tiles, scale)
    flight = fly(scenario, load_law(law), recorder.make, cfg)
    kept = recorder.tiles
    cols = math.ceil(math.sqrt(len(kept) * 4 / 3))
    blank = np.zeros_like(kept[0])
    rows = [np.hstack(kept[i:i + cols] + [blank] * (cols - len(kept[i:i + cols]))) for i in range(0, len(kept), cols)]
    r = flight.result
    summary = (f"{r.scenario}: landed={r.landed} collided={r.collided} error={r.touchdown_error_m} m "
               f"vz={r.touchdown_vertical_speed_m_s} m/s t={r.time_s:.1f} s ({r.reason.value})")
    return np.vstack(rows), summary


def main(argv: list[str] | None = None) -> int:
    """CLI entry point."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", type=Path)
    ap.add_argument("--law", default="product")
    ap.add_argument("--out", type=Path, default=Path("landing.png"))
    ap.add_argument("--tiles", type=int, default=12)
    ap.add_argument("--scale", type=int, default=2)
    args = ap.parse_args(argv)
    sheet, summary = contact_sheet(load_scenario(args.scenario), args.law, args.tiles, args.scale)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), sheet)
    print(summary)
    print(f"wrote {args.out} ({sheet.shape[1]}x{sheet.shape[0]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
