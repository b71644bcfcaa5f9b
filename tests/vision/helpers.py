"""Rendered test sequences: the mock's renderer (tests may import both packages) driven along known motions,
with the truth kept beside the frames so the estimator can be held against it."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from offboard.camera_model import load_camera
from offboard.measurements import Measurements
from offboard.vision.attitude import AttitudeHistory
from offboard.vision.estimator import Diagnostics, Estimator, EstimatorConfig
from sitl_mock.camera_model import load_camera as load_mock_camera
from sitl_mock.geometry import quat_from_euler
from sitl_mock.render import Renderer, RenderSettings, Scene, ScenePad
from sitl_mock.vehicle import VehicleState
from sitl_mock.world import Sphere

FRAME_DT_S = 1.0 / 30.0


@dataclass(frozen=True)
class Step:
    """One frame's truth and what the estimator made of it."""

    state: VehicleState
    measurements: Measurements
    diagnostics: Diagnostics

    @property
    def w_true(self) -> np.ndarray:
        return np.array(self.state.velocity_ned_m_s) / self.state.height_m


Attitude = Callable[[float], tuple[float, float, float]]  # time → (roll, pitch, yaw) rad


def tilted_rotating(max_tilt_deg: float = 30.0, yaw_rate_deg_s: float = 40.0, period_s: float = 1.5) -> Attitude:
    """A coning motion: roll and pitch of max_tilt in quadrature (so the tilt stays at about max_tilt while
    its direction turns once per period), plus a steady yaw — rotation the estimator must remove (body rates
    about 2 rad/s for 30° at 1.5 s)."""
    a = math.radians(max_tilt_deg)

    def att(t: float) -> tuple[float, float, float]:
        ph = 2.0 * math.pi * t / period_s
        return (a * math.sin(ph), a * math.cos(ph), math.radians(yaw_rate_deg_s) * t)

    return att


def level(t: float) -> tuple[float, float, float]:
    return (0.0, 0.0, 0.0)


def fly_straight(camera: str, start_ned_m: tuple[float, float, float], velocity_ned_m_s: tuple[float, float, float],
                 frames: int, attitude: Attitude = level, target_ned_m: tuple[float, float, float] = (50.0, 50.0, 0.0),
                 obstacles: tuple[Sphere, ...] = (), settings: RenderSettings | None = None,
                 config: EstimatorConfig | None = None, frame_dt_s: float = FRAME_DT_S,
                 frame_filter: Callable[[int, np.ndarray], np.ndarray] | None = None,
                 stamp: Callable[[int, float], float] | None = None, pads: tuple[ScenePad, ...] = ()
                 ) -> list[Step]:
    """Render ``frames`` frames along a straight constant-velocity path and run the estimator on them.

    ``frame_filter(k, frame)`` may replace a frame; ``stamp(k, t)`` the timestamp the estimator and the
    attitude history see (to fake a gap in the stream); ``pads`` printed pads (else the settings' marker)."""
    renderer = Renderer(load_mock_camera(camera), Scene(target_ned_m, obstacles, pads), settings or RenderSettings())
    est = Estimator(load_camera(camera), config)
    history = AttitudeHistory()
    p0, v = np.array(start_ned_m), np.array(velocity_ned_m_s)
    out = []
    for k in range(frames):
        t = k * frame_dt_s
        q = quat_from_euler(*attitude(t))
        pos = p0 + v * t
        state = VehicleState(t, (float(pos[0]), float(pos[1]), float(pos[2])),
                             (float(v[0]), float(v[1]), float(v[2])), q, (0.0, 0.0, 0.0), 0.0, False)
        frame = renderer.render(state)
        if frame_filter is not None:
            frame = frame_filter(k, frame)
        ts = t if stamp is None else stamp(k, t)
        history.add(ts, q)
        m, d = est.process(frame, ts, history)
        out.append(Step(state, m, d))
    return out


def relative_w_errors(steps: list[Step]) -> list[float]:
    return [float(np.linalg.norm(np.array(s.measurements.w_ned_1_s) - s.w_true) / np.linalg.norm(s.w_true))
            for s in steps if s.measurements.w_ned_1_s is not None]


def bearing_error_deg(steps: list[Step], target_ned_m: tuple[float, float, float]) -> list[float]:
    out = []
    for s in steps:
        b = s.measurements.target_bearing_ned
        if b is None or s.diagnostics.target_source.value != "detected":
            continue
        to = np.array(target_ned_m) - np.array(s.state.position_ned_m)
        out.append(math.degrees(math.acos(min(1.0, float(np.dot(b, to / np.linalg.norm(to)))))))
    return out


# --- the acceptance sequences (issue 4): tests/vision/test_rendered.py asserts on them, tools/vision_accuracy.py
# --- prints what they measure ----------------------------------------------------------------------------------

ACCEPTANCE_HEIGHTS_M = (0.5, 1.5, 5.0, 15.0)
BEARING_TARGET_NED_M = (0.0, 0.0, 0.0)


def w_sequence(camera: str, height_m: float) -> list[Step]:
    """20 frames moving at (0.3, −0.2, 0.15)·h per second from ``height_m``, coning at 30° tilt while yawing."""
    h = height_m
    return fly_straight(camera, (0.0, 0.0, -h), (0.3 * h, -0.2 * h, 0.15 * h), 20, tilted_rotating(30.0))


def bearing_sequence(camera: str) -> list[Step]:
    """20 frames from 2 m up, 1.1 m off the marker at BEARING_TARGET_NED_M, coning at 20°."""
    return fly_straight(camera, (-1.0, 0.5, -2.0), (0.3, -0.1, 0.3), 20, tilted_rotating(20.0),
                        target_ned_m=BEARING_TARGET_NED_M)


@dataclass(frozen=True)
class ObstacleSequence:
    """30 frames closing on a 0.8 m sphere 4 m away, ``off_axis_deg`` off the optical axis at the start."""

    steps: list[Step]
    centre_ned_m: np.ndarray
    radius_m: float
    velocity_ned_m_s: np.ndarray

    def truth(self, step: Step) -> tuple[np.ndarray, float]:
        """The bearing of the sphere's centre (NED unit) and the true ḋ/d = −v·p/d at a step."""
        to_c = self.centre_ned_m - np.array(step.state.position_ned_m)
        dist = float(np.linalg.norm(to_c))
        return to_c / dist, -float(self.velocity_ned_m_s @ to_c) / dist / (dist - self.radius_m)


def obstacle_sequence(camera: str, off_axis_deg: float) -> ObstacleSequence:
    a = math.radians(off_axis_deg)
    p0 = np.array([0.0, 0.0, -8.0])
    centre = p0 + 4.0 * np.array([0.0, math.sin(a), math.cos(a)])
    radius = 0.8
    v = np.array([0.3, 0.2, 0.8])
    steps = fly_straight(camera, (0.0, 0.0, -8.0), (0.3, 0.2, 0.8), 30, tilted_rotating(10.0, 20.0),
                         target_ned_m=(3.0, 3.0, 0.0),
                         obstacles=(Sphere((float(centre[0]), float(centre[1]), float(centre[2])), radius),))
    return ObstacleSequence(steps, centre, radius, v)
