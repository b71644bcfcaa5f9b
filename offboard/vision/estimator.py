"""The per-frame vision pipeline: a grayscale frame and the attitude in, the law's Measurements out.

One call of ``Estimator.process(frame, time_s, attitude)``:
1. attitude R(t) at the frame's time from the telemetry history (slerp between samples; past the newest
   sample, extrapolated with the gyro rate — the gyro's role here: it bridges the telemetry's lag behind the
   frame, and so also the inter-frame rotation used in step 2);
2. the live tracks' bearings are rotated by the inter-frame rotation R_c(t)ᵀ R_c(t−dt) (and moved by the
   last ground flow) to predict where LK should look — so rotation costs no tracking range;
3. Lucas–Kanade + forward–backward check (tracker.py); pixels → unit bearings (camera_model) → NED with the
   attitude of each frame, which removes the rotation: what is left between the two frames is the flow the
   translation causes;
4. w = v/h from the ground tracks (ground.py), the marker's bearing with the hold policy (target.py),
   obstacles from the tracks that do not fit the ground (obstacles.py). The last frame's obstacles are kept
   out of the ground fit: their tracks and every track on or within ``obstacle_margin_px`` of their discs
   (a sphere under the path would otherwise pass for nearer ground), and the tracker starts no corner on
   their limbs, where a track follows the silhouette and is neither ground nor obstacle.

Failure policy (what the law sees; its own lost-target policy acts on None, see offboard/law.py):
- no attitude for the frame's time, or the first frame, or a gap longer than ``max_frame_gap_s`` (frames
  lost, the stream stalled): the tracks are restarted and w, obstacles are None/empty for this frame; the
  target bearing is still measured if the marker is seen (it needs no previous frame);
- too few tracks or a bad ground fit (texture-less or washed-out ground, blur): w is None (→ law BLIND);
- optionally (``w_median_frames`` > 1) w is the per-axis median of the last valid fits, a run broken by an
  invalid frame restarting, so that one mistracked frame does not reach the law (off by default: lag);
- marker not detected: the last bearing is moved by the ground flow while w is valid, for
  ``target.propagate_s`` and beyond while its dead-reckoning error budget holds (target.py),
  held unchanged for up to ``target.hold_s`` without valid w, then None (→ law HOLD or DESCEND, per its
  preset);
- obstacles: reported only while their cluster is seen moving against the ground; otherwise absent (γ_i
  in the law keeps its integral for a known id).
Nothing here reads a clock or does I/O; the same inputs give the same outputs.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from offboard.camera_model import CameraModel
from offboard.measurements import Measurements, ObstacleMeasurement
from offboard.vision import kernels
from offboard.vision.attitude import AttitudeHistory, matrix
from offboard.vision.ground import GroundFit, GroundFitConfig, depth_scale, fit_ground_flow
from offboard.vision.obstacles import ObstacleConfig, ObstacleEstimate, ObstacleTracker, Prospector
from offboard.vision.target import MarkerDetector, TargetConfig, TargetSource, TargetTracker
from offboard.vision.tracker import Tracker, TrackerConfig

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

MAX_FRAME_GAP_S = 0.2  # a longer gap between frames restarts the tracks (≈ 6 frames lost at 30 Hz)


@dataclass(frozen=True)
class EstimatorConfig:
    """Every knob of the pipeline (see each part's module for its units)."""

    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    ground: GroundFitConfig = field(default_factory=GroundFitConfig)
    target: TargetConfig = field(default_factory=TargetConfig)
    obstacles: ObstacleConfig = field(default_factory=ObstacleConfig)
    max_frame_gap_s: float = MAX_FRAME_GAP_S
    predict_translation: bool = True  # move LK's initial guess by the last ground flow too
    # Tracks within this of an obstacle's disc (seen in the last frame) are not ground for the fit: an LK window
    # over the limb follows the limb, and such tracks (1–5 px off the disc) were measured at 5× the ground's
    # residual, inside the inlier cut often enough to pull w by 5–10 %.
    obstacle_margin_px: float = 11.0
    # w reported = per-axis median of the last n valid fits. 1 (each frame's own fit) by default: with 3, the
    # frame of lag was measured to unsettle the product law's last half metre (0.9 m/s touchdowns).
    w_median_frames: int = 1


@dataclass(frozen=True)
class Diagnostics:
    """What the estimator saw in one frame, for plots and logs. Arrays are per track of this step (N).

    ``status`` is "" in a normal frame, else why w is missing ("first frame", "frame gap 0.5 s", the ground
    fit's reason, ...).
    """

    time_s: float
    dt_s: float
    track_ids: IntArray
    prev_px: FloatArray
    curr_px: FloatArray
    ground_used: BoolArray
    ground_inlier: BoolArray
    residual_rad: FloatArray
    obstacle_of_track: IntArray  # obstacle id of each track, −1 for none
    ground: GroundFit | None
    target_source: TargetSource
    target_corners_px: FloatArray | None  # 4 corners per detected marker (4k×2 px)
    target_age_s: float
    obstacles: tuple[ObstacleEstimate, ...]
    detected: int
    lost: int
    status: str


_NO_DISCS = np.zeros((0, 4))  # (read only: replaced, never written)
_NO_DISCS.setflags(write=False)


def _vec(a: FloatArray) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


class Estimator:
    """Stateful across frames (tracks, last target, obstacle ids); frames must come in time order."""

    def __init__(self, camera: CameraModel, config: EstimatorConfig | None = None) -> None:
        self.camera = camera
        self.config = config or EstimatorConfig()
        self._tracker = Tracker(self.config.tracker)
        self._marker = MarkerDetector(self.config.target, camera)
        t = self.config.target
        self._target = TargetTracker(t.hold_s, t.propagate_s, t.propagate_max_s, t.flow_error, t.max_error)
        self._obstacles = ObstacleTracker(self.config.obstacles)
        self._prospector = Prospector(camera.bearing_table(), self.config.obstacles)
        self._r_bc = camera.body_from_camera
        self._prev_time_s: float | None = None
        self._prev_r_nc: FloatArray | None = None
        self._live_cam = np.zeros((0, 3))  # bearings (camera frame) of Tracker.live, same order
        self._last_u: FloatArray | None = None
        self._focus: tuple[tuple[int, int, int, int, int], ...] = ()
        self._avoid: tuple[tuple[NDArray[np.int32], int], ...] = ()
        self._obstacle_live = np.zeros(0, bool)  # per entry of Tracker.live: on an obstacle in the last frame
        self._obstacle_discs = np.zeros((0, 4))  # last frame's obstacles: bearing (NED), cos(radius + margin)
        self._last_dt: float | None = None
        self._w_window: deque[FloatArray] = deque(maxlen=max(1, self.config.w_median_frames))

    def set_target(self, target: TargetConfig) -> None:
        """Look for another pad from the next frame on (a mission's next landing): the detector and the
        target's hold state start afresh; tracks, w and obstacles carry on."""
        self.config = replace(self.config, target=target)
        self._marker = MarkerDetector(target, self.camera)
        t = target
        self._target = TargetTracker(t.hold_s, t.propagate_s, t.propagate_max_s, t.flow_error, t.max_error)

    def reset(self) -> None:
        """Forget everything (tracks, target, obstacle ids)."""
        self._tracker.reset()
        self._marker.reset()
        self._target.reset()
        self._obstacles.reset()
        self._prospector.reset()
        self._prev_time_s = None
        self._prev_r_nc = None
        self._live_cam = np.zeros((0, 3))
        self._last_u = None
        self._focus = ()
        self._avoid = ()
        self._obstacle_live = np.zeros(0, bool)
        self._obstacle_discs = np.zeros((0, 4))
        self._last_dt = None
        self._w_window.clear()

    def process(self, frame: NDArray[np.uint8], time_s: float, attitude: AttitudeHistory
                ) -> tuple[Measurements, Diagnostics]:
        """Measurements at the frame's time (autopilot clock, s) and what led to them."""
        cfg = self.config
        if frame.shape != (self.camera.height_px, self.camera.width_px):
            raise ValueError(f"frame is {frame.shape[1]}×{frame.shape[0]}, the camera model "
                             f"{self.camera.width_px}×{self.camera.height_px}")
        q = attitude.at(time_s)
        if q is None:
            # Without the attitude nothing can be put into NED: restart, report nothing.
            self.reset()
            return Measurements(time_s, None, None), self._empty_diag(time_s, "no attitude for the frame time")
        r_nc = matrix(q) @ self._r_bc
        status = ""
        dt = math.nan if self._prev_time_s is None else time_s - self._prev_time_s
        if self._prev_time_s is None:
            status = "first frame"
        elif not 0.0 < dt <= cfg.max_frame_gap_s:
            status = f"frame gap {dt:.3f} s"
            self._tracker.reset()
            self._live_cam = np.zeros((0, 3))
            self._last_u = None
        predicted = self._predict(r_nc) if not status else None
        step = self._tracker.step(frame, predicted, self._focus, self._avoid)
        px_live = self._tracker.live_px
        cam_live = self.camera.unproject_interpolated(px_live)
        n = len(step.ids)
        p2_cam = cam_live[:n]
        p1_cam = self._live_cam[step.prev_index] if n else np.zeros((0, 3))

        fit: GroundFit | None = None
        obstacles: list[ObstacleEstimate] = []
        obstacle_of_track = np.empty(n, np.int64)
        obstacle_of_track.fill(-1)  # np.full without its dispatch
        w: FloatArray | None = None
        if not status and self._prev_r_nc is not None:
            p1 = p1_cam @ self._prev_r_nc.T
            p2 = p2_cam @ r_nc.T
            prior = None if self._last_u is None or self._last_dt is None else self._last_u * (dt / self._last_dt)
            # Started from the last frame's motion (it keeps the ground when an obstacle fills much of the
            # view: a cold start with more obstacle tracks than ground ones was measured to lock onto the
            # obstacle); from cold when there is no last motion or the warm start fails.
            not_ground = self._near_obstacles(step.prev_index, p1)
            fit = fit_ground_flow(p1, p2, dt, cfg.ground, not_ground, prior)
            if not fit.valid and prior is not None:
                fit = fit_ground_flow(p1, p2, dt, cfg.ground, not_ground)
            if fit.valid:
                w = self._median_w(fit.w_ned_1_s)
                obstacles = self._find_obstacles(step.ids, p1, p2, fit, dt)
                for ob in obstacles:
                    obstacle_of_track[ob.member_index] = ob.obstacle_id
            else:
                status = fit.reason
        if w is None:
            self._w_window.clear()  # a gap in valid fits restarts the window: no stale value is reported
        self._last_u = fit.u if fit is not None and fit.valid else None
        self._last_dt = dt if self._last_u is not None else None
        self._focus = self._focus_boxes(step.ids, step.curr_px, obstacles) + self._prospector.boxes(
            px_live, None if self._last_u is None else self._last_u @ r_nc)
        self._avoid = self._limbs(obstacles, r_nc)
        self._obstacle_live = np.zeros(len(cam_live), bool)
        self._obstacle_live[:n] = obstacle_of_track >= 0  # this step's tracks lead the live list
        margin = cfg.obstacle_margin_px * self.camera.pixel_scale_rad()
        self._obstacle_discs = np.array([(*o.bearing_ned, math.cos(min(math.pi, o.angular_radius_rad + margin)))
                                         for o in obstacles]).reshape(-1, 4) if obstacles else _NO_DISCS

        corners = self._marker.detect(frame, r_nc)
        # The detector has the lens and computed the centre bearing (camera frame; a board's with the attitude);
        # rotating it is exact, as the centre construction commutes with rotation.
        c_cam = self._marker.centre_cam if corners is not None else None
        detected_ned = None if c_cam is None else c_cam @ r_nc.T
        bearing, source, age = self._target.update(time_s, detected_ned, self._last_u)

        self._prev_time_s = time_s
        self._prev_r_nc = r_nc
        self._live_cam = cam_live
        meas = Measurements(
            time_s,
            None if bearing is None else _vec(bearing),
            None if w is None else _vec(w),
            tuple(ObstacleMeasurement(o.obstacle_id, o.bearing_ned, o.ddot_over_d_1_s) for o in obstacles if o.valid),
        )
        diag = Diagnostics(
            time_s, dt, step.ids, step.prev_px, step.curr_px,
            fit.used if fit is not None else np.zeros(n, bool),
            fit.inliers if fit is not None else np.zeros(n, bool),
            fit.residual_rad if fit is not None else np.full(n, np.nan),
            obstacle_of_track, fit, source, corners, age, tuple(obstacles), step.detected, step.lost, status,
        )
        return meas, diag

    def _median_w(self, w: FloatArray | None) -> FloatArray | None:
        """The per-axis median of this and the last valid fits: a single mistracked frame (a texture-poor
        view near touchdown) cannot jerk the law; it costs one frame of lag when w changes steadily."""
        if w is None:
            return None
        self._w_window.append(w)
        if len(self._w_window) == 1:  # the default (w_median_frames = 1): np.median would cost ~40 µs
            return w
        out: FloatArray = np.median(np.stack(self._w_window), axis=0)
        return out

    def _predict(self, r_nc: FloatArray) -> FloatArray | None:
        """Where the live tracks should appear: rotated by the inter-frame rotation, moved by the last flow."""
        if self._prev_r_nc is None or len(self._live_cam) == 0:
            return None
        p_ned = self._live_cam @ self._prev_r_nc.T
        u = self._last_u
        if self.config.predict_translation and u is not None:
            down = p_ned[:, 2] > self.config.ground.min_ground_cos
            # Ground points move as p/(p·η) − u (ground.py); the length does not matter to project(). In place,
            # on the rows below the horizon only (p_ned is this call's own; usually every row is below it).
            if down.all():
                p_ned /= p_ned[:, 2:3].copy()
                p_ned -= u
            else:
                np.divide(p_ned, p_ned[:, 2:3].copy(), out=p_ned, where=down[:, None])
                np.subtract(p_ned, u, out=p_ned, where=down[:, None])
        px, ok = self.camera.project(p_ned @ r_nc)
        if not ok.all():  # the tracks the lens cannot see stay put
            lost = ~ok
            px[lost] = self._tracker.live_px[lost]
        return px

    def _near_obstacles(self, prev_index: IntArray, p1: FloatArray) -> BoolArray | None:
        """Tracks of the last frame's obstacles (``prev_index``: each track's place in the last live list),
        and tracks whose bearing then (``p1``, NED) fell on or next to one of their discs; None when there
        was no obstacle."""
        d = self._obstacle_discs
        if len(d) == 0:
            return None
        near: BoolArray = self._obstacle_live[prev_index]
        near |= np.any(p1 @ d[:, :3].T >= d[:, 3], axis=1)
        return near

    def _limbs(self, obstacles: list[ObstacleEstimate], r_nc: FloatArray
               ) -> tuple[tuple[NDArray[np.int32], int], ...]:
        """Each obstacle's silhouette in this frame's pixels (a closed contour of 24 points) with
        ``obstacle_margin_px`` as the band's half width: where the next detection should add no corner."""
        out = []
        k = np.arange(24) * (2.0 * math.pi / 24)
        for ob in obstacles:
            c = np.array(ob.bearing_ned) @ r_nc  # camera frame
            t1 = np.cross(c, (1.0, 0.0, 0.0) if abs(c[0]) < 0.9 else (0.0, 1.0, 0.0))
            t1 /= np.linalg.norm(t1)
            t2 = np.cross(c, t1)
            b = ob.angular_radius_rad
            rim = math.cos(b) * c + math.sin(b) * (np.cos(k)[:, None] * t1 + np.sin(k)[:, None] * t2)
            if self.camera.model == "pinhole" and not bool(np.all(rim[:, 2] > 1e-3)):
                continue  # part of the rim is behind the image plane: no contour to draw
            px, _ = self.camera.project(rim)
            out.append((np.rint(px).astype(np.int32), max(1, round(self.config.obstacle_margin_px))))
        return tuple(out)

    def _focus_boxes(self, ids: IntArray, px: FloatArray, obstacles: list[ObstacleEstimate]
                     ) -> tuple[tuple[int, int, int, int, int], ...]:
        """Pixel boxes around each obstacle's tracks where the next frame should add corners."""
        want = self.config.obstacles.wanted_tracks
        # Obstacle tracks stay a minority (≤ 1/4 of the tracks), so the ground remains what most tracks see.
        budget = len(ids) // 3 - sum(len(ob.member_ids) for ob in obstacles)
        out = []
        for ob in obstacles:
            sel = ob.member_index  # indices into this step's tracks (ids, px)
            missing = min(want - len(sel), budget)
            if missing <= 0 or len(sel) == 0:
                continue
            budget -= missing
            lo, hi = px[sel].min(axis=0), px[sel].max(axis=0)
            pad = 0.1 * (hi - lo) + 2.0
            out.append((int(lo[0] - pad[0]), int(lo[1] - pad[1]), int(hi[0] + pad[0]) + 1, int(hi[1] + pad[1]) + 1,
                        missing))
        return tuple(out)

    def _find_obstacles(self, ids: IntArray, p1: FloatArray, p2: FloatArray, fit: GroundFit, dt: float
                        ) -> list[ObstacleEstimate]:
        cfg = self.config.obstacles
        assert fit.u is not None
        c12 = np.einsum("ni,ni->n", p1, p2)
        if kernels.ENABLED:  # the mask below in one compiled loop, the same arithmetic (kernels.py)
            closer = np.empty(len(p1), np.bool_)
            kernels.obstacle_candidates(p1, p2, c12, p1 @ fit.u, p2 @ fit.u, fit.used, fit.inliers,
                                        cfg.max_depth_scale, cfg.min_motion_rad ** 2, closer)
            return self._obstacles.update(ids, p1, p2, closer, fit.u, dt, fit.residual_rad)
        moving = 1.0 - c12 * c12 >= cfg.min_motion_rad ** 2  # |p1 × p2|² of unit bearings
        closer = depth_scale(p1, p2, fit.u, c12) < cfg.max_depth_scale
        closer &= fit.used
        closer &= ~fit.inliers
        closer |= p2[:, 2] < -0.05  # clearly above the horizon: nothing there is ground
        closer &= moving
        return self._obstacles.update(ids, p1, p2, closer, fit.u, dt, fit.residual_rad)

    def _empty_diag(self, time_s: float, status: str) -> Diagnostics:
        z = np.zeros(0)
        return Diagnostics(time_s, math.nan, np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2)),
                           np.zeros(0, bool), np.zeros(0, bool), z, np.zeros(0, np.int64), None,
                           TargetSource.NONE, None, math.inf, (), 0, 0, status)
