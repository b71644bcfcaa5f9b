"""Off-nominal check of the law presets on the full vehicle model: wind, drag, a slower attitude loop.

  python tools/robustness.py

Flies 20 starts (x from −12 to 12 m, h from 2 to 18 m, at rest) under each condition (a wrong hover-thrust
belief included) with each preset and the ideal measurements' default noise, and prints landed count, worst
touchdown error, worst vertical and total touchdown speed.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import itertools
import sys
from typing import Any

from offboard.config import load_law
from offboard.sim.lockstep import SimConfig, fly
from offboard.sim.sweep import source_factory
from sitl_mock.scenario import parse_scenario

# (label, scenario additions, the hover thrust the controller believes or None for the true one)
CONDITIONS: list[tuple[str, dict[str, Any], float | None]] = [
    ("nominal", {}, None),
    ("wind 3 m/s + 1 m/s gusts", {"wind": {"velocity_ned_m_s": [3.0, 0.0, 0.0], "gust_amplitude_m_s": 1.0}}, None),
    ("SIH drag 1 N/(m/s)", {"vehicle_params": {"drag_n_s_m": 1.0}}, None),
    ("attitude loop 2x slower", {"vehicle_params": {"attitude_time_constant_s": 0.3}}, None),
    ("hover 0.6, believed 0.5", {"vehicle_params": {"hover_thrust": 0.6}}, 0.5),
    ("hover 0.45, believed 0.5", {"vehicle_params": {"hover_thrust": 0.45}}, 0.5),
]


def main() -> int:
    make, _ = source_factory("ideal")
    print(f"{'condition':<26} {'law':<8} {'landed':>7} {'err_max_m':>9} {'vz_max':>7} {'v_max':>6}")
    for label, extra, believed in CONDITIONS:
        cfg = SimConfig(record_every_s=None, assumed_hover_thrust=believed)
        for law_name in ("product", "paper"):
            law = load_law(law_name)
            results = []
            for x, h in itertools.product((-12.0, -5.0, 0.0, 6.0, 12.0), (2.0, 6.0, 12.0, 18.0)):
                doc: dict[str, Any] = {"name": "r", "vehicle": {"position_ned_m": [x, 0.3 * x, -h]},
                                       "target": {"position_ned_m": [0.0, 0.0, 0.0]}, "time_limit_s": 180.0}
                doc.update(extra)
                results.append(fly(parse_scenario(doc, "<robustness>"), law, make, cfg).result)
            landed = [r for r in results if r.landed]
            print(f"{label:<26} {law_name:<8} {len(landed):>3}/{len(results):<3} "
                  f"{max((r.touchdown_error_m or 0.0) for r in landed):9.3f} "
                  f"{max((r.touchdown_vertical_speed_m_s or 0.0) for r in landed):7.3f} "
                  f"{max((r.touchdown_speed_m_s or 0.0) for r in landed):6.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
