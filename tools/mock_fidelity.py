"""Differential check of the mock against PX4 SITL (SIH): measure each behaviour PX4 was measured on and
print the mock's figure next to PX4's.

    python tools/mock_fidelity.py [--fidelity px4|ideal] [--seed N] [--json OUT.json]

The mock runs in-process in lockstep (``MockRuntime.advance``: simulated time, no wall clock, no sockets),
so every figure is deterministic for a seed. Telemetry is read from the frames the mock sends, decoded with
pymavlink, exactly as a client would see them. PX4's figures (upstream main 02e73e3b6f, SIH quadrotor,
measured side by side by an earlier session of this project) are the ``PX4`` table below; each row passes
when the mock's figure is within 20 % of PX4's range (below 0.8 × its low end or above 1.2 × its high end
fails). tests/mock/test_fidelity_px4.py asserts the same rows.

Rows:
- hover_climb_5s_m: level attitude offboard at thrust 0.5 (= MPC_THR_HOVER) for 5 s from a hover: climb
  (HIL_STATE_QUATERNION). PX4's true hover thrust is below 0.5, so it climbs.
- hold_xy_wander_m / hold_z_wander_m: peak-to-peak of LOCAL_POSITION_NED over a 5 s Hold (xy: the length of
  the horizontal bounding box's diagonal), median over windows after a takeoff.
- rest_z_after_flight_m: |LOCAL_POSITION_NED.z| of the vehicle at rest after takeoff, Hold and landing,
  median over flights.
- land_speed_high_m_s: median descent speed of a Land from 5 m while 1.5–4 m up; land_speed_crawl_m_s: the
  same 0.25–0.5 m up (PX4: MPC_LAND_CRWL below MPC_LAND_ALT3 on the distance sensor).
- takeoff_start_s, takeoff_95_s, takeoff_overshoot_m: takeoff to 5 m (MIS_TAKEOFF_ALT) from arming: when
  the climb starts (0.1 m up), when 95 % of the height is reached, the overshoot (HIL_STATE_QUATERNION).
- stream_types: distinct message types in 10 s on the link with a plain ground station; and the rates of
  ATTITUDE, ATTITUDE_QUATERNION, HIGHRES_IMU, LOCAL_POSITION_NED, GLOBAL_POSITION_INT (Hz of mock time).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pymavlink.dialects.v20 import common as mavlink2

from sitl_mock.autopilot_types import CommandRequest
from sitl_mock.cli import DEFAULT_SCENARIO
from sitl_mock.fidelity import Fidelity
from sitl_mock.mock_config import mock_scenario
from sitl_mock.runtime import MockRuntime
from sitl_mock.setpoints import AttitudeTarget

NAN = math.nan
# PX4 SITL (SIH), main 02e73e3b6f: (low, high) of what was measured.
PX4: dict[str, tuple[float, float]] = {
    "hover_climb_5s_m": (0.9, 1.15),
    "hold_xy_wander_m": (0.3, 0.45),
    "hold_z_wander_m": (0.10, 0.13),
    "rest_z_after_flight_m": (0.04, 0.63),
    "land_speed_high_m_s": (0.5, 0.77),
    "land_speed_crawl_m_s": (0.33, 0.33),
    "takeoff_start_s": (3.2, 3.2),
    "takeoff_95_s": (9.2, 9.2),
    "takeoff_overshoot_m": (0.11, 0.14),
    "stream_types": (33, 33),
    "rate_ATTITUDE_hz": (100, 100),
    "rate_ATTITUDE_QUATERNION_hz": (50, 50),
    "rate_HIGHRES_IMU_hz": (50, 50),
    "rate_LOCAL_POSITION_NED_hz": (30, 30),
    "rate_GLOBAL_POSITION_INT_hz": (50, 50),
}
TOLERANCE = 0.2


def within(value: float, band: tuple[float, float], tol: float = TOLERANCE) -> bool:
    """True when value lies in [low·(1−tol), high·(1+tol)]."""
    return band[0] * (1.0 - tol) <= value <= band[1] * (1.0 + tol)


def _cmd(command: int, *params: float) -> CommandRequest:
    p = tuple(float(x) for x in params) + (NAN,) * (7 - len(params))
    return CommandRequest(command, p)  # type: ignore[arg-type]


@dataclass
class Harness:
    """A lockstep mock with every frame it sends decoded (name, mock time s, message)."""

    rt: MockRuntime
    received: list[tuple[float, Any]] = field(default_factory=list)

    @classmethod
    def make(cls, fidelity: Fidelity, seed: int, spawn: str = "ground", height_m: float = 10.0,
             params: dict[str, float] | None = None) -> Harness:
        data = dict(DEFAULT_SCENARIO)
        data["vehicle"] = {"position_ned_m": [0.0, 0.0, -height_m]}
        scenario = mock_scenario(data, "(fidelity check)")
        rt = MockRuntime(scenario, links=[], spawn=spawn, seed=seed, fidelity=fidelity,
                         param_overrides=params or {})
        h = cls(rt)
        parser = mavlink2.MAVLink(None, 0, 0)

        def on_frame(frame: bytes, name: str) -> None:
            for m in parser.parse_buffer(frame) or []:
                h.received.append((rt.time_us / 1e6, m))

        rt.add_frame_observer(on_frame)
        return h

    @property
    def t(self) -> float:
        return self.rt.time_us / 1e6

    def command(self, command: int, *params: float) -> int:
        r = int(self.rt.autopilot.handle_command(_cmd(command, *params), self.rt.time_us))
        return r

    def run(self, seconds: float, each: Callable[[Harness], None] | None = None, step_s: float = 0.02) -> None:
        n = max(1, round(seconds / step_s))
        for _ in range(n):
            if each is not None:
                each(self)
            self.rt.advance(step_s)

    def run_until(self, pred: Callable[[Harness], bool], max_s: float, step_s: float = 0.02) -> float:
        t0 = self.t
        while not pred(self):
            if self.t - t0 > max_s:
                raise TimeoutError(f"not reached within {max_s} s of mock time")
            self.rt.advance(step_s)
        return self.t - t0

    def local(self, t0: float = -1.0, t1: float = math.inf) -> list[tuple[float, Any]]:
        return [(t, m) for t, m in self.received if m.get_type() == "LOCAL_POSITION_NED" and t0 <= t <= t1]

    def arm(self) -> None:
        assert self.command(400, 1.0) == 0, "arm refused"


def hover_climb(fidelity: Fidelity, seed: int) -> float:
    """Climb in 5 s of level attitude offboard at thrust 0.5 from a hover at 10 m, on HIL_STATE_QUATERNION
    (a physics row: the true hover thrust and drag; the estimate's wander would add ±0.1 m)."""
    h = Harness.make(fidelity, seed, spawn="air", params={"COM_OF_LOSS_T": 5.0})
    h.rt.schedule.set_interval(115, 20000.0)
    h.run(2.0)

    def feed(x: Harness) -> None:
        x.rt.autopilot.offer_attitude_target(AttitudeTarget(7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5),
                                             x.rt.time_us)

    feed(h)
    assert h.command(176, 1.0, 6.0, 0.0) == 0, "offboard refused"
    t0 = h.t
    h.run(5.0, feed)
    alt = [m.alt / 1000.0 for t, m in h.received if m.get_type() == "HIL_STATE_QUATERNION" and t >= t0 - 0.03]
    return float(alt[-1] - alt[0])


def _takeoff(h: Harness, alt_m: float) -> tuple[float, float]:
    """Arm and take off to alt_m; returns (arm time, liftoff… not used) and leaves the vehicle in Hold."""
    h.rt.params.set("MIS_TAKEOFF_ALT", alt_m)
    h.arm()
    t_arm = h.t
    assert h.command(22) == 0, "takeoff refused"
    return t_arm, alt_m


def takeoff_profile(fidelity: Fidelity, seed: int) -> dict[str, float]:
    """Takeoff to 5 m from the ground: start delay, 95 % time and overshoot, on HIL_STATE_QUATERNION (the
    true state, asked for at 50 Hz like a camera side-car does): PX4's controller flies its estimate, so
    its estimate shows the profile; the mock's flies the truth."""
    h = Harness.make(fidelity, seed)
    h.rt.schedule.set_interval(115, 20000.0)
    h.run(1.0)
    t_arm, alt = _takeoff(h, 5.0)
    h.run(15.0)
    pts = [(t - t_arm, m.alt / 1000.0) for t, m in h.received
           if m.get_type() == "HIL_STATE_QUATERNION" and t >= t_arm]
    z0 = statistics.median(z for t, z in pts if t < 0.2)
    start = next(t for t, z in pts if z - z0 > 0.1)
    t95 = next(t for t, z in pts if z - z0 >= 0.95 * alt)
    over = max(z - z0 for t, z in pts) - alt
    return {"takeoff_start_s": start, "takeoff_95_s": t95, "takeoff_overshoot_m": over}


def hold_and_rest(fidelity: Fidelity, seed: int, flights: int = 5) -> dict[str, float]:
    """Per flight: take off to 5 m, Hold 12 s (wander of the last two 5 s windows), land, rest 3 s."""
    xy, z, rest = [], [], []
    h = Harness.make(fidelity, seed)
    h.run(1.0)
    for _ in range(flights):
        _takeoff(h, 5.0)
        h.run_until(lambda x: x.rt.autopilot.mode.name == "HOLD", 30.0)
        h.run(2.0)
        for _w in range(2):
            t0 = h.t
            h.run(5.0)
            pts = [m for _, m in h.local(t0, h.t)]
            xs, ys, zs = [m.x for m in pts], [m.y for m in pts], [m.z for m in pts]
            xy.append(math.hypot(max(xs) - min(xs), max(ys) - min(ys)))
            z.append(max(zs) - min(zs))
        assert h.command(21) == 0
        h.run_until(lambda x: not x.rt.autopilot.armed, 40.0)
        h.run(3.0)
        rest.append(abs(h.local(h.t - 0.5)[-1][1].z))
    return {"hold_xy_wander_m": statistics.median(xy), "hold_z_wander_m": statistics.median(z),
            "rest_z_after_flight_m": statistics.median(rest)}


def land_profile(fidelity: Fidelity, seed: int) -> dict[str, float]:
    """Land from a 5 m hover: median descent speed 1.5–4 m up and 0.25–0.5 m up (true height above home)."""
    h = Harness.make(fidelity, seed, spawn="air", height_m=5.0 + 0.15)
    h.run(2.0)
    assert h.command(21) == 0
    samples: list[tuple[float, float]] = []

    def rec(x: Harness) -> None:
        st = x.rt.state
        samples.append((st.height_m - x.rt.scenario.vehicle.gear_height_m, st.velocity_ned_m_s[2]))

    h.run(20.0, rec)
    high = [v for hh, v in samples if 1.5 <= hh <= 4.0]
    low = [v for hh, v in samples if 0.25 <= hh <= 0.5]
    return {"land_speed_high_m_s": statistics.median(high), "land_speed_crawl_m_s": statistics.median(low)}


def streams(fidelity: Fidelity, seed: int) -> dict[str, float]:
    """Distinct message types and the main rates over 10 s on the ground, armed in Hold (a link with a GCS
    would add COMMAND_ACK etc.; counted here are the mock's own streams plus AUTOPILOT_VERSION,
    COMMAND_ACK and STATUSTEXT, which a MAVSDK client's connection always triggers)."""
    h = Harness.make(fidelity, seed)
    h.run(1.0)
    t0 = h.t
    h.run(10.0)
    msgs = [m for t, m in h.received if t >= t0]
    types = {m.get_type() for m in msgs} | {"AUTOPILOT_VERSION", "COMMAND_ACK", "STATUSTEXT"}
    out: dict[str, float] = {"stream_types": float(len(types))}
    for name in ("ATTITUDE", "ATTITUDE_QUATERNION", "HIGHRES_IMU", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"):
        out[f"rate_{name}_hz"] = sum(1 for m in msgs if m.get_type() == name) / 10.0
    return out


def measure(fidelity: Fidelity, seed: int) -> dict[str, float]:
    """Every row."""
    out = {"hover_climb_5s_m": hover_climb(fidelity, seed)}
    out.update(hold_and_rest(fidelity, seed))
    out.update(land_profile(fidelity, seed))
    out.update(takeoff_profile(fidelity, seed))
    out.update(streams(fidelity, seed))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fidelity", choices=[f.value for f in Fidelity], default="px4")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    fig = measure(Fidelity.parse(args.fidelity), args.seed)
    print(f"{'row':30s} {'mock':>9s}   {'PX4 SITL (SIH)':>14s}  within 20 %")
    ok = True
    for key, band in PX4.items():
        v = fig[key]
        good = within(v, band)
        ok &= good
        ref = f"{band[0]:g}" if band[0] == band[1] else f"{band[0]:g}–{band[1]:g}"
        print(f"{key:30s} {v:9.3f}   {ref:>14s}  {'yes' if good else 'NO'}")
    if args.json:
        args.json.write_text(json.dumps({"fidelity": args.fidelity, "seed": args.seed, "mock": fig,
                                         "px4": PX4}, indent=2) + "\n", encoding="utf-8")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
