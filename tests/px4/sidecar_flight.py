"""A hover over the pad on a real PX4 SITL with the camera side-car: what the test asserts and
tools/px4_sidecar_check.py prints.

MAVSDK arms PX4 and takes off to MIS_TAKEOFF_ALT (2.5 m above home); the side-car (in-process, on PX4's SIH
display link) streams frames to ``offboard.camera_io``'s UDP source; during the hover each frame's stamp, its
arrival on the host's monotonic clock (PX4's boot clock in the nolockstep build) and the ArUco marker's centre
are recorded next to where PX4's own reported position and attitude put the pad in the image. Then Land, and the
side-car's landing result.

PX4's reported position is its global position estimate (MAVSDK ``position``: GLOBAL_POSITION_INT's lat/lon and
AMSL ``alt``) relative to the same estimate at rest on the ground before arming (where the side-car's world has
home), with its attitude estimate (ATTITUDE_QUATERNION). Not GLOBAL_POSITION_INT's ``relative_alt``: that is
``alt`` minus home's altitude, and PX4 moves home's altitude in flight (commander's HomePosition::update, for
120 s after takeoff, by the GNSS/baro offset once it exceeds 1 m), which on SIH made ``relative_alt`` step by
1.1-2.6 m either way, for 0.2 s to several seconds, in 6 of 8 hovers, while ``alt`` and the truth stayed smooth
(measured: 2.15 m -> 3.23 m -> 2.14 m; the pad predicted 70 px off, at 1.3 m instead of 2.6 m). ``alt`` about
its resting value was -0.09 to +0.11 m from the truth over three hovers (docs/px4-sitl.md).
"""

from __future__ import annotations

import asyncio
import math
import statistics
import time
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import FlightMode, LandedState

from offboard.camera_io import UdpFrameSource
from sitl_mock.camera_model import CameraModel, rotation_matrix
from sitl_mock.geodesy import GeoOrigin
from sitl_mock.result import LandingResult
from sitl_mock.scenario import Scenario, parse_scenario
from sitl_mock.sidecar import CameraSidecar
from sitl_mock.truth import predict
from sitl_mock.vehicle import VehicleState
from tests.mavsdk_util import eventually
from tests.px4.sitl import Px4Sitl

PAD_NORTH_M, PAD_EAST_M = 1.0, 0.5  # the pad's offset from home (the vehicle's start)


def pad_scenario() -> Scenario:
    """Home at the origin, the 0.5 m marker 1 m north and 0.5 m east of it, the pinhole camera."""
    return parse_scenario({
        "name": "px4-hover-over-pad",
        "vehicle": {"position_ned_m": [0.0, 0.0, -2.5]},
        "target": {"position_ned_m": [PAD_NORTH_M, PAD_EAST_M, 0.0]},
        "camera": {"file": "pinhole-320", "render": {"marker_size_m": 0.5}},
    }, "(px4 side-car check)")


@dataclass
class HoverNumbers:
    """What a hover measured. Times in s; pixels in px."""

    frames: int = 0
    wall_s: float = 0.0
    stamp_steps_s: list[float] = field(default_factory=list)
    latency_s: list[float] = field(default_factory=list)  # arrival (host monotonic) − stamp
    marker_px: list[tuple[float, float]] = field(default_factory=list)
    predicted_px: list[tuple[float, float]] = field(default_factory=list)  # from PX4's reported state
    hil_rate_hz: float = 0.0
    hil_interval_accepted: bool = False  # PX4 ACKed SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, 20000 µs)
    clock_offset_ms: float | None = None
    state_source: str = ""
    ready_to_first_frame_s: float = 0.0
    discovery_s: float = 0.0  # MAVSDK add_any_connection → first_autopilot
    health_s: float = 0.0  # side-car start → MAVSDK health all OK (PX4 already "Ready for takeoff")
    results: list[LandingResult] = field(default_factory=list)
    extrapolation_s: list[float] = field(default_factory=list)
    # Per detection: PX4's relative_alt minus (alt − the resting alt) (m); non-zero where PX4 has moved home's
    # altitude (or re-took home at arming elsewhere than the resting estimate). Reported, not judged.
    home_shift_m: list[float] = field(default_factory=list)
    # Per detection: where the side-car's own newest state (SIH's truth, carried to the frame's stamp) puts the
    # pad: the frame was drawn from that state up to a sample or two earlier, so this checks the rendering chain
    # (state -> renderer -> datagrams -> detection) apart from the EKF's error.
    truth_px: list[tuple[float, float]] = field(default_factory=list)


@dataclass(frozen=True)
class RestingFix:
    """PX4's global position estimate at rest on the ground before arming: the origin of its reported state."""

    latitude_deg: float
    longitude_deg: float
    absolute_altitude_m: float


def marker_centre(pixels: np.ndarray) -> tuple[float, float] | None:
    """The DICT_4X4_50 marker's centre in a frame (px), None when not found."""
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50),
                                  cv2.aruco.DetectorParameters())
    corners, ids, _ = det.detectMarkers(pixels)
    if ids is None or len(ids) == 0:
        return None
    c = corners[0].reshape(4, 2).mean(axis=0)
    return float(c[0]), float(c[1])


def project_point(cam: CameraModel, state: VehicleState, point_ned_m: tuple[float, float, float]
                  ) -> tuple[float, float] | None:
    """The pixel a NED point is seen at from ``state`` (None when out of the image)."""
    rel = np.asarray(point_ned_m, float) - np.asarray(state.position_ned_m, float)
    cam_pt = rel @ rotation_matrix(state.attitude_q) @ cam.body_from_camera  # (R_nb R_bc)ᵀ rel
    px, ok = cam.project(cam_pt[None, :])
    return (float(px[0][0]), float(px[0][1])) if bool(ok[0]) else None


REST_SAMPLES = 10  # position estimates averaged at rest (one every REST_POLL_S)
REST_POLL_S = 0.05


async def resting_fix(tel: Any) -> RestingFix:
    """PX4's global position estimate on the ground (the median of REST_SAMPLES, REST_POLL_S apart)."""
    fixes = []
    for _ in range(REST_SAMPLES):
        fixes.append(await tel.position())
        await asyncio.sleep(REST_POLL_S)
    return RestingFix(statistics.median(p.latitude_deg for p in fixes),
                      statistics.median(p.longitude_deg for p in fixes),
                      statistics.median(p.absolute_altitude_m for p in fixes))


async def reported_state(tel: Any, scenario: Scenario, rest: RestingFix) -> tuple[VehicleState, float]:
    """Where PX4 says the camera is, in the scenario frame (its global position estimate about ``rest``, where the
    side-car's world has home, and its attitude estimate), and how far PX4's ``relative_alt`` is from that
    height (m; see the module doc)."""
    pos, q = await tel.position(), await tel.attitude_quaternion()
    origin = GeoOrigin(rest.latitude_deg, rest.longitude_deg, 0.0)
    n, e, _ = origin.to_local(pos.latitude_deg, pos.longitude_deg, 0.0)
    height_m = pos.absolute_altitude_m - rest.absolute_altitude_m
    gear = scenario.vehicle.gear_height_m
    state = VehicleState(0.0, (n, e, -gear - height_m), (0.0, 0.0, 0.0), (q.w, q.x, q.y, q.z), (0.0, 0.0, 0.0),
                         0.0, False)
    return state, pos.relative_altitude_m - height_m


async def hover_over_pad(px4: Px4Sitl, hover_s: float = 4.0, land: bool = True) -> HoverNumbers:
    """Fly the hover (module doc) and return the numbers; everything it starts is stopped on return."""
    scenario = pad_scenario()
    out = HoverNumbers()
    source = UdpFrameSource("127.0.0.1", 0)
    await source.start()
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    sidecar = CameraSidecar(scenario, px4.sidecar_url, ("127.0.0.1", source.local_port), give_up_s=30.0)
    try:
        t_start = time.monotonic()
        await sidecar.start()
        t_connect = time.monotonic()
        await mavsdk.add_any_connection(px4.mavsdk_url)
        system = await mavsdk.first_autopilot(timeout_s=10.0)
        assert system is not None, "MAVSDK found no autopilot"
        out.discovery_s = time.monotonic() - t_connect
        tel, action = TelemetryAsync(system), ActionAsync(system)
        first = await source.read(10.0)
        assert first is not None, f"no frame from the side-car within 10 s: {sidecar.stats}"
        out.ready_to_first_frame_s = time.monotonic() - t_start
        await eventually(tel.health, lambda h: h.is_home_position_ok and h.is_local_position_ok
                         and h.is_global_position_ok and h.is_armable, 30.0, "health all ok")
        out.health_s = time.monotonic() - t_start
        rest = await resting_fix(tel)
        await action.arm()
        await action.takeoff()
        await eventually(tel.position_velocity_ned, lambda p: -p.position.down_m > 1.5, 30.0, "climb")
        await eventually(tel.flight_mode, lambda m: FlightMode(m) is FlightMode.HOLD, 30.0, "Hold after takeoff")
        await asyncio.sleep(3.0)  # let the climb settle into the hover
        hil0, t0 = sidecar.reconstructor.stats.states_hil, time.monotonic()
        last_stamp = None
        while time.monotonic() - t0 < hover_s:
            frame = await source.read(1.0)
            if frame is None:
                continue
            now = time.monotonic()
            out.frames += 1
            out.latency_s.append(now - frame.timestamp_s)
            if last_stamp is not None:
                out.stamp_steps_s.append(frame.timestamp_s - last_stamp)
            last_stamp = frame.timestamp_s
            if out.frames % 10 == 1:  # a marker detection and a MAVSDK read every 10th frame
                centre = marker_centre(frame.pixels)
                if centre is not None:
                    state, home_shift_m = await reported_state(tel, scenario, rest)
                    px = project_point(sidecar.renderer.camera, state, scenario.target_ned_m)
                    latest = sidecar.latest
                    truth = (None if latest is None else
                             project_point(sidecar.renderer.camera, predict(latest, frame.timestamp_s),
                                           scenario.target_ned_m))
                    if px is not None and truth is not None:
                        out.marker_px.append(centre)
                        out.predicted_px.append(px)
                        out.home_shift_m.append(home_shift_m)
                        out.truth_px.append(truth)
        out.wall_s = time.monotonic() - t0
        out.hil_rate_hz = (sidecar.reconstructor.stats.states_hil - hil0) / out.wall_s
        off = sidecar.reconstructor.clock.offset_us
        out.clock_offset_ms = None if off is None else off / 1000.0
        out.state_source = sidecar.reconstructor.source
        out.hil_interval_accepted = 115 in sidecar.requests.accepted
        out.extrapolation_s = list(sidecar.stats.extrapolation_s)
        if land:
            await action.land()
            await eventually(tel.landed_state, lambda s: LandedState(s) is LandedState.ON_GROUND, 40.0, "landed")
            deadline = time.monotonic() + 10.0
            while not sidecar.results and time.monotonic() < deadline:
                await asyncio.sleep(0.1)
        out.results = list(sidecar.results)
    finally:
        await sidecar.stop()
        mavsdk.destroy()
        source.close()
    return out


def summary(n: HoverNumbers) -> dict[str, Any]:
    """The numbers as a JSON-ready dict (medians and percentiles)."""
    def pct(xs: list[float], q: float) -> float:
        return float(np.percentile(xs, q)) if xs else math.nan
    err = [math.hypot(m[0] - p[0], m[1] - p[1]) for m, p in zip(n.marker_px, n.predicted_px, strict=True)]
    terr = [math.hypot(m[0] - p[0], m[1] - p[1]) for m, p in zip(n.marker_px, n.truth_px, strict=True)]
    return {
        "frames": n.frames, "frame_rate_hz": n.frames / n.wall_s if n.wall_s else None,
        "stamp_step_ms": {"min": 1e3 * min(n.stamp_steps_s), "median": 1e3 * pct(n.stamp_steps_s, 50),
                          "max": 1e3 * max(n.stamp_steps_s)} if n.stamp_steps_s else None,
        "latency_ms": {"p50": 1e3 * pct(n.latency_s, 50), "p95": 1e3 * pct(n.latency_s, 95),
                       "max": 1e3 * max(n.latency_s)} if n.latency_s else None,
        "extrapolation_ms": {"p50": 1e3 * pct(n.extrapolation_s, 50),
                             "p95": 1e3 * pct(n.extrapolation_s, 95)} if n.extrapolation_s else None,
        "hil_state_rate_hz": n.hil_rate_hz, "hil_interval_accepted": n.hil_interval_accepted,
        "clock_offset_ms": n.clock_offset_ms, "state_source": n.state_source,
        "start_to_first_frame_s": n.ready_to_first_frame_s, "mavsdk_discovery_s": n.discovery_s,
        "start_to_health_ok_s": n.health_s,
        "marker_px": n.marker_px[:3], "predicted_px": n.predicted_px[:3],
        "marker_vs_reported_px": {"median": pct(err, 50) if err else None, "max": max(err) if err else None,
                                  "all": [round(x, 1) for x in err]},
        "marker_vs_truth_px": {"median": pct(terr, 50), "max": max(terr)} if terr else None,
        "relative_alt_minus_reported_height_m": {"min": min(n.home_shift_m), "max": max(n.home_shift_m)}
        if n.home_shift_m else None,
        "results": [r.to_json() for r in n.results],
    }
