"""Print the estimator's accuracy figures of issue 4's acceptance, on the rendered sequences the acceptance
tests use (tests/vision/helpers.py builds them, tests/vision/test_rendered.py asserts the thresholds; this
prints the measured values).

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

from tests.vision.helpers import (
    ACCEPTANCE_HEIGHTS_M,
    BEARING_TARGET_NED_M,
    bearing_error_deg,
    bearing_sequence,
    obstacle_sequence,
    relative_w_errors,
    w_sequence,
)

CAMERAS = ("pinhole-320", "fisheye-320")


def ddot_error(camera: str, off_axis_deg: float) -> float:
    """Median relative error of ḋ/d over the obstacle sequence."""
    seq = obstacle_sequence(camera, off_axis_deg)
    rel = [ob.ddot_over_d_1_s / seq.truth(s)[1] - 1.0 for s in seq.steps[1:] for ob in s.measurements.obstacles]
    return float(np.median(rel)) if rel else math.nan


def main() -> int:
    """CLI entry point."""
    for camera in CAMERAS:
        w = [f"{h:g} m {100 * float(np.median(relative_w_errors(w_sequence(camera, h)))):.1f} %"
             for h in ACCEPTANCE_HEIGHTS_M]
        bearing = max(bearing_error_deg(bearing_sequence(camera), BEARING_TARGET_NED_M))
        dd = ", ".join(f"{a:g}° {100 * ddot_error(camera, a):+.1f} %" for a in (0.0, 35.0))
        print(f"{camera}: w median error {'; '.join(w)} (≤ 5 %); bearing max {bearing:.2f}° (≤ 0.5°); "
              f"ḋ/d median error {dd} (≤ 15 %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
