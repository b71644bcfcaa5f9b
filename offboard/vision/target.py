"""The target bearing b from the landing pad: one ArUco marker, or a board of several (a pad layout,
offboard/vision/pad_layout.py: markers of different sizes at known offsets from the pad's centre).

Detection: cv2.aruco's detector, first in a window around where the pad was last seen (cheap), then on
the whole frame when that fails. For a single marker centred on the landing point the bearing of its centre
is computed on the sphere, which is exact for any central camera (distortion included): the centre of a
planar square is where its diagonals cross, and a 3-D line through the camera's centre of projection images
as a great circle, so with the four corner bearings c0..c3 (NED) the centre is the direction of
(c0 × c2) × (c1 × c3), signed towards the corners. For a board, the pad centre's bearing comes from any
visible subset of its markers (one is enough), so it is measured even when the centre is hidden, out of
view or between markers: the corners' bearings (undistorted by the lens model) are rotated to NED with the
frame's attitude, and the camera's position relative to the pad centre is solved by linear least squares
from where each corner lies on the pad (three unknowns: pad_centre_bearing_level). Without the attitude,
the homography from the pad's plane to a virtual image plane facing the corners is fitted instead and the
centre mapped through it (eight unknowns: pad_centre_bearing; measured 0.2–0.8° where the first gives
0.03–0.2° from two small markers 0.33 m from the centre).

When the marker is not detected (out of view, too close to fit in the image near touchdown, too small far
away, blurred), the last bearing is carried forward: moved with each frame's ground-flow fit while it is
valid (the target is a ground point, whose bearing obeys p2 ∥ p1/(p1·η) − u, the same model as ground.py:
dead reckoning on measured flow), and frozen for at most ``hold_s`` when there is no valid flow to move it.
The bearing is carried for ``propagate_s`` after the last detection, and beyond, up to ``propagate_max_s``,
while a dead-reckoning error budget holds (a slow final descent over a pad too close to be seen takes longer
than ``propagate_s`` without drifting). Dead reckoning drifts with the path flown, not with time: the
target's position error in units of the current height, E, grows per frame as E ← (E + ε(|u_xy| +
r|u_z|))/(1 − u_z) (ε = ``flow_error``, the flow's relative error; u = Δ/h the frame's displacement in units
of the height then; r the target's horizontal offset in the same units; 1 − u_z = h_now/h_then), and the
budget is E ≤ ``max_error`` (E·h is the error in metres, so a bounded E means an error that shrinks with
the height down to touchdown). The budget is not applied within ``propagate_s``: its ε is a bound, and on
the bundled scenarios it would drop bearings whose true error was 2° a few centimetres above touchdown.
Every output says which it is (``TargetSource``); after that the bearing is None and the law's lost-target
policy takes over.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from enum import StrEnum
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from offboard.camera_model import CameraModel
from offboard.vision.pad_layout import PadLayout, load_pad_layout, single_marker

FloatArray = NDArray[np.float64]

HOLD_S = 1.0  # how long a bearing is held unchanged (no valid flow to move it) after the last detection
PROPAGATE_S = 8.0  # a bearing is moved by the ground flow this long after the last detection in any case,
PROPAGATE_MAX_S = 30.0  # and up to this long while its dead-reckoning error budget holds
FLOW_ERROR = 0.02  # ε: relative error of a frame's flow displacement (w's median error is 0.6–1.8 %)
# E: the largest position error, in units of the height, a carried bearing may have (≈ 27° seen from above;
# E·h is the error in metres: 7.5 cm at the 0.15 m touchdown height)
MAX_ERROR = 0.5
ROI_MARGIN = 0.6  # search window: the last marker's bounding box grown by this fraction of its size per side
ROI_MARGIN_PREDICTED = 0.3  # the same, around the last corners rotated into the frame (TargetConfig)


class TargetSource(StrEnum):
    """Where this frame's target bearing came from."""

    DETECTED = "detected"
    PROPAGATED = "propagated"  # last detection moved by the ground flow
    HELD = "held"  # last bearing, unchanged (no valid flow to move it)
    NONE = "none"


@dataclass(frozen=True)
class TargetConfig:
    """The pad to look for and the hold policy. ``layout``: the pad's markers (ids, sizes, offsets from its
    centre); None: the single marker ``marker_id`` of ``dictionary``, centred on the landing point."""

    dictionary: str = "DICT_4X4_50"
    marker_id: int = 0
    layout: PadLayout | None = None
    hold_s: float = HOLD_S
    propagate_s: float = PROPAGATE_S
    propagate_max_s: float = PROPAGATE_MAX_S
    flow_error: float = FLOW_ERROR
    max_error: float = MAX_ERROR
    roi_margin: float = ROI_MARGIN
    # With the lens and the frame's attitude the window is drawn around the last detection's corners rotated into
    # this frame (the rotation between the two frames' attitudes: what moves a marker most between frames), and
    # needs only this margin: on the 16 fig. 1 camera-mode landings' 3,256 frames with a detection after one, the
    # rotated corners were within 4 px + 0.12 × the marker's side of where it was found (the unrotated ones:
    # 0.27 ×). The window has half the pixels and ArUco's cost is per pixel.
    roi_margin_predicted: float = ROI_MARGIN_PREDICTED
    min_marker_px: float = 8.0  # smaller detections are not trusted (ArUco misreads at this size)
    upsample_below_px: float = 30.0  # a marker smaller than this is searched at twice the resolution
    # A marker larger than this is searched at half the resolution (a quarter of the pixels: ArUco's cost is
    # per pixel) and its corners refined on the full-resolution frame; it still spans ≥ 32 px there, well
    # inside what ArUco decodes reliably. Also, once a marker this large is lost (near touchdown it outgrows
    # the frame), the whole-frame searches run at half resolution and the upsampled one, which only finds
    # far markers, is skipped until it is seen again.
    downsample_above_px: float = 64.0
    large_lost_frames: int = 90  # frames after which a lost large marker is searched for at every size again
    # Through a fisheye a large marker's straight edges image as curves, which ArUco's polygon fit rejects (a
    # 4 m pad seen from 2 m is not found at any scale). Such a marker is searched first in a rectified view:
    # a virtual pinhole image looking at its last centre, of rectified_px² pixels, its half field of view
    # the marker's angular radius × rectified_margin (at most rectified_max_half_fov_deg). Looking along the last
    # centre rotated into the frame (detect), the view needs less margin than around the unrotated one (1.5 with
    # 160 px): 1.275 with 136 px images the marker at the same pixels per degree with 28 % fewer pixels (ArUco's
    # search of the view: 0.33 instead of 0.44 ms; the 23 bundled camera landings as accurate, worst 1.8 cm).
    rectified_px: int = 136
    rectified_margin: float = 1.275
    rectified_max_half_fov_deg: float = 70.0
    full_search_every: int = 2  # frames between full-frame searches while the marker is lost (≈ 1.2 ms each)
    upsampled_search_every: int = 6  # frames between full-frame upsampled searches while it is lost (≈ 3 ms)
    # Once the marker has been missed this many frames in a row (a second at 30 Hz: not a marker cut by the
    # frame's edge for a moment, but the acquisition climb or a search), both searches run slow_search_factor
    # times less often: they find nothing in most of those frames (on the 16 fig. 1 landings they were 0.2 ms of
    # every frame's 3.5), and a pad coming into view is found a few frames later.
    slow_search_after_frames: int = 30
    slow_search_factor: int = 2
    # In the window around the last detection the marker spans about 1/(1 + 2 roi_margin) of it, so contours
    # shorter than this fraction of the window's size (ground texture, the marker's own cells) cannot be it;
    # skipping them halves the window search (0.5 → 0.25 ms). A marker's contour has ≥ 2.8 points per side
    # pixel, so it is kept down to ~0.2× the last side (OpenCV's default rate is 0.03).
    roi_min_perimeter_rate: float = 0.25


def target_config_for(layout_name_or_path: str, marker_ids: Sequence[int] | None = None, **overrides: Any
                      ) -> TargetConfig:
    """The TargetConfig that looks for a pad of this layout (a name under configs/pads/ or a path), printed
    with ``marker_ids`` (one per marker of the layout, in its order; None: the file's ids); ``overrides`` are
    any other TargetConfig fields (hold policy, search knobs). ConfigError for a bad or missing layout file,
    ValueError for wrong ids, TypeError for an unknown field."""
    layout = load_pad_layout(layout_name_or_path)
    if marker_ids is not None:
        layout = layout.with_ids(marker_ids)
    return replace(TargetConfig(), layout=layout, dictionary=layout.dictionary, marker_id=layout.ids[0],
                   **overrides)


def pad_centre_bearing(corner_rays: FloatArray, corners_ne_m: FloatArray) -> FloatArray | None:
    """The bearing (unit, same frame as the rays) of the pad centre, from the bearings of marker corners
    (N×3, N ≥ 4, not all on a line) and those corners' positions on the pad (N×2, north and east from its
    centre, m): the homography from the pad's plane to a virtual image plane facing the corners, fitted to
    all of them (exact for 4), maps the centre (0, 0). None when degenerate."""
    rays = np.asarray(corner_rays, np.float64)
    axis = rays.sum(axis=0)
    n = float(np.linalg.norm(axis))
    if not n > 1e-12 or len(rays) < 4:
        return None
    rot = _frame_looking_along(axis / n)
    v = rays @ rot  # in the virtual camera (columns of rot: its x, y, z)
    if not bool(np.all(v[:, 2] > 1e-6)):
        return None  # a corner 90° or more from the others' mean: no common image plane
    uv = v[:, :2] / v[:, 2:3]
    h, _ = cv2.findHomography(np.asarray(corners_ne_m, np.float64), uv, 0)
    if h is None or not abs(float(h[2, 2])) > 1e-12:
        return None
    c = np.array([h[0, 2] / h[2, 2], h[1, 2] / h[2, 2], 1.0])
    out: FloatArray = rot @ (c / np.linalg.norm(c))
    return out


def pad_centre_bearing_level(corner_rays_ned: FloatArray, corners_ne_m: FloatArray) -> FloatArray | None:
    """The bearing (unit, NED) of the pad centre from marker corners' bearings rotated to NED with the
    attitude (N×3) and their positions on the pad (N×2, north and east from its centre, m). With c the camera's
    position relative to the centre and h = −c_z its height, a corner seen along d lies at c_xy + h·d_xy/d_z:
    two linear equations per corner in (c_x, c_y, h), solved by least squares with rows weighted by d_z² (so
    that each counts by its angular error); the bearing is −c/|c|. Three unknowns instead of a homography's
    eight: a small marker far from the centre still pins it. None when degenerate (a ray not pointing down)."""
    d = np.asarray(corner_rays_ned, np.float64)
    if len(d) < 2 or not bool((d[:, 2] > 1e-3).all()):
        return None
    pts = np.asarray(corners_ne_m, np.float64)
    # The normal equations in closed form (numpy's lstsq costs ~40 µs of overhead at this size): with
    # t = d_xy/d_z and row weights W = (d_z²)², M = Σ W [[1, 0, t_x], [0, 1, t_y], [t_x, t_y, |t|²]] and the
    # right-hand side Σ W (n, e, t_x n + t_y e); least squares on the SVD where M is near singular.
    dz = d[:, 2]
    tx, ty = d[:, 0] / dz, d[:, 1] / dz
    wt = dz * dz
    wt *= wt
    n_m, e_m = pts[:, 0], pts[:, 1]
    s0, sx, sy = float(wt.sum()), float(wt @ tx), float(wt @ ty)
    stt = float(wt @ (tx * tx + ty * ty))
    b0, b1, b2 = float(wt @ n_m), float(wt @ e_m), float(wt @ (tx * n_m + ty * e_m))
    # M = [[s0, 0, sx], [0, s0, sy], [sx, sy, stt]]: its Schur complement on the third unknown.
    schur = stt - (sx * sx + sy * sy) / s0
    if schur > 1e-9 * stt:
        h = (b2 - (sx * b0 + sy * b1) / s0) / schur
        sol = (b0 / s0 - sx / s0 * h, b1 / s0 - sy / s0 * h, h)
    else:
        sol = tuple(_lstsq_level(d, pts).tolist())
    c = np.array([sol[0], sol[1], -sol[2]])
    norm = math.sqrt(sol[0] * sol[0] + sol[1] * sol[1] + sol[2] * sol[2])
    if not sol[2] > 0.0 or not norm > 1e-12:
        return None
    out: FloatArray = -c / norm
    return out


def _lstsq_level(d: FloatArray, pts: FloatArray) -> FloatArray:
    """pad_centre_bearing_level's weighted least squares (c_x, c_y, h) by numpy's SVD solver."""
    n = len(d)
    a = np.zeros((2 * n, 3))
    a[:n, 0] = 1.0
    a[n:, 1] = 1.0
    a[:n, 2] = d[:, 0] / d[:, 2]
    a[n:, 2] = d[:, 1] / d[:, 2]
    b = np.concatenate([pts[:, 0], pts[:, 1]])
    w = np.concatenate([d[:, 2], d[:, 2]]) ** 2
    sol: FloatArray = np.linalg.lstsq(a * w[:, None], b * w, rcond=None)[0]
    return sol


@dataclass(frozen=True)
class TargetEstimate:
    """This frame's target: bearing (NED unit) or None, its source, the detected corners (pixels, 4k×2: 4 per
    marker) when detected, and the age (s) of the detection it rests on."""

    bearing_ned: tuple[float, float, float] | None
    source: TargetSource
    corners_px: FloatArray | None
    age_s: float


def _cross(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def centre_bearing(corner_bearings: FloatArray) -> FloatArray | None:
    """The bearing of a planar square's centre from its four corner bearings (4×3, in order around it)."""
    c0, c1, c2, c3 = (tuple(r) for r in np.asarray(corner_bearings, dtype=np.float64).tolist())
    # On 3-vectors, float arithmetic beats np.cross's generality by ~10×.
    x = _cross(_cross(c0, c2), _cross(c1, c3))
    n = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
    if not n > 1e-12:
        return None
    toward = sum(x[i] * (c0[i] + c1[i] + c2[i] + c3[i]) for i in range(3))
    sign = -1.0 if toward < 0.0 else 1.0
    return np.array([sign * x[0] / n, sign * x[1] / n, sign * x[2] / n])


class MarkerDetector:
    """Finds the pad's markers (one, or any of a board's) in a grayscale frame."""

    def __init__(self, config: TargetConfig, camera: CameraModel | None = None) -> None:
        layout = config.layout or single_marker(config.dictionary, config.marker_id)
        if not layout.dictionary.startswith("DICT_") or not hasattr(cv2.aruco, layout.dictionary):
            raise ValueError(f"not a cv2.aruco dictionary: {layout.dictionary}")
        self.config = config
        self.layout = layout
        # A board's corners on the pad (north, east from its centre, m), by marker id.
        self._corners_ne = {m.id: m.corners_ne_m() for m in layout.markers}
        # The markers whose square holds every other marker of the pad (board-4m's 4 m marker; a single one):
        # when one of them was seen, the window around it holds the whole pad.
        lo = np.min([c.min(axis=0) for c in self._corners_ne.values()], axis=0)
        hi = np.max([c.max(axis=0) for c in self._corners_ne.values()], axis=0)
        self._holds_pad = {i for i, c in self._corners_ne.items()
                           if bool(np.all(c.min(axis=0) <= lo) and np.all(c.max(axis=0) >= hi))}
        # A single centred marker keeps the diagonal construction (and the search tuned for it); a board whose
        # markers differ in size is searched for its small markers too when the large ones are lost.
        self._single = layout.is_single_centred
        self._multi_scale = len({m.size_m for m in layout.markers}) > 1
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, layout.dictionary))
        self._params = self._parameters()
        self._detector = cv2.aruco.ArucoDetector(dictionary, self._params)
        self._roi_params = self._parameters()
        self._roi_params.minMarkerPerimeterRate = config.roi_min_perimeter_rate
        self._roi_detector = cv2.aruco.ArucoDetector(dictionary, self._roi_params)
        self._last_box: tuple[int, int, int, int] | None = None
        self._last_rays_ned: FloatArray | None = None  # the last detection's corner rays in NED (with the attitude)
        self._last_holds_pad = False  # the last detection included a marker whose square holds the whole pad
        self._last_side = 0.0
        self._missed = 0
        # With the lens, each detection's centre bearing is computed here (``centre_cam``), and a fisheye's
        # large markers are searched in a rectified view (a pinhole's edges stay nearly straight).
        self._camera = camera
        self._rectify = camera is not None and camera.model == "fisheye"
        self.centre_cam: FloatArray | None = None  # this frame's detected centre bearing (camera frame) or None
        self.markers: dict[int, FloatArray] = {}  # this frame's detected markers: id → corners (4×2 px)
        self._r_nc: FloatArray | None = None  # this frame's attitude (NED from camera), if given
        self._last_centre_cam: FloatArray | None = None  # the last detected centre, kept while the pad is lost
        self._last_centre_ned: FloatArray | None = None  # the same in NED (with the attitude), else None
        self._last_radius_rad = 0.0  # and its angular radius (centre to farthest corner)

    @staticmethod
    def _parameters() -> cv2.aruco.DetectorParameters:
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        # Bits are sampled on a warped grid of this many pixels per cell; OpenCV's 4 loses small, blurred
        # markers (a 20-px marker seen at 9 m through the fisheye is not decoded at 4, is at 10).
        params.perspectiveRemovePixelPerCell = 10
        # ... and each cell's bit read from its central 30 % only (OpenCV's 0.13 margin reads 74 %): on a far,
        # blurred marker the cells' edges mix with their neighbours. Measured on 60 rendered views of the 3 m pad
        # 12–20 m away (fisheye, 25–75° elevation): 34 decoded instead of 26, at no cost, and no marker of any id
        # read in 240 searches of pad-free frames (tests/vision/test_target_scales.py checks range and silence).
        # A board's nested markers sit in the white cells of the one they are printed on, clear of those
        # central 30 %, so they do not change its bits.
        params.perspectiveRemoveIgnoredMarginPerCell = 0.35
        return params

    def reset(self) -> None:
        """Forget where the pad was."""
        self._last_box = None
        self._last_rays_ned = None
        self._last_holds_pad = False
        self._last_side = 0.0
        self._missed = 0
        self.centre_cam = None
        self.markers = {}
        self._last_centre_cam = None
        self._last_centre_ned = None

    def detect(self, frame: NDArray[np.uint8], r_nc: FloatArray | None = None) -> FloatArray | None:
        """The detected markers' corners (4k×2 pixels: k markers, each in cv2.aruco's order; ``markers``
        has them by id) or None; with the lens, ``centre_cam`` is then the pad centre's bearing in the camera
        frame (None when the corners are degenerate). ``r_nc`` (NED from camera, the frame's attitude) lets a
        board's centre be solved with the attitude (pad_centre_bearing_level), else it is solved without it
        (pad_centre_bearing); a single centred marker needs neither.

        Small markers (a far target) decode only at twice the resolution: the window around a small last
        detection is searched upsampled ×2, then the whole frame. Once the pad has been missed in a frame
        the whole frame is searched only every ``full_search_every`` frames, and upsampled every
        ``upsampled_search_every`` frames, both ``slow_search_factor`` times less often once it has been missed
        ``slow_search_after_frames`` frames: the costly searches are spread out (the propagated bearing covers
        the frames between). The window searched first is around the last detection's corners rotated into
        this frame by the attitudes (``_window``). A large marker (``downsample_above_px``; a board: its largest
        seen) is searched first in a rectified view when the lens is a fisheye, then at half resolution in its
        window and, for ``large_lost_frames`` after it is lost, in the whole frame. A board of several marker
        sizes whose large markers are lost (near touchdown they outgrow the view) is then searched at full and
        twice the resolution in the same frame, for its small ones."""
        cfg = self.config
        self.centre_cam = None
        self.markers = {}
        self._r_nc = r_nc
        large = self._last_side >= cfg.downsample_above_px and self._missed < cfg.large_lost_frames
        if large and self._rectify and self._camera is not None and self._last_centre_cam is not None:
            # Looking at the last centre as seen from this frame's attitude (rotation moves it most), where known.
            centre = (self._last_centre_cam if self._last_centre_ned is None or r_nc is None
                      else self._last_centre_ned @ r_nc)
            found = self._detect_rectified(frame, self._camera, centre, self._last_radius_rad)
            if found is not None:
                return self._found(found, frame.shape)
        # Scales at which the window around the last detection, which held the whole pad, was searched with the
        # whole-frame detector (a board's) in this frame, in vain: the whole frame at that scale is not searched
        # again, as it holds nothing more of the pad (on the 23 bundled camera-mode landings' 11,936 frames such
        # a whole-frame search never found what the window had not: 84 searches of 0.5–4.4 ms spared, 16 of them
        # on the benchmark landing). A pad that moved out of its window is found by the next frames' whole-frame
        # searches.
        failed: set[float] = set()
        holds_pad = self._last_holds_pad and not self._single
        window = self._window(frame.shape)
        if window is not None:
            x0, y0, x1, y1 = window
            scale = 2.0 if self._last_side < cfg.upsample_below_px else 0.5 if large else 1.0
            found = self._detect_in(frame, (x0, y0, x1, y1), scale, window=self._single)
            if found is None and holds_pad:
                failed.add(scale)
            if found is None and self._multi_scale and large:
                for fine in (1.0, 2.0):
                    found = found or self._detect_in(frame, (x0, y0, x1, y1), fine)
                if found is None and holds_pad:
                    failed.update((1.0, 2.0))
            if found is not None:
                return self._found(found, frame.shape)
        found = None
        missed = self._missed  # frames in a row without the marker before this one
        whole = (0, 0, frame.shape[1], frame.shape[0])
        slow = cfg.slow_search_factor if missed >= cfg.slow_search_after_frames else 1
        if missed % (slow * cfg.full_search_every) == 0:
            coarse = 0.5 if large else 1.0
            if coarse not in failed:
                found = self._detect_in(frame, whole, coarse)
            if found is None and self._multi_scale and large and 1.0 not in failed:
                found = self._detect_in(frame, whole, 1.0)
        if found is None and not large and missed % (slow * cfg.upsampled_search_every) == 0:
            box = window
            if box is not None and self._last_holds_pad and self._last_side >= cfg.upsample_below_px:
                # Just seen (30-64 px: searched at full resolution above) and not found at full resolution: a
                # blurred marker through the fisheye often decodes only upsampled. The whole pad lay inside
                # the window, so the window at twice the resolution finds what the whole frame would (a
                # tenth of its pixels: ~1 instead of ~4.6 ms); only when it does not is the frame searched.
                found = self._detect_in(frame, box, 2.0, window=self._single)
                if found is None and holds_pad:
                    failed.add(2.0)
            if found is None and 2.0 not in failed:
                found = self._detect_in(frame, whole, 2.0)
        if found is None:
            self._last_box = None
            self._missed += 1
            return None
        return self._found(found, frame.shape)

    def _window(self, shape: tuple[int, ...]) -> tuple[int, int, int, int] | None:
        """Where to search first (x0, y0, x1, y1 pixels; None: no detection in the last frame): around the last
        detection's corners rotated into this frame by the two frames' attitudes (``roi_margin_predicted``),
        or, without the lens or an attitude or where a rotated corner falls outside the image, around the
        corners where they were (``roi_margin``)."""
        if self._last_box is None:
            return None
        if self._last_rays_ned is None or self._r_nc is None or self._camera is None:
            return self._last_box
        px, inside = self._camera.project(self._last_rays_ned @ self._r_nc)
        if not bool(inside.all()):
            return self._last_box
        return _box_around(px, self.config.roi_margin_predicted * self._last_side + 4.0, shape) or self._last_box

    def _found(self, found: dict[int, FloatArray], shape: tuple[int, ...]) -> FloatArray:
        """Record this frame's markers (window, size, centre bearing); their corners stacked."""
        self._missed = 0
        self.markers = found
        self._last_holds_pad = not self._holds_pad.isdisjoint(found)
        pts = np.concatenate(list(found.values()))
        side = float(_mean_sides(pts.reshape(-1, 4, 2)).max())
        self._remember(found, pts, side, shape)
        self._last_side = side
        return pts

    def _detect_in(self, frame: NDArray[np.uint8], box: tuple[int, int, int, int], scale: float,
                   window: bool = False) -> dict[int, FloatArray] | None:
        """Search ``frame[y0:y1, x0:x1]`` resized by ``scale`` (2: upsampled, 0.5: halved); the pad's markers
        found (id → corners in frame pixels) or None."""
        x0, y0, x1, y1 = box
        img = frame[y0:y1, x0:x1]
        if img.shape[0] * scale < 8 or img.shape[1] * scale < 8:
            return None
        if scale > 1.0:
            search = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
        elif scale < 1.0:
            search = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        else:
            search = img
        corners, ids, _ = self._search(search, window)
        if ids is None or len(ids) == 0:
            return None
        # The candidates with the pad's ids, in the detector's order, converted together (per-candidate numpy
        # calls were a third of a window search's cost for a board).
        id_list = ids.ravel().tolist()
        sel = [k for k, i in enumerate(id_list) if i in self._corners_ne]
        if not sel:
            return None
        q = np.concatenate([corners[k].reshape(4, 2) for k in sel]).astype(np.float64)
        # Pixel centres: x_resized = scale·(x + ½) − ½ (cv2.resize's half-pixel convention).
        q += 0.5
        q /= scale
        q -= 0.5
        offset = np.array((x0, y0), np.float64)
        refine = scale < 1.0
        if not refine:
            q += offset
            sides = _mean_sides(q.reshape(-1, 4, 2)).tolist()
        out: dict[int, FloatArray] = {}
        for n, k in enumerate(sel):
            i = id_list[k]
            if i in out:
                continue
            pts = q[4 * n:4 * n + 4]
            if refine:
                pts = _refine_corners(img, pts) + offset
                side = _mean_side(pts)
            else:
                pts, side = pts.copy(), sides[n]
            if side < self.config.min_marker_px:
                continue
            out[i] = pts
            if self._single:
                break
        return out or None

    def _search(self, img: NDArray[Any], window: bool = False) -> tuple[Any, Any, Any]:
        """cv2.aruco's detectMarkers on ``img``, with contours of fewer than _MIN_CONTOUR_POINTS points skipped
        before they are decoded (``window``: with the window detector's higher perimeter rate)."""
        params, detector = (self._roi_params, self._roi_detector) if window else (self._params, self._detector)
        base = self.config.roi_min_perimeter_rate if window else _MIN_PERIMETER_RATE
        rate = max(base, _MIN_CONTOUR_POINTS / max(img.shape[0], img.shape[1]))
        if rate != params.minMarkerPerimeterRate:
            params.minMarkerPerimeterRate = rate
            detector.setDetectorParameters(params)
        return detector.detectMarkers(img)

    def _detect_rectified(self, frame: NDArray[np.uint8], camera: CameraModel, centre: FloatArray,
                          radius_rad: float) -> dict[int, FloatArray] | None:
        """Search a virtual pinhole view centred on the last pad centre; the markers' corners back in frame
        pixels."""
        cfg = self.config
        n = cfg.rectified_px
        half_fov = min(math.radians(cfg.rectified_max_half_fov_deg), cfg.rectified_margin * radius_rad)
        f = 0.5 * n / math.tan(half_fov)
        rot = _frame_looking_along(centre)  # columns: the virtual camera's x, y, z in the camera frame
        # The map is smooth: project a coarse lattice of virtual pixels through the lens and interpolate it.
        lattice = _rectified_lattice(n)  # (u − c, v − c, 1) per lattice point, built once per view size
        rays = np.empty_like(lattice)
        np.divide(lattice[:, :2], f, out=rays[:, :2])
        rays[:, 2] = 1.0
        px, _ = camera.project(rays @ rot.T)
        maps = px.reshape(_LATTICE_K, _LATTICE_K, 2).astype(np.float32)
        full = cv2.resize(maps, (n, n), interpolation=cv2.INTER_LINEAR)
        # One two-channel map (x, y pairs): the same view as from two one-channel maps (checked on 1,200 frames
        # and maps), without copying the strided channels apart.
        view = cv2.remap(frame, full, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        corners, ids, _ = self._search(view)
        if ids is None:
            return None
        # The candidates with the pad's ids, in the detector's order, all taken back through the lens at once.
        cand = [(i, c) for c, i in zip(corners, ids.ravel().tolist(), strict=True) if i in self._corners_ne]
        if self._single:
            cand = cand[:1]
        if not cand:
            return None
        q = np.concatenate([c.reshape(4, 2) for _, c in cand]).astype(np.float64)
        back = np.empty((len(q), 3))
        np.divide(q - (n - 1) / 2.0, f, out=back[:, :2])
        back[:, 2] = 1.0
        all_pts, all_ok = camera.project(back @ rot.T)
        out: dict[int, FloatArray] = {}
        for k, (i, _) in enumerate(cand):
            if i in out:
                continue
            pts, ok = all_pts[4 * k:4 * k + 4], all_ok[4 * k:4 * k + 4]
            if not bool(ok.all()):
                if self._single:
                    return None  # a corner outside the real image: not a marker seen whole
                continue
            # The virtual view is coarse at its centre (its field is wide); the corners are sharp in the frame.
            out[i] = _refine_corners(frame, pts)
        return out or None

    def _remember(self, found: dict[int, FloatArray], pts: FloatArray, side: float, shape: tuple[int, ...]) -> None:
        self._last_rays_ned = None
        if self._camera is not None:
            rays = self._camera.unproject(pts)
            if self._r_nc is not None:
                self._last_rays_ned = rays @ self._r_nc.T
            if self._single:
                c = centre_bearing(rays)
            else:
                ne = np.concatenate([self._corners_ne[i] for i in found])
                if self._r_nc is None:
                    c = pad_centre_bearing(rays, ne)
                else:
                    level = pad_centre_bearing_level(rays @ self._r_nc.T, ne)
                    c = None if level is None else self._r_nc.T @ level
            self.centre_cam = c
            if c is not None:
                self._last_centre_cam = c
                self._last_centre_ned = None if self._r_nc is None else c @ self._r_nc.T
                # The farthest corner: arccos decreases, so it is the smallest cosine's.
                cos_min = float((rays @ c).min())
                self._last_radius_rad = math.acos(min(1.0, max(-1.0, cos_min))) if cos_min == cos_min else math.nan
        # (Corners are finite; a window cannot be drawn around any that are not: None.)
        self._last_box = _box_around(pts, self.config.roi_margin * side + 4.0, shape)


def _box_around(pts: FloatArray, margin_px: float, shape: tuple[int, ...]) -> tuple[int, int, int, int] | None:
    """The bounding box (x0, y0, x1, y1) of ``pts`` (N×2 pixels) grown by ``margin_px`` per side and cut to the
    image (``shape``: rows, columns); None if a coordinate or the margin is not finite."""
    (lo_x, lo_y), (hi_x, hi_y) = pts.min(axis=0).tolist(), pts.max(axis=0).tolist()
    m = margin_px
    if not all(math.isfinite(v) for v in (lo_x, lo_y, hi_x, hi_y, m)):
        return None
    return (max(0, math.floor(lo_x - m)), max(0, math.floor(lo_y - m)),
            min(shape[1], math.ceil(hi_x + m)), min(shape[0], math.ceil(hi_y + m)))


_MIN_PERIMETER_RATE = cv2.aruco.DetectorParameters().minMarkerPerimeterRate  # OpenCV's default (0.03)
# Shorter contours are not decoded. OpenCV's floor is 0.03 × the image's larger side (10 points in a 320×240
# frame, 5 in a small window): the textured ground's many short contours were most of the detector's time. A
# contour of 16 points bounds a square of side ≤ 4 px (≤ 5.7 px at 45°), under 1 px per cell of a 4×4 marker.
# Measured on three camera-mode landings' 700 searches (windows, whole frames, rectified and upsampled views):
# the same markers at the same corners as without the floor, 11–27 % less time.
_MIN_CONTOUR_POINTS = 16
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 0.01)


def _mean_side(corners: FloatArray) -> float:
    """The mean side (px) of a quadrilateral's four corners (4×2, in order). The same arithmetic as
    mean(norm(c − roll(c, 1), axis=1)), without numpy's generic paths (a third of the cost; called per
    marker and search)."""
    d = corners - corners[_PREVIOUS_CORNER]
    return float(np.sqrt((d * d).sum(axis=1)).sum() / 4.0)  # .mean()'s sum and division, without its dispatch


_PREVIOUS_CORNER = np.array([3, 0, 1, 2])


def _mean_sides(corners: FloatArray) -> FloatArray:
    """``_mean_side`` of each of k quadrilaterals (k×4×2), the same arithmetic in one pass."""
    d = corners - corners[:, _PREVIOUS_CORNER]
    out: FloatArray = np.sqrt((d * d).sum(axis=2)).sum(axis=1) / 4.0  # as .mean(axis=1)
    return out


_LATTICE_K = 17  # the rectified view's map is projected on a K×K lattice of virtual pixels, then interpolated
_LATTICES: dict[int, FloatArray] = {}


def _rectified_lattice(n: int) -> FloatArray:
    """The lattice of an n×n rectified view: per point (u − (n−1)/2, v − (n−1)/2, 1), row-major (v, u)."""
    out = _LATTICES.get(n)
    if out is None:
        grid = np.linspace(-0.5, n - 0.5, _LATTICE_K)
        gu, gv = np.meshgrid(grid, grid)
        out = np.column_stack([gu.ravel() - (n - 1) / 2.0, gv.ravel() - (n - 1) / 2.0, np.ones(gu.size)])
        out.setflags(write=False)
        _LATTICES[n] = out
    return out


def _frame_looking_along(axis: FloatArray) -> FloatArray:
    """A rotation (3×3, columns x, y, z) whose z is ``axis`` (unit) and whose x stays near the camera's x."""
    # In float arithmetic (the same operations as with numpy's cross and norm, without their per-call cost).
    a0, a1, a2 = (float(v) for v in axis)
    n = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    z0, z1, z2 = a0 / n, a1 / n, a2 / n
    r0, r1 = (1.0, 0.0) if abs(z0) < 0.9 else (0.0, 1.0)
    d = r0 * z0 + r1 * z1
    x0, x1, x2 = r0 - d * z0, r1 - d * z1, -d * z2
    m = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    x0, x1, x2 = x0 / m, x1 / m, x2 / m
    y0, y1, y2 = z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0
    return np.array([[x0, y0, z0], [x1, y1, z1], [x2, y2, z2]])


def _refine_corners(img: NDArray[np.uint8], pts: FloatArray) -> FloatArray:
    """Corners found at half resolution, refined on the full-resolution image (window ≈ a tenth of the side,
    3–6 px half-width, ArUco's own sub-pixel refinement window)."""
    side = _mean_side(pts)
    half = int(min(6, max(3, side / 10.0)))
    h, w = img.shape[:2]
    (lo_x, lo_y), (hi_x, hi_y) = pts.min(axis=0).tolist(), pts.max(axis=0).tolist()
    if not (lo_x >= half + 1 and lo_y >= half + 1 and hi_x < w - half - 1 and hi_y < h - half - 1):
        return pts  # too near the border to refine: keep the half-resolution corners (±0.5 px)
    refined = cv2.cornerSubPix(img, pts.astype(np.float32).reshape(-1, 1, 2), (half, half), (-1, -1),
                               _SUBPIX_CRITERIA)
    return np.asarray(refined, dtype=np.float64).reshape(4, 2)


@dataclass
class TargetTracker:
    """Applies the hold policy over time on top of per-frame detections (bearings in NED)."""

    hold_s: float = HOLD_S
    propagate_s: float = PROPAGATE_S
    propagate_max_s: float = PROPAGATE_MAX_S
    flow_error: float = FLOW_ERROR
    max_error: float = MAX_ERROR

    def __post_init__(self) -> None:
        self._bearing: FloatArray | None = None
        self._time_s = -math.inf
        self._frozen_since_s: float | None = None
        self.error = 0.0  # E: the carried bearing's position error in units of the current height

    def reset(self) -> None:
        """Forget the target."""
        self._bearing = None
        self._time_s = -math.inf
        self.error = 0.0

    def update(self, time_s: float, detected_ned: FloatArray | None, ground_u: FloatArray | None
               ) -> tuple[FloatArray | None, TargetSource, float]:
        """(bearing, source, age) for this frame; ``ground_u`` = Δ/h of the ground fit since the last frame."""
        if detected_ned is not None:
            self._bearing, self._time_s, self._frozen_since_s = detected_ned, time_s, None
            self.error = 0.0
            return detected_ned, TargetSource.DETECTED, 0.0
        age = time_s - self._time_s
        if self._bearing is None or age > max(self.propagate_s, self.propagate_max_s):
            self._bearing = None
            return None, TargetSource.NONE, age
        b = self._bearing
        if ground_u is not None and b[2] > 1e-3:
            shrink = 1.0 - float(ground_u[2])  # h_now / h_then
            # A horizontal step's error moves the target by ε|u_xy|; a vertical one's scales its offset
            # (|b_xy|/b_z in units of the height) by ε|u_z|.
            offset = math.hypot(float(b[0]), float(b[1])) / float(b[2])
            step = math.hypot(float(ground_u[0]), float(ground_u[1])) + offset * abs(float(ground_u[2]))
            error = (self.error + self.flow_error * step) / max(shrink, 1e-9)
            if not shrink > 0.0 or (age > self.propagate_s and error > self.max_error):
                self._bearing = None  # dead reckoning no longer good enough
                return None, TargetSource.NONE, age
            moved = b / b[2] - ground_u
            self._bearing = moved / np.linalg.norm(moved)
            self._frozen_since_s = None
            self.error = error
            return self._bearing, TargetSource.PROPAGATED, age
        # No flow to move it: the bearing is only as good as the vehicle is still; keep it briefly.
        if self._frozen_since_s is None:
            self._frozen_since_s = time_s
        if time_s - self._frozen_since_s > self.hold_s:
            self._bearing = None
            return None, TargetSource.NONE, age
        return b, TargetSource.HELD, age
