"""Print the estimator's accuracy figures of issue 4's acceptance, on the rendered sequences the acceptance
tests use (tests/vision/test_rendered.py asserts the thresholds; this prints the measured values).

    python tools/vision_accuracy.py

- w = v/h: median relative error over 20 frames at 0.5, 1.5, 5 and 15 m, coning at 30° tilt while yawing;
- the target bearing: largest error over the frames the marker is detected in (20° coning, 2 m up);
- ḋ/d of a sphere 4 m away, 0° and 35° off the optical axis: median relative error;
for the pinhole and the fisheye camera.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sitl_mock.world import Sphere
from tests.vision.helpers import bearing_error_deg, fly_straight, relative_w_errors, tilted_rotating

CAMERAS = ("pinhole-320", "fisheye-320")


def ddot_error(camera: str, off_axis_deg: float) -> float:
    """Median relative error of ḋ/d (the test's sequence)."""
    a = math.radians(off_axis_deg)
    p0 = np.array([0.0, 0.0, -8.0])
    centre = p0 + 4.0 * np.array([0.0, math.sin(a), math.cos(a)])
    radius, v = 0.8, np.array([0.3, 0.2, 0.8])
    steps = fly_straight(camera, (0.0, 0.0, -8.0), (0.3, 0.2, 0.8), 30, tilted_rotating(10.0, 20.0),
                         target_ned_m=(3.0, 3.0, 0.0),
                         obstacles=(Sphere((float(centre[0]), float(centre[1]), float(centre[2])), radius),))
    rel = []
    for s in steps[1:]:
        to_c = centre - np.array(s.state.position_ned_m)
        dist = float(np.linalg.norm(to_c))
        truth = -float(v @ to_c) / dist / (dist - radius)
        rel += [ob.ddot_over_d_1_s / truth - 1.0 for ob in s.measurements.obstacles]
    return float(np.median(rel)) if rel else math.nan


def main() -> int:
    """CLI entry point."""
    for camera in CAMERAS:
        w = []
        for h in (0.5, 1.5, 5.0, 15.0):
            steps = fly_straight(camera, (0.0, 0.0, -h), (0.3 * h, -0.2 * h, 0.15 * h), 20, tilted_rotating(30.0))
            w.append(f"{h:g} m {100 * float(np.median(relative_w_errors(steps))):.1f} %")
        target = (0.0, 0.0, 0.0)
        steps = fly_straight(camera, (-1.0, 0.5, -2.0), (0.3, -0.1, 0.3), 20, tilted_rotating(20.0),
                             target_ned_m=target)
        bearing = max(bearing_error_deg(steps, target))
        dd = ", ".join(f"{a:g}° {100 * ddot_error(camera, a):+.1f} %" for a in (0.0, 35.0))
        print(f"{camera}: w median error {'; '.join(w)} (≤ 5 %); bearing max {bearing:.2f}° (≤ 0.5°); "
              f"ḋ/d median error {dd} (≤ 15 %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
