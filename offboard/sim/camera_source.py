"""The ``camera`` measurement source: the mock's renderer and the client's vision estimator in the loop.

A composition root (it wires sitl_mock's Renderer to offboard's Estimator; neither package imports the
other). Per measurement instant: the frame the camera sees at the true state is rendered, the true attitude
is appended to an attitude history exactly as the autopilot's ATTITUDE_QUATERNION telemetry would give it
(stamped with its time, together with the IMU's gyro sample, bias and noise included), and the estimator
turns frame + history into Measurements. Nothing else of the truth reaches the law. Deterministic: the
renderer is a pure function of the state (its noise is seeded by the state's time), the estimator has no
clock.

The scenario's ``camera:`` section picks the camera file and its overrides (both sides read it, each with
its own loader) and the renderer's ``render:`` settings. The pads drawn are the scenario's (``pads:``, or its
``target:`` printed with sitl_mock.camera_stream.DEFAULT_PAD_LAYOUT unless its ``render:`` section sets the
marker itself), as the mock's camera stream draws them, and the pad the estimator looks for is one of them,
pad 1 by default, loaded by the client's own layout loader (on a real vehicle it comes from the client's
configuration).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2

from offboard.camera_model import camera_from_section as client_camera
from offboard.measurements import Measurements
from offboard.vec import Vec3
from offboard.vision import kernels as vision_kernels
from offboard.vision.attitude import AttitudeHistory
from offboard.vision.estimator import Diagnostics, Estimator, EstimatorConfig
from offboard.vision.pad_layout import load_pad_layout as client_pad_layout
from offboard.vision.target import TargetConfig
from sitl_mock.camera_model import camera_from_section as mock_camera
from sitl_mock.camera_stream import DEFAULT_CAMERA_SECTION, camera_section, default_pad_layout_name
from sitl_mock.jit import jit
from sitl_mock.pad_layout import load_pad_layout as mock_pad_layout
from sitl_mock.render import Renderer, RenderSettings, render_settings_from_section, scene_for_scenario
from sitl_mock.scenario import Scenario
from sitl_mock.vehicle import VehicleState

CAMERA_RATE_HZ = 30.0
"""The rate the lockstep simulator runs this source at (the default camera files' frame rate)."""

# The estimator's compiled kernels (offboard/vision/kernels.py: the same numbers, ~0.1 ms less per frame), compiled
# or loaded here, at import, by sitl_mock.jit as the lockstep loop compiles the setpoint kernel; the live client runs
# the numpy code.
VISION_COMPILED = vision_kernels.enable(jit)

# The camera section a scenario starts from (~200° fisheye, 4 m pad for a scenario whose render section sets the
# marker) is the mock's own default, so that the lockstep simulator's camera mode, the mock's camera stream and
# the client's configs/client.yaml agree.
DEFAULT_SECTION = DEFAULT_CAMERA_SECTION

OPENCV_THREADS = 1
"""OpenCV's worker threads in a process that flies camera-mode landings (set by make_camera_source). One: the
frames are small (320×240), so OpenCV's row-parallel loops gain little wall time and cost CPU time in thread
hand-offs, and a sweep already runs one flight per core. Measured with tools/bench_core.py --camera on the
shared 2-core machine (load 2–6): OpenCV's default (2 threads) took 1.6–2.7 CPU s for the landing, one thread
1.5–1.8 CPU s, wall time the same or less; pinned to one core (``taskset -c 0``) OpenCV uses one thread anyway."""


@dataclass
class CameraSource:
    """Renders, then estimates. ``last_frame`` and ``last_diagnostics`` keep the latest for drawing."""

    renderer: Renderer
    estimator: Estimator
    name: str = "camera"
    history: AttitudeHistory = field(default_factory=AttitudeHistory)
    last_frame: object | None = None
    last_diagnostics: Diagnostics | None = None

    def measure(self, state: VehicleState, gyro_body_rad_s: Vec3) -> Measurements:
        """Measurements from the frame at ``state.time_s`` (the telemetry attitude and the gyro sample)."""
        frame = self.renderer.render(state)
        self.history.add(state.time_s, state.attitude_q, gyro_body_rad_s)
        meas, diag = self.estimator.process(frame, state.time_s, self.history)
        self.last_frame = frame
        self.last_diagnostics = diag
        return meas


def make_camera_source(scenario: Scenario, settings: RenderSettings | None = None,
                       config: EstimatorConfig | None = None, pad: int = 1) -> CameraSource:
    """The camera source for a scenario (raises the packages' ConfigError for a bad ``camera:`` section).

    ``settings`` overrides the scenario's render settings (tests: texture off); ``config`` the estimator's,
    whose target is set to look for pad number ``pad`` of the scenario. Sets OpenCV to OPENCV_THREADS threads
    (process-wide).
    """
    if cv2.getNumThreads() != OPENCV_THREADS:
        cv2.setNumThreads(OPENCV_THREADS)
    section = camera_section(scenario)
    mock_cam = mock_camera(section, scenario.source)
    cam = client_camera(section, scenario.source)
    rs = settings if settings is not None else render_settings_from_section(section, scenario.source)
    default_name = None if settings is not None else default_pad_layout_name(scenario)
    scene = scene_for_scenario(scenario, None if default_name is None else mock_pad_layout(default_name))
    renderer = Renderer(mock_cam, scene, rs)
    cfg = config or EstimatorConfig()
    return CameraSource(renderer, Estimator(cam, replace(cfg, target=_target_of(scenario, pad, default_name, rs,
                                                                               cfg.target))))


def _target_of(scenario: Scenario, number: int, default_layout: str | None, rs: RenderSettings,
               base: TargetConfig) -> TargetConfig:
    """``base`` set to look for pad ``number`` as the scenario prints it: its layout file read by the client's
    loader with the pad's ids, or the render settings' single marker."""
    pads = {p.number: p for p in scenario.pads}
    pad = pads.get(number)
    if pad is None and number != 1:
        raise ValueError(f"{scenario.source}: there is no pad {number}")
    name = pad.layout_name if pad is not None and pad.layout_name is not None else default_layout
    if name is None:
        return replace(base, layout=None, dictionary=rs.marker_dictionary, marker_id=rs.marker_id)
    layout = client_pad_layout(name)
    if pad is not None and pad.layout is not None:
        layout = layout.with_ids(pad.layout.ids)
    return replace(base, layout=layout, dictionary=layout.dictionary, marker_id=layout.ids[0])
