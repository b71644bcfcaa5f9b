"""Off-nominal check of the law presets on the full vehicle model: wind, drag, a slower attitude loop.

  python tools/robustness.py [--measurements ideal|camera] [--law NAME ...] [--condition TEXT ...] [--workers N]
                             [--imu-rate-hz HZ]

Flies 20 starts (x from −12 to 12 m, h from 2 to 18 m, at rest) under each condition (a wrong hover-thrust
belief included, without and with the client's in-flight hover-thrust estimation from the simulated IMU at
``--imu-rate-hz``, default IMU_RATE_HZ; ``--condition`` keeps those whose label contains the text) with each
preset (``--law``; default product and paper) and the ideal measurements' default noise or, with
``--measurements camera``, the rendered camera and the vision estimator, and prints landed count, how many
landed within 10 cm, worst touchdown error, worst vertical and total touchdown speed, and collisions (``-v``:
and each flight that did not land).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import itertools
import sys
from concurrent.futures import ProcessPoolExecutor
from typing import Any, NamedTuple

from offboard.config import load_law
from offboard.sim.lockstep import SimConfig, fly
from offboard.sim.sweep import source_factory
from sitl_mock.result import LandingResult
from sitl_mock.scenario import parse_scenario

IMU_RATE_HZ = 250.0  # accelerometer samples for the hover-thrust estimator (the physics rate; PX4 streams 50 Hz)


class Condition(NamedTuple):
    """A row: label, scenario additions, the hover thrust the controller believes (None: the true one), and
    whether the client estimates the hover thrust in flight (seeded with the believed one)."""

    label: str
    extra: dict[str, Any]
    believed: float | None = None
    estimate_hover: bool = False


_WIND_3 = {"velocity_ned_m_s": [3.0, 0.0, 0.0], "gust_amplitude_m_s": 1.0}
CONDITIONS: list[Condition] = [
    Condition("nominal", {}),
    Condition("wind 3 m/s + 1 m/s gusts", {"wind": _WIND_3}),
    Condition("SIH drag 1 N/(m/s)", {"vehicle_params": {"drag_n_s_m": 1.0}}),
    Condition("attitude loop 2x slower", {"vehicle_params": {"attitude_time_constant_s": 0.3}}),
    Condition("hover 0.6, believed 0.5", {"vehicle_params": {"hover_thrust": 0.6}}, 0.5),
    Condition("hover 0.45, believed 0.5", {"vehicle_params": {"hover_thrust": 0.45}}, 0.5),
    Condition("hover 0.4, believed 0.5", {"vehicle_params": {"hover_thrust": 0.4}}, 0.5),
    Condition("nominal, estimated", {}, None, True),
    Condition("hover 0.6, believed 0.5, estimated", {"vehicle_params": {"hover_thrust": 0.6}}, 0.5, True),
    Condition("hover 0.4, believed 0.5, estimated", {"vehicle_params": {"hover_thrust": 0.4}}, 0.5, True),
    Condition("drag 1 + hover 0.6/0.5, estimated", {"vehicle_params": {"drag_n_s_m": 1.0, "hover_thrust": 0.6}},
              0.5, True),
    # The wind rows with what a live flight has besides: the hover thrust learned in flight, SIH's drag (a 3 m/s
    # wind then pushes with 3 m/s²), a stronger wind.
    Condition("wind 3 + 1 gusts, estimated", {"wind": _WIND_3}, None, True),
    Condition("wind 3 + 1 gusts, SIH drag 1", {"wind": _WIND_3, "vehicle_params": {"drag_n_s_m": 1.0}}),
    Condition("wind 6 m/s + 2 m/s gusts", {"wind": {"velocity_ned_m_s": [6.0, 0.0, 0.0], "gust_amplitude_m_s": 2.0}}),
]


STARTS = list(itertools.product((-12.0, -5.0, 0.0, 6.0, 12.0), (2.0, 6.0, 12.0, 18.0)))


def _fly(job: tuple[str, str, int, int, float]) -> LandingResult:
    """One flight: (measurements, law name, condition index, start index, IMU rate) → its result (a pool task)."""
    measurements, law_name, k, start, imu_rate_hz = job
    cond = CONDITIONS[k]
    x, h = STARTS[start]
    doc: dict[str, Any] = {"name": "r", "vehicle": {"position_ned_m": [x, 0.3 * x, -h]},
                           "target": {"position_ned_m": [0.0, 0.0, 0.0]}, "time_limit_s": 180.0}
    doc.update(cond.extra)
    make, rate_hz = source_factory(measurements)
    cfg = SimConfig(record_every_s=None, assumed_hover_thrust=cond.believed, measurement_rate_hz=rate_hz,
                    imu_rate_hz=imu_rate_hz if cond.estimate_hover else None, estimate_hover=cond.estimate_hover)
    return fly(parse_scenario(doc, "<robustness>"), load_law(law_name), make, cfg).result


def main(argv: list[str] | None = None) -> int:
    """CLI entry point."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    ap.add_argument("--measurements", choices=("ideal", "camera"), default="ideal")
    ap.add_argument("--law", action="append", help="law preset(s) (default: product and paper)")
    ap.add_argument("--condition", action="append", help="keep the conditions whose label contains this")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--imu-rate-hz", type=float, default=IMU_RATE_HZ, help="IMU rate of the estimated rows (Hz)")
    ap.add_argument("-v", "--verbose", action="store_true", help="also list each flight that did not land")
    args = ap.parse_args(argv)
    laws = args.law or ["product", "paper"]
    conditions = [k for k, c in enumerate(CONDITIONS)
                  if not args.condition or any(t in c.label for t in args.condition)]
    print(f"{'condition':<36} {'law':<8} {'landed':>7} {'<=10cm':>6} {'err_max_m':>9} {'vz_max':>7} {'v_max':>6} "
          f"{'collided':>8}")
    with ProcessPoolExecutor(max_workers=max(1, args.workers)) as pool:
        for k in conditions:
            for law_name in laws:
                jobs = [(args.measurements, law_name, k, i, args.imu_rate_hz) for i in range(len(STARTS))]
                results = list(pool.map(_fly, jobs))
                landed = [r for r in results if r.landed]
                worst = [max((getattr(r, f) or 0.0) for r in landed) if landed else float("nan")
                         for f in ("touchdown_error_m", "touchdown_vertical_speed_m_s", "touchdown_speed_m_s")]
                within = sum(1 for r in landed if r.touchdown_error_m is not None and r.touchdown_error_m <= 0.1)
                print(f"{CONDITIONS[k].label:<36} {law_name:<8} {len(landed):>3}/{len(results):<3} {within:>6} "
                      f"{worst[0]:9.3f} {worst[1]:7.3f} {worst[2]:6.3f} {sum(r.collided for r in results):>8}",
                      flush=True)
                if args.verbose:
                    for (x, h), r in zip(STARTS, results, strict=True):
                        if not r.landed:
                            print(f"    start x {x:g} m, h {h:g} m: {r.reason.value} after {r.time_s:.0f} s {r.detail}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
