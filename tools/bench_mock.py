"""Benchmark of sitl_mock: CPU use at 1×, physics-tick lateness, and the largest speed factor that holds.

    python tools/bench_mock.py [--cpu-seconds 20] [--speeds 1,2,5,10,15,20,30] [--speed-seconds 6] [--json OUT]

Each measurement runs the mock in a child process (this file with ``--child``), so the child's CPU time is
the mock's alone; the parent is the client: a MAVSDK 4.x instance that connects out to the mock, reads
telemetry and flies offboard attitude (MAVSDK re-sends the setpoint at 20 Hz), as the real client does.

Reported:
- cpu_percent_of_one_core at 1× with every default stream on (configs/mock.yaml), over the measured window;
- tick lateness p50/p99/max (ms): wall time between when a physics tick was due and when it began, over
  all ticks (one stall of S ms makes S/4 ms-ticks late, so a single platform stall dominates p99) and over
  wake-ups only (the first tick of each batch), next to the platform's own timer overshoot measured by a
  probe thread in the same window, and to an empty asyncio loop on the same 4 ms grid measured just before;
- per speed: whether MAVSDK stayed connected, the achieved physics and ATTITUDE rates per simulated second
  against their targets, clock slips, and lateness; the largest speed where all hold (rates within 5 %,
  no slips, MAVSDK connected throughout). Whether offboard survived is shown apart: MAVSDK re-sends the
  setpoint every 50 ms of *wall* time, i.e. every 0.05·speed s of mock time, so at high speed factors a
  scheduler stall trips COM_OF_LOSS_T (raise it with --param for fast runs). Figures depend on the
  machine and on what else runs on it; the output names the machine and its timer jitter.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
WARMUP_S = 2.0  # wall seconds before measuring: MAVSDK connects and offboard starts


def _percentile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    s = sorted(values)
    k = min(len(s) - 1, max(0, round(q / 100.0 * (len(s) - 1))))
    return s[k]


async def _child(speed: float, seconds: float) -> None:
    sys.path.insert(0, str(REPO))
    from sitl_mock.cli import default_scenario
    from sitl_mock.runtime import MockRuntime

    rt = MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=speed, spawn="air")
    await rt.start()
    print(json.dumps({"port": rt.port}), flush=True)
    await asyncio.sleep(WARMUP_S)
    rt.stats.lateness_s.clear()
    rt.stats.wake_lateness_s.clear()
    sent0 = dict(rt.stats.sent_by_name)
    ticks0, slips0, sim0 = rt.stats.ticks, rt.stats.clock_slips, rt.time_us
    cpu0, wall0 = time.process_time(), time.monotonic()
    await asyncio.sleep(seconds)
    cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
    sim_s = (rt.time_us - sim0) / 1e6
    late = list(rt.stats.lateness_s)
    wake = list(rt.stats.wake_lateness_s)
    sent = {k: v - sent0.get(k, 0) for k, v in rt.stats.sent_by_name.items()}
    out = {
        "speed": speed,
        "wall_s": wall,
        "sim_s": sim_s,
        "cpu_s": cpu,
        "cpu_percent_of_one_core": 100.0 * cpu / wall,
        "physics_hz_per_sim_s": (rt.stats.ticks - ticks0) / sim_s if sim_s > 0 else 0.0,
        "physics_hz_target": rt.config.physics_rate_hz,
        "attitude_hz_per_sim_s": sent.get("ATTITUDE", 0) / sim_s if sim_s > 0 else 0.0,
        "attitude_hz_target": rt.config.telemetry_rates_hz.get("ATTITUDE", 0.0),
        "messages_per_wall_s": sum(sent.values()) / wall,
        "clock_slips": rt.stats.clock_slips - slips0,
        "lateness_ms_p50": 1e3 * _percentile(late, 50),
        "lateness_ms_p99": 1e3 * _percentile(late, 99),
        "lateness_ms_max": 1e3 * max(late) if late else float("nan"),
        "wake_lateness_ms_p50": 1e3 * _percentile(wake, 50),
        "wake_lateness_ms_p99": 1e3 * _percentile(wake, 99),
        "mode_at_end": rt.autopilot.mode.name,
        "offboard_failsafes": sum(1 for e in rt.autopilot.mode_log if e.reason == "offboard lost"),
    }
    await rt.stop()
    print(json.dumps(out), flush=True)


async def _client(port: int, seconds: float) -> dict[str, Any]:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    disconnects = 0
    checks = 0
    try:
        await mavsdk.add_any_connection(f"udpout://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=5.0)
        if system is None:
            return {"connected": False, "disconnect_samples": 0, "checks": 0}
        offboard, tel = OffboardAsync(system), TelemetryAsync(system)
        await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.5))
        await offboard.start()
        end = time.monotonic() + WARMUP_S + seconds
        while time.monotonic() < end:
            checks += 1
            if not await system.is_connected():
                disconnects += 1
            await tel.attitude_quaternion()
            await asyncio.sleep(0.1)
        return {"connected": disconnects == 0, "disconnect_samples": disconnects, "checks": checks}
    finally:
        mavsdk.destroy()


class _JitterProbe(threading.Thread):
    """Measures the platform's timer wake-up lateness (time.sleep(4 ms) overshoot) while the mock runs, so
    the mock's tick lateness can be read against what any process on this machine saw at the same time."""

    def __init__(self, start_after_s: float, seconds: float) -> None:
        super().__init__(daemon=True)
        self._start_after_s, self._seconds = start_after_s, seconds
        self.overshoot_s: list[float] = []

    def run(self) -> None:
        time.sleep(self._start_after_s)
        end = time.monotonic() + self._seconds
        while time.monotonic() < end:
            t = time.monotonic()
            time.sleep(0.004)
            self.overshoot_s.append(time.monotonic() - t - 0.004)


def run_one(speed: float, seconds: float) -> dict[str, Any]:
    """One child mock at ``speed`` with a MAVSDK client for ``seconds`` of measured wall time."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, __file__, "--child", str(speed), str(seconds)], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    try:
        assert proc.stdout is not None
        port = json.loads(proc.stdout.readline())["port"]
        probe = _JitterProbe(WARMUP_S, seconds)
        probe.start()
        client = asyncio.run(asyncio.wait_for(_client(port, seconds), timeout=WARMUP_S + seconds + 20.0))
        probe.join(timeout=seconds + 5.0)
        line = proc.stdout.readline()
        proc.wait(timeout=20.0)
        result: dict[str, Any] = json.loads(line)
        result.update(client)
        result["platform_overshoot_ms_p50"] = 1e3 * _percentile(probe.overshoot_s, 50)
        result["platform_overshoot_ms_p99"] = 1e3 * _percentile(probe.overshoot_s, 99)
        result["platform_overshoot_ms_max"] = 1e3 * max(probe.overshoot_s, default=float("nan"))
        return result
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5.0)


def holds(r: dict[str, Any]) -> bool:
    """The loop kept its rates (within 5 %, no clock slips) and MAVSDK its link at this speed."""
    return bool(r["connected"] and r["clock_slips"] == 0
                and r["physics_hz_per_sim_s"] >= 0.95 * r["physics_hz_target"]
                and r["attitude_hz_per_sim_s"] >= 0.95 * r["attitude_hz_target"])


def asyncio_grid_lateness_ms(seconds: float = 5.0, period_s: float = 0.004) -> tuple[float, float, float]:
    """An empty asyncio loop waking on the physics tick's grid, as the mock's loop does but with no work:
    (p50, p99, max) lateness, the floor for the mock's wake-up lateness on this machine at this moment."""

    async def run() -> list[float]:
        late = []
        t0 = time.monotonic()
        k = 1
        while time.monotonic() - t0 < seconds:
            due = t0 + k * period_s
            await asyncio.sleep(max(0.0, due - time.monotonic()))
            late.append(time.monotonic() - due)
            k += 1
        return late

    late = asyncio.run(run())
    return 1e3 * _percentile(late, 50), 1e3 * _percentile(late, 99), 1e3 * max(late)


def sleep_overshoot_ms(n: int = 1000, period_s: float = 0.004) -> tuple[float, float]:
    """The platform's own timer jitter (p50, p99 of time.sleep overshoot): the floor under tick lateness."""
    over = []
    for _ in range(n):
        t = time.monotonic()
        time.sleep(period_s)
        over.append(time.monotonic() - t - period_s)
    return 1e3 * _percentile(over, 50), 1e3 * _percentile(over, 99)


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, load {os.getloadavg()[0]:.2f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--child", nargs=2, metavar=("SPEED", "SECONDS"), help=argparse.SUPPRESS)
    ap.add_argument("--cpu-seconds", type=float, default=20.0)
    ap.add_argument("--speeds", default="1,2,5,10,15,20,30")
    ap.add_argument("--speed-seconds", type=float, default=6.0)
    ap.add_argument("--json", type=Path, help="also write all figures here")
    args = ap.parse_args(argv)
    if args.child:
        asyncio.run(_child(float(args.child[0]), float(args.child[1])))
        return 0
    print(f"machine: {machine()}")
    j50, j99 = sleep_overshoot_ms()
    print(f"platform timer: time.sleep(4 ms) overshoot p50 {j50:.2f} ms, p99 {j99:.2f} ms")
    a50, a99, amax = asyncio_grid_lateness_ms()
    print(f"empty asyncio loop on the 4 ms tick grid (5 s): lateness p50 {a50:.2f} ms, p99 {a99:.2f} ms, "
          f"max {amax:.2f} ms")
    cpu = run_one(1.0, args.cpu_seconds)
    print(f"1x, all default streams, MAVSDK offboard client: mock CPU {cpu['cpu_percent_of_one_core']:.1f} % "
          f"of one core over {cpu['wall_s']:.0f} s; tick lateness p50 {cpu['lateness_ms_p50']:.2f} ms, "
          f"p99 {cpu['lateness_ms_p99']:.2f} ms, max {cpu['lateness_ms_max']:.2f} ms (wake-ups only: p50 "
          f"{cpu['wake_lateness_ms_p50']:.2f} ms, p99 {cpu['wake_lateness_ms_p99']:.2f} ms); "
          f"{cpu['messages_per_wall_s']:.0f} msg/s; platform timer overshoot in the same window p50 "
          f"{cpu['platform_overshoot_ms_p50']:.2f} ms, p99 {cpu['platform_overshoot_ms_p99']:.2f} ms, "
          f"max {cpu['platform_overshoot_ms_max']:.2f} ms")
    sweep = []
    for s in (float(x) for x in args.speeds.split(",")):
        r = run_one(s, args.speed_seconds)
        sweep.append(r)
        print(f"speed {s:5.1f}x: holds={holds(r)!s:5} connected={r['connected']!s:5} "
              f"physics {r['physics_hz_per_sim_s']:.0f}/{r['physics_hz_target']:.0f} Hz, "
              f"ATTITUDE {r['attitude_hz_per_sim_s']:.0f}/{r['attitude_hz_target']:.0f} Hz (sim), "
              f"slips {r['clock_slips']}, CPU {r['cpu_percent_of_one_core']:.0f} %, "
              f"lateness p99 {r['lateness_ms_p99']:.2f} ms (platform {r['platform_overshoot_ms_p99']:.2f}); "
              f"offboard kept: "
              f"{r['offboard_failsafes'] == 0 and r['mode_at_end'] == 'OFFBOARD'}")
    ok = [r["speed"] for r in sweep if holds(r)]
    # The largest speed below which every tried speed held.
    largest = 0.0
    for r in sweep:
        if not holds(r):
            break
        largest = r["speed"]
    print(f"largest speed factor that holds (all slower ones too): {largest:g}x; holding: {ok}")
    if args.json:
        args.json.write_text(json.dumps({"machine": machine(), "sleep_overshoot_ms": [j50, j99],
                                         "empty_asyncio_grid_lateness_ms": [a50, a99, amax],
                                         "cpu_1x": cpu, "sweep": sweep,
                                         "largest_speed": largest}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
