"""Benchmark the vision estimator (ms per frame at 320×240, one core) and a camera-mode lockstep landing.

    python tools/bench_vision.py [--frames N] [--camera NAME ...] [--landing [SCENARIO ...]] [--passes N] [--json OUT]

Estimator: frames of a landing-like sequence (descent from 15 m to 0.5 m towards the marker, the attitude
coning at up to 20° while the yaw turns; with three spheres beside the path, and without) are rendered first,
then fed to ``Estimator.process`` — tracking, the ground fit, the marker and the obstacles — and only that call is timed
(wall clock and thread CPU time, median and p90). Targets (issue 4): ≤ 3 ms median. One core: OpenBLAS and
OpenCV are held to one thread and the process is pinned to one CPU where the OS allows it. The CPU time spent
in target.py (the marker's detection and its bearing's hold) is also timed, inside the same calls, so that the
rest of the pipeline (tracking, unprojection, the ground fit, the obstacles) is reported on its own: target
≤ 2 ms median.

Landing (--landing): camera-mode lockstep flights (renderer + estimator + law + vehicle model), one after the
other on the pinned core, of configs/scenarios/fig1/fig1-v1-x-5-h7.yaml or of the scenario files / directories
given; real-time factor = simulated s / wall s per flight, and over all of them. Target ≥ 5×.

Outputs (--outputs OUT.json, then --compare A.json B.json): what the estimator measures, frame by frame, so
that a change meant to make it faster can be shown to measure the same. Recorded: the benchmark sequences
above, and for each --landing scenario a "shadow" landing: the vehicle flown by the law on the ideal source
(so the path, hence every frame, does not depend on the estimator under test) while the camera source renders
and estimates alongside at the camera rate. Per frame: the target bearing, w, the obstacles (id, bearing,
ḋ/d) and where the bearing came from. --compare prints, per sequence, the largest differences (bearing in
degrees, w relative to |w|, obstacles) and the frames where one side has a value the other lacks, and the
marker detections of each.

Recorded camera-mode landings (--record-frames OUT.npz [--landing ...], then --replay-frames OUT.npz [--passes N]
[--outputs OUT.json]): the frames a camera-mode lockstep landing rendered, with the attitude and gyro samples
the estimator was given, are saved once (they depend on the estimator that flew, so two codes are compared on
one recording); the replay feeds them to a fresh estimator per pass and prints the thread CPU time per frame of
``Estimator.process`` (mean and median over frames of each frame's best of N passes: the renderer's work is not
in it, nor are the other jobs' on a shared machine), and with --outputs records the outputs per frame for
--compare. Default landing: fig1-v1-x-5-h7, issue 10's benchmark.

On a shared machine wall figures overstate (they include time waiting for the CPU); the CPU-time column does
less so, and ``--passes N`` adds the median of each frame's best of N runs (least disturbed by other jobs).
The machine is named in the output.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads

import argparse
import json
import math
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import describe

from offboard.camera_model import load_camera
from offboard.vision.attitude import AttitudeHistory
from offboard.vision.estimator import Estimator
from sitl_mock.camera_model import load_camera as load_mock_camera
from sitl_mock.geometry import Quat, quat_from_euler
from sitl_mock.render import Renderer, RenderSettings, Scene
from sitl_mock.vehicle import VehicleState
from sitl_mock.world import Sphere

SPHERES = (Sphere((-4.0, 2.5, -4.0), 1.0), Sphere((-1.5, -2.0, -2.5), 0.7), Sphere((-7.0, -1.0, -8.0), 1.2))
LANDING = Path(__file__).resolve().parent.parent / "configs/scenarios/fig1/fig1-v1-x-5-h7.yaml"


def _pin_one_core() -> str:
    cv2.setNumThreads(1)
    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
        return "pinned to one CPU"
    except (AttributeError, OSError):
        return "not pinned"


def sequence(camera: str, frames: int, spheres: bool = True
             ) -> tuple[list[npt.NDArray[np.uint8]], list[tuple[float, Quat]]]:
    """Rendered frames and their (time, attitude) along the benchmark path."""
    renderer = Renderer(load_mock_camera(camera), Scene((0.0, 0.0, 0.0), SPHERES if spheres else ()),
                        RenderSettings(marker_size_m=3.0))
    out, att = [], []
    for k in range(frames):
        t = k / 30.0
        f = k / max(1, frames - 1)
        h = 15.0 * (1.0 - f) + 0.5 * f
        pos = (-8.0 * (1.0 - f), 1.0 * (1.0 - f), -h)
        tilt = math.radians(20.0)
        q = quat_from_euler(tilt * math.sin(4.0 * t), tilt * math.cos(4.0 * t), 0.4 * t)
        state = VehicleState(t, pos, (0.0, 0.0, 0.0), q, (0.0, 0.0, 0.0), 0.0, False)
        out.append(renderer.render(state))
        att.append((t, q))
    return out, att


class _Timed:
    """Wraps a callable and adds the thread CPU time of its calls to ``spent_s``."""

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.fn = fn
        self.spent_s = 0.0

    def __call__(self, *args: Any) -> Any:
        c0 = time.thread_time()
        try:
            return self.fn(*args)
        finally:
            self.spent_s += time.thread_time() - c0


def bench_estimator(camera: str, frames: int, spheres: bool = True, passes: int = 1) -> dict[str, float]:
    """ms per frame (wall and CPU; median, p90) of Estimator.process over the sequence.

    With ``passes`` > 1 the sequence is run that many times by a fresh estimator (the same work each time:
    the pipeline is deterministic); the wall/CPU figures are over the first pass, and the ``best_*`` figures
    are medians over frames of each frame's fastest time over the passes — what the machine gives without
    the other jobs' interference, for comparisons on a shared machine. ``*_no_target_*``: the same CPU time
    less what the calls into target.py took (timed within each call)."""
    imgs, att = sequence(camera, frames, spheres)
    wall, cpu, rest = [], [], []
    best, best_cpu, best_rest = ([math.inf] * len(imgs) for _ in range(3))
    for n in range(max(1, passes)):
        est = Estimator(load_camera(camera))
        marker, target = _Timed(est._marker.detect), _Timed(est._target.update)
        est._marker.detect, est._target.update = marker, target  # type: ignore[method-assign,assignment]
        history = AttitudeHistory()
        for k, (img, (t, q)) in enumerate(zip(imgs, att, strict=True)):
            history.add(t, q)
            in_target = marker.spent_s + target.spent_s
            w0, c0 = time.perf_counter(), time.thread_time()
            est.process(img, t, history)
            c1, w1 = time.thread_time(), time.perf_counter()
            own = (c1 - c0 - (marker.spent_s + target.spent_s - in_target)) * 1e3
            best[k] = min(best[k], (w1 - w0) * 1e3)
            best_cpu[k] = min(best_cpu[k], (c1 - c0) * 1e3)
            best_rest[k] = min(best_rest[k], own)
            if n == 0:
                cpu.append((c1 - c0) * 1e3)
                wall.append((w1 - w0) * 1e3)
                rest.append(own)

    def p90(x: list[float]) -> float:
        return float(np.percentile(x, 90))

    return {"median_ms": statistics.median(wall), "p90_ms": p90(wall), "cpu_median_ms": statistics.median(cpu),
            "cpu_p90_ms": p90(cpu), "cpu_no_target_median_ms": statistics.median(rest),
            "cpu_no_target_p90_ms": p90(rest), "best_median_ms": statistics.median(best),
            "best_cpu_median_ms": statistics.median(best_cpu),
            "best_cpu_no_target_median_ms": statistics.median(best_rest)}


def bench_landing(path: Path) -> dict[str, float | bool | None]:
    """Real-time factor of one camera-mode lockstep landing."""
    from offboard.config import load_law
    from offboard.sim.camera_source import CAMERA_RATE_HZ, make_camera_source
    from offboard.sim.lockstep import SimConfig, fly
    from sitl_mock.scenario import load_scenario

    scenario = load_scenario(path)
    w0, c0 = time.perf_counter(), time.process_time()
    flight = fly(scenario, load_law("product"), make_camera_source,
                 SimConfig(measurement_rate_hz=CAMERA_RATE_HZ, record_every_s=None))
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    r = flight.result
    return {"sim_s": r.time_s, "wall_s": wall, "cpu_s": cpu, "real_time_factor": r.time_s / wall,
            "cpu_real_time_factor": r.time_s / cpu,
            "landed": r.landed, "touchdown_error_m": r.touchdown_error_m}


def _frame_record(meas: Any, diag: Any) -> dict[str, Any]:
    """One frame's outputs as JSON values (None where the estimator gave none)."""
    return {"t": meas.time_s, "bearing": None if meas.target_bearing_ned is None else list(meas.target_bearing_ned),
            "w": None if meas.w_ned_1_s is None else list(meas.w_ned_1_s),
            "obstacles": [[o.obstacle_id, *o.bearing_ned, o.ddot_over_d_1_s] for o in meas.obstacles],
            "source": str(diag.target_source)}


def outputs_sequence(camera: str, frames: int, spheres: bool) -> list[dict[str, Any]]:
    """The estimator's outputs on the benchmark sequence, frame by frame."""
    imgs, att = sequence(camera, frames, spheres)
    est = Estimator(load_camera(camera))
    history = AttitudeHistory()
    out = []
    for img, (t, q) in zip(imgs, att, strict=True):
        history.add(t, q)
        out.append(_frame_record(*est.process(img, t, history)))
    return out


def outputs_shadow_landing(path: Path) -> list[dict[str, Any]]:
    """The camera estimator's outputs along a landing flown on the ideal source (see the module's docstring)."""
    from offboard.config import load_law
    from offboard.sim.camera_source import CAMERA_RATE_HZ, make_camera_source
    from offboard.sim.lockstep import SimConfig, fly
    from offboard.sim.sweep import source_factory
    from sitl_mock.scenario import load_scenario

    make_ideal, _ = source_factory("ideal")
    out: list[dict[str, Any]] = []

    class Shadow:
        name = "shadow"

        def __init__(self, scenario: Any) -> None:
            self.camera = make_camera_source(scenario)
            self.ideal = make_ideal(scenario)

        def measure(self, state: Any, gyro: Any) -> Any:
            meas = self.camera.measure(state, gyro)
            out.append(_frame_record(meas, self.camera.last_diagnostics))
            return self.ideal.measure(state, gyro)

    fly(load_scenario(path), load_law("product"), Shadow, SimConfig(measurement_rate_hz=CAMERA_RATE_HZ,
                                                                     record_every_s=None))
    return out


def _record_landing(path: Path) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float64]]:
    """One camera-mode landing's frames (k×H×W) and, per frame, time, attitude q (w, x, y, z) and gyro (k×8)."""
    from offboard.config import load_law
    from offboard.sim.camera_source import CAMERA_RATE_HZ, make_camera_source
    from offboard.sim.lockstep import SimConfig, fly
    from sitl_mock.scenario import load_scenario

    frames: list[npt.NDArray[np.uint8]] = []
    samples: list[list[float]] = []

    class Recorder:
        name = "camera"

        def __init__(self, scenario: Any) -> None:
            self.source = make_camera_source(scenario)

        def measure(self, state: Any, gyro: Any) -> Any:
            src = self.source
            frame = src.renderer.render(state)
            frames.append(frame)
            samples.append([state.time_s, *state.attitude_q, *gyro])
            src.history.add(state.time_s, state.attitude_q, gyro)
            return src.estimator.process(frame, state.time_s, src.history)[0]

    fly(load_scenario(path), load_law("product"), Recorder, SimConfig(measurement_rate_hz=CAMERA_RATE_HZ,
                                                                     record_every_s=None))
    return np.stack(frames), np.array(samples, np.float64)


def record_frames(paths: list[Path], out: Path) -> None:
    """Fly each camera-mode landing and save, per frame, the image, its time and the attitude and gyro samples
    the camera source added to the estimator's history (one .npz, arrays named by landing number)."""
    arrays: dict[str, Any] = {}
    for n, path in enumerate(paths):
        frames, samples = _record_landing(path)
        arrays[f"frames_{n}"], arrays[f"samples_{n}"], arrays[f"path_{n}"] = frames, samples, np.array(str(path))
        print(f"recorded {path.name}: {len(frames)} frames", flush=True)
    save: Any = np.savez_compressed
    save(out, **arrays)


def replay_frames(recording: Path, passes: int) -> tuple[dict[str, list[dict[str, Any]]], list[str]]:
    """The estimator on recorded landings: outputs per frame (first pass) and a line of CPU figures each."""
    from offboard.sim.camera_source import make_camera_source
    from sitl_mock.scenario import load_scenario

    data = np.load(recording)
    outputs: dict[str, list[dict[str, Any]]] = {}
    lines = []
    n = 0
    while f"frames_{n}" in data:
        frames, samples, path = data[f"frames_{n}"], data[f"samples_{n}"], Path(str(data[f"path_{n}"]))
        best = [math.inf] * len(frames)
        for k in range(max(1, passes)):
            est = make_camera_source(load_scenario(path)).estimator
            history = AttitudeHistory()
            rec = []
            for i, (frame, row) in enumerate(zip(frames, samples.tolist(), strict=True)):
                t, q, g = row[0], (row[1], row[2], row[3], row[4]), (row[5], row[6], row[7])
                history.add(t, q, g)
                c0 = time.thread_time()
                meas, diag = est.process(frame, t, history)
                best[i] = min(best[i], (time.thread_time() - c0) * 1e3)
                if k == 0:
                    rec.append(_frame_record(meas, diag))
            if k == 0:
                outputs[f"recorded landing {path.name}"] = rec
        lines.append(f"recorded landing {path.name}: {len(frames)} frames, Estimator.process CPU per frame (best of "
                     f"{max(1, passes)} passes): mean {statistics.fmean(best):.3f} ms, median "
                     f"{statistics.median(best):.3f} ms, p90 {float(np.percentile(best, 90)):.3f} ms")
        n += 1
    return outputs, lines


def _angle_deg(a: list[float], b: list[float]) -> float:
    # atan2 of the cross and dot products: exact down to the last bits (acos of the dot loses them near 0).
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), float(np.dot(a, b))))


def compare(a: dict[str, list[dict[str, Any]]], b: dict[str, list[dict[str, Any]]]) -> int:
    """Print the differences between two --outputs files; 1 when their sequences do not match up."""
    status = 0
    for name in a:
        if name not in b or len(a[name]) != len(b[name]):
            print(f"{name}: not in both files with the same frames")
            status = 1
            continue
        bear, w_rel, w_abs, ob_b, ob_r = 0.0, 0.0, 0.0, 0.0, 0.0
        only: dict[str, int] = {"bearing": 0, "w": 0, "obstacle ids": 0, "source": 0}
        det = [0, 0]
        for fa, fb in zip(a[name], b[name], strict=True):
            det[0] += fa["source"] == "detected"
            det[1] += fb["source"] == "detected"
            only["source"] += fa["source"] != fb["source"]
            if (fa["bearing"] is None) != (fb["bearing"] is None):
                only["bearing"] += 1
            elif fa["bearing"] is not None:
                bear = max(bear, _angle_deg(fa["bearing"], fb["bearing"]))
            if (fa["w"] is None) != (fb["w"] is None):
                only["w"] += 1
            elif fa["w"] is not None:
                d = float(np.linalg.norm(np.subtract(fa["w"], fb["w"])))
                w_abs = max(w_abs, d)
                w_rel = max(w_rel, d / max(1e-3, float(np.linalg.norm(fa["w"]))))
            oa = {o[0]: o for o in fa["obstacles"]}
            ob = {o[0]: o for o in fb["obstacles"]}
            if oa.keys() != ob.keys():
                only["obstacle ids"] += 1
            for k in oa.keys() & ob.keys():
                ob_b = max(ob_b, _angle_deg(oa[k][1:4], ob[k][1:4]))
                ob_r = max(ob_r, abs(oa[k][4] - ob[k][4]))
        mism = ", ".join(f"{k} {v}" for k, v in only.items() if v) or "none"
        print(f"{name}: {len(a[name])} frames; max differences: bearing {bear:.2e} deg, w {w_abs:.2e} 1/s "
              f"({100 * w_rel:.2e} % of |w|), obstacle bearing {ob_b:.2e} deg, ddot/d {ob_r:.2e} 1/s; frames "
              f"where they differ in what is given: {mism}; detections {det[0]} vs {det[1]}")
    return status


def main(argv: list[str] | None = None) -> int:
    """CLI entry point."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--camera", action="append", help="camera file(s) (default: pinhole-320 and fisheye-320)")
    ap.add_argument("--landing", nargs="*", type=Path, default=None, metavar="SCENARIO",
                    help="also time camera-mode lockstep landings (default: fig1-v1-x-5-h7)")
    ap.add_argument("--passes", type=int, default=1,
                    help="run each sequence N times and also report the median of per-frame best times")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--outputs", type=Path, metavar="OUT",
                    help="record the estimator's outputs per frame (benchmark sequences and shadow landings)")
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("A", "B"), help="compare two --outputs files")
    ap.add_argument("--record-frames", type=Path, metavar="OUT.npz",
                    help="fly the --landing camera-mode landings (default fig1-v1-x-5-h7) and save their frames")
    ap.add_argument("--replay-frames", type=Path, metavar="IN.npz",
                    help="time the estimator on recorded frames (with --outputs: record its outputs too)")
    args = ap.parse_args(argv)
    if args.compare is not None:
        a, b = (json.loads(p.read_text(encoding="utf-8")) for p in args.compare)
        return compare(a, b)
    if args.record_frames is not None:
        _pin_one_core()
        from sitl_mock.scenario import scenario_files

        record_frames(scenario_files(args.landing) if args.landing else [LANDING], args.record_frames)
        return 0
    if args.replay_frames is not None:
        pin = _pin_one_core()
        print(f"machine: {describe()} ({pin}, load average {os.getloadavg()[0]:.2f})")
        outputs, lines = replay_frames(args.replay_frames, args.passes)
        print("\n".join(lines))
        if args.outputs is not None:
            args.outputs.write_text(json.dumps(outputs) + "\n", encoding="utf-8")
        return 0
    if args.outputs is not None:
        _pin_one_core()
        from sitl_mock.scenario import scenario_files

        rec: dict[str, list[dict[str, Any]]] = {}
        for cam in args.camera or ["pinhole-320", "fisheye-320"]:
            for spheres in (True, False):
                rec[f"{cam}, {'3 spheres' if spheres else 'no obstacles'}"] = outputs_sequence(cam, args.frames,
                                                                                              spheres)
        for path in scenario_files(args.landing) if args.landing else []:
            rec[f"shadow landing {path.name}"] = outputs_shadow_landing(path)
        args.outputs.write_text(json.dumps(rec) + "\n", encoding="utf-8")
        return 0
    pin = _pin_one_core()
    print(f"machine: {describe()} ({pin}, load average {os.getloadavg()[0]:.2f})")
    report: dict[str, object] = {"machine": describe()}
    for cam in args.camera or ["pinhole-320", "fisheye-320"]:
        for spheres in (True, False):
            r = bench_estimator(cam, args.frames, spheres, args.passes)
            label = f"{cam}, {'3 spheres' if spheres else 'no obstacles'}"
            report[label] = r
            best = (f"; best of {args.passes}: median {r['best_median_ms']:.2f} ms wall, {r['best_cpu_median_ms']:.2f} "
                    f"ms CPU, {r['best_cpu_no_target_median_ms']:.2f} ms CPU without target.py"
                    if args.passes > 1 else "")
            print(f"estimator {label:28s} {args.frames} frames: median {r['median_ms']:.2f} ms, p90 {r['p90_ms']:.2f} "
                  f"ms (CPU: median {r['cpu_median_ms']:.2f} ms, p90 {r['cpu_p90_ms']:.2f} ms; without target.py: "
                  f"median {r['cpu_no_target_median_ms']:.2f} ms, p90 {r['cpu_no_target_p90_ms']:.2f} ms{best})  "
                  f"targets <= 3 ms, <= 2 ms without target.py")
    if args.landing is not None:
        from sitl_mock.scenario import scenario_files

        paths = scenario_files(args.landing) if args.landing else [LANDING]
        flights = []
        for path in paths:
            r2 = bench_landing(path)
            flights.append(r2)
            print(f"camera landing {path.name}: {r2['sim_s']:.1f} s simulated in {r2['wall_s']:.1f} s wall: "
                  f"{r2['real_time_factor']:.1f}x real time (CPU: {r2['cpu_real_time_factor']:.1f}x), "
                  f"landed={r2['landed']}, error {r2['touchdown_error_m']} m  target >= 5x")
        sim = sum(float(f["sim_s"] or 0.0) for f in flights)
        wall = sum(float(f["wall_s"] or 0.0) for f in flights)
        factors = sorted(float(f["real_time_factor"] or 0.0) for f in flights)
        report["landing"] = {"flights": flights, "total_real_time_factor": sim / wall,
                             "min_real_time_factor": factors[0]}
        if len(flights) > 1:
            print(f"camera landings: {len(flights)} flights, {sim:.0f} s simulated in {wall:.0f} s wall: "
                  f"{sim / wall:.1f}x real time overall, slowest flight {factors[0]:.1f}x, median "
                  f"{statistics.median(factors):.1f}x  target >= 5x")
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
