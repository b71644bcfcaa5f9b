"""The client's camera model: pixel ↔ unit bearing, from an OpenCV-convention calibration file.

A camera file (configs/camera/NAME.yaml, format in the camera contract) gives ``model`` — ``pinhole`` (OpenCV's
radial–tangential distortion, k1 k2 p1 p2 k3, as ``cv2.undistortPoints``) or ``fisheye`` (OpenCV's equidistant
model, k1..k4, as ``cv2.fisheye``) — the 3×3 camera matrix (pixels), the distortion coefficients, the image
size, the frame rate and the mounting ``body_from_camera_q`` (w, x, y, z: rotates camera-frame vectors into the
body FRD frame). Camera frame: x right, y down, z along the optical axis.

The fisheye unprojection is done here rather than with ``cv2.fisheye.undistortPoints``: that function returns
normalized image coordinates x/z, y/z, which do not exist for rays 90° or more from the axis, and a 200° lens
sees such rays. We invert θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸) by Newton's method and build the bearing
from θ directly (sin θ, cos θ), which is valid up to θ = 180°.

A scenario's ``camera:`` section may name a file (``file: fisheye-320``, default ``pinhole-320``) and override
any key of the camera file; the ``render`` key (the renderer's image settings) is the renderer's and ignored
here; any other key is an error.

Independent of sitl_mock's own implementation of the same file format (the two packages share no code).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray
from pydantic import ConfigDict

from offboard.config import ConfigError, config_dir, read_yaml, validate_as
from offboard.vision import kernels
from offboard.vision.attitude import matrix

_STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
DEFAULT_CAMERA = "pinhole-320"
MIN_IMAGE_PX = 16  # smaller images are refused: nothing to track or render (and numpy's gradients fail)

# Scenario camera-section keys that belong to the renderer (image effects), not to the camera model.
RENDERER_KEYS = frozenset({"render"})
DEFAULT_BODY_FROM_CAMERA_Q = (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))
"""Looking straight down, image up = body forward: camera z = body z, camera x = body y, camera y = −body x."""

FloatArray = NDArray[np.float64]

_TABLES: dict[CameraModel, FloatArray] = {}  # bearing tables by camera (frozen dataclass: hashable)
_NEWTON_ITERATIONS = 12  # θ converges to 1e-12 rad in < 8 for any realistic k1..k4
_SCALAR_MAX_POINTS = 16  # fisheye unprojection of fewer points runs in float arithmetic (see below)


@dataclass(frozen=True)
class _CameraFile:
    __pydantic_config__ = _STRICT
    name: str
    model: Literal["pinhole", "fisheye"]
    image_width: int
    image_height: int
    camera_matrix: tuple[float, float, float, float, float, float, float, float, float]
    distortion_coefficients: tuple[float, ...]
    body_from_camera_q: tuple[float, float, float, float] = DEFAULT_BODY_FROM_CAMERA_Q
    frame_rate_hz: float = 30.0


@dataclass(frozen=True, eq=True)
class CameraModel:
    """A calibrated central camera. Pixel coordinates are OpenCV's (x right, y down, origin at the centre of
    the top-left pixel); bearings are unit 3-vectors in the camera frame."""

    name: str
    model: Literal["pinhole", "fisheye"]
    width_px: int
    height_px: int
    camera_matrix: tuple[float, ...]  # row-major 3×3
    distortion: tuple[float, ...]
    body_from_camera_q: tuple[float, float, float, float]
    frame_rate_hz: float

    @property
    def K(self) -> FloatArray:
        """The 3×3 camera matrix."""
        return np.array(self.camera_matrix, dtype=np.float64).reshape(3, 3)

    @property
    def body_from_camera(self) -> FloatArray:
        """Rotation matrix camera frame → body FRD."""
        return matrix(self.body_from_camera_q)

    # -- pixels to bearings -------------------------------------------------------------------------------
    def unproject(self, pixels: FloatArray) -> FloatArray:
        """Unit bearings (N×3, camera frame) of pixel coordinates (N×2). Rays beyond 90° come out right for
        the fisheye; for the pinhole every bearing has z > 0."""
        pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        if pts.shape[0] == 0:
            return np.zeros((0, 3))
        if self.model == "pinhole":
            return self._unproject_pinhole(pts)
        return self._unproject_fisheye(pts)

    def _unproject_pinhole(self, pts: FloatArray) -> FloatArray:
        # OpenCV runs 5 iterations unless given criteria; iterate to convergence (see its note).
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-9)
        und = cv2.undistortPoints(pts.reshape(-1, 1, 2), self.K, np.array(self.distortion), None, None, None,
                                  criteria).reshape(-1, 2)
        rays = np.column_stack([und, np.ones(len(und))])
        out: FloatArray = rays / np.linalg.norm(rays, axis=1, keepdims=True)
        return out

    def _unproject_fisheye(self, pts: FloatArray) -> FloatArray:
        if len(pts) <= _SCALAR_MAX_POINTS:
            return self._unproject_fisheye_scalar(pts)
        k_inv = np.linalg.inv(self.K)
        xy = (np.column_stack([pts, np.ones(len(pts))]) @ k_inv.T)[:, :2]
        theta_d = np.hypot(xy[:, 0], xy[:, 1])
        k1, k2, k3, k4 = self.distortion
        theta = theta_d.copy()
        for _ in range(_NEWTON_ITERATIONS):
            t2 = theta * theta
            f = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d
            df = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
            theta = theta - f / df
            if float(np.max(np.abs(f), initial=0.0)) < 1e-13:  # quadratic convergence: usually 3–4 steps
                break
        theta = np.clip(theta, 0.0, math.pi)
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(theta_d > 1e-12, np.sin(theta) / theta_d, 1.0)
        out: FloatArray = np.column_stack([xy[:, 0] * s, xy[:, 1] * s, np.cos(theta)])
        return out

    def _unproject_fisheye_scalar(self, pts: FloatArray) -> FloatArray:
        """The same Newton inversion per point in float arithmetic: for a marker's four corners numpy's
        per-call overhead over 12 iterations costs ~0.1 ms, this ~10 µs."""
        fx, skew, cx, _, fy, cy = self.camera_matrix[:6]
        if kernels.ENABLED:  # the Newton steps compiled, the same arithmetic (kernels.py); hypot stays CPython's
            xyt = []
            for u, v in pts.tolist():
                y = (v - cy) / fy
                x = (u - cx - skew * y) / fx
                xyt.append((x, y, math.hypot(x, y)))
            rays = np.empty((len(xyt), 3))
            kernels.fisheye_newton(np.array(xyt).reshape(-1, 3), self._dist_array, _NEWTON_ITERATIONS, rays)
            return rays
        k1, k2, k3, k4 = self.distortion
        d1, d2, d3 = 3 * k1, 5 * k2, 7 * k3  # the derivative's coefficients, hoisted (the same values)
        out = []
        for u, v in pts.tolist():
            y = (v - cy) / fy
            x = (u - cx - skew * y) / fx
            theta_d = math.hypot(x, y)
            theta = theta_d
            for _ in range(_NEWTON_ITERATIONS):
                t2 = theta * theta
                f = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d
                df = 1 + t2 * (d1 + t2 * (d2 + t2 * (d3 + t2 * 9 * k4)))
                theta = theta - f / df
                if abs(f) < 1e-13:
                    break
            theta = min(max(theta, 0.0), math.pi)
            sc = math.sin(theta) / theta_d if theta_d > 1e-12 else 1.0
            out.append((x * sc, y * sc, math.cos(theta)))
        arr: FloatArray = np.array(out).reshape(-1, 3)
        return arr

    # -- bearings to pixels -------------------------------------------------------------------------------
    def project(self, bearings: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Pixels (N×2) of camera-frame directions (N×3, any length), and which of them the lens can image
        (pinhole: z > 0; fisheye: any direction except straight back) and fall inside the image."""
        b = np.asarray(bearings, dtype=np.float64).reshape(-1, 3)
        k00, k01, k02, k11, k12 = self._k_floats
        bx, by = b[:, 0], b[:, 1]
        if self.model == "pinhole":
            z = b[:, 2]
            ok = z > 1e-9
            zs = np.where(ok, z, 1.0)
            x, y = bx / zs, by / zs
            k1, k2, p1, p2, k3 = self.distortion
            r2 = x * x + y * y
            radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
            xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
            yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        else:
            r = np.hypot(bx, by)
            theta = np.arctan2(r, b[:, 2])
            if kernels.ENABLED:  # the rest in one compiled loop, the same arithmetic (kernels.py)
                pix = np.empty((len(b), 2))
                inside_k = np.empty(len(b), np.bool_)
                kernels.fisheye_pixels(b, r, theta, self._dist_array, self._k_array, self._fisheye_bounds, pix,
                                       inside_k)
                return pix, inside_k
            ok = theta < math.pi - 1e-6
            k1, k2, k3, k4 = self.distortion
            t2 = theta * theta
            # theta (1 + t2 (k1 + t2 (k2 + t2 (k3 + t2 k4)))), Horner's steps in place (the same operations).
            theta_d = t2 * k4
            theta_d += k3
            theta_d *= t2
            theta_d += k2
            theta_d *= t2
            theta_d += k1
            theta_d *= t2
            theta_d += 1
            theta_d *= theta
            scale = np.ones_like(r)
            np.divide(theta_d, r, out=scale, where=r > 1e-12)  # 1 on the axis
            xd, yd = bx * scale, by * scale
        pix = np.empty((len(b), 2))
        u = np.add(k00 * xd + k01 * yd, k02, out=pix[:, 0])
        v = np.add(k11 * yd, k12, out=pix[:, 1])
        inside = ok  # (this call's own: and-ed in place)
        inside &= u >= -0.5
        inside &= v >= -0.5
        inside &= u <= self.width_px - 0.5
        inside &= v <= self.height_px - 0.5
        return pix, inside

    def bearing_table(self) -> FloatArray:
        """Unit bearings of every pixel centre (H×W×3, camera frame), computed once and cached."""
        table = _TABLES.get(self)
        if table is None:
            v, u = np.mgrid[0:self.height_px, 0:self.width_px]
            px = np.column_stack([u.ravel(), v.ravel()]).astype(np.float64)
            table = self.unproject(px).reshape(self.height_px, self.width_px, 3)
            _TABLES[self] = table
        return table

    @cached_property
    def _table(self) -> FloatArray:
        # Per instance: the shared cache's lookup hashes every field of the model (~20 µs a call).
        return self.bearing_table()

    @cached_property
    def _k_floats(self) -> tuple[float, float, float, float, float]:
        # K's entries (fx, skew, cx, fy, cy) as floats: the arithmetic of K[i, j] · array without building K.
        fx, skew, cx, _, fy, cy = (float(c) for c in self.camera_matrix[:6])
        return fx, skew, cx, fy, cy

    @cached_property
    def _flat_table(self) -> FloatArray:
        return self._table.reshape(-1, 3)

    @cached_property
    def _dist_array(self) -> FloatArray:
        return np.array(self.distortion, np.float64)

    @cached_property
    def _k_array(self) -> FloatArray:
        return np.array(self._k_floats, np.float64)

    @cached_property
    def _fisheye_bounds(self) -> FloatArray:
        # project()'s limits: the largest θ imaged, the last pixel edges (x, y).
        return np.array([math.pi - 1e-6, self.width_px - 0.5, self.height_px - 0.5])

    @cached_property
    def _neighbours(self) -> NDArray[np.intp]:
        # Flat-index offsets of a pixel's bilinear neighbours (a column: itself, right, below, below right).
        return np.array([[0], [1], [self.width_px], [self.width_px + 1]], np.intp)

    def unproject_interpolated(self, pixels: FloatArray) -> FloatArray:
        """``unproject`` by bilinear interpolation in ``bearing_table`` (renormalized): ~10× faster for the
        estimator's hundred points a frame; the error is below 1e-5 rad (0.002 px) for these lenses."""
        flat = self._flat_table
        w = self.width_px
        pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        if kernels.ENABLED:  # one compiled loop, the same arithmetic (kernels.py); NaN pixels take numpy's path
            out = np.empty((len(pts), 3))
            if kernels.bilinear_bearings(pts, flat, w, self.height_px, out):
                out /= np.sqrt(np.einsum("ni,ni->n", out, out))[:, None]
                return out
        # np.clip's arithmetic (NaN stays NaN), without its dispatch.
        x = np.minimum(np.maximum(pts[:, 0], 0.0), w - 1.000001)
        y = np.minimum(np.maximum(pts[:, 1], 0.0), self.height_px - 1.000001)
        x0, y0 = x.astype(np.intp), y.astype(np.intp)
        fx, fy = (x - x0)[:, None], (y - y0)[:, None]
        gx = 1 - fx
        i = y0 * w + x0  # the four neighbours by flat index (the table is row-major), taken in one call
        # Neighbour-major (4×N×3): each neighbour's bearings contiguous, so the blend's products run on
        # contiguous rows (measured ~30 % faster than on the strided rows of N×4×3).
        t = flat.take((i + self._neighbours).ravel(), axis=0).reshape(4, -1, 3)
        b: FloatArray = (t[0] * gx + t[1] * fx) * (1 - fy) + (t[2] * gx + t[3] * fx) * fy
        b /= np.sqrt(np.einsum("ni,ni->n", b, b))[:, None]
        return b

    def pixel_scale_rad(self) -> float:
        """Angle subtended by one pixel at the image centre (rad): converts pixel noise to bearing noise."""
        return 1.0 / float(self.camera_matrix[0])


# -- loading ------------------------------------------------------------------------------------------------

def parse_camera(data: Any, source: str) -> CameraModel:
    """Validate a camera document (as YAML gives it); raise ConfigError naming ``source`` and the key."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: (top level): expected a mapping of camera keys")
    raw: _CameraFile = validate_as(_CameraFile, data, source)
    if raw.image_width < MIN_IMAGE_PX or raw.image_height < MIN_IMAGE_PX:
        raise ConfigError(f"{source}: image_width: image size must be at least {MIN_IMAGE_PX} px each way, got "
                          f"{raw.image_width}×{raw.image_height}")
    K = np.array(raw.camera_matrix).reshape(3, 3)
    if not (K[0, 0] > 0 and K[1, 1] > 0 and K[1, 0] == 0 and K[2, 0] == 0 and K[2, 1] == 0 and K[2, 2] == 1):
        raise ConfigError(f"{source}: camera_matrix: expected [fx, s, cx, 0, fy, cy, 0, 0, 1] with fx, fy > 0")
    n_dist = {"pinhole": (5,), "fisheye": (4,)}[raw.model]
    if len(raw.distortion_coefficients) not in n_dist:
        raise ConfigError(f"{source}: distortion_coefficients: {raw.model} takes {' or '.join(map(str, n_dist))} "
                          f"coefficients, got {len(raw.distortion_coefficients)}")
    qn = math.sqrt(sum(c * c for c in raw.body_from_camera_q))
    if abs(qn - 1.0) > 1e-3:
        raise ConfigError(f"{source}: body_from_camera_q: not a unit quaternion (norm {qn:.6f})")
    if not raw.frame_rate_hz > 0.0:
        raise ConfigError(f"{source}: frame_rate_hz: must be > 0")
    q = tuple(c / qn for c in raw.body_from_camera_q)
    return CameraModel(raw.name, raw.model, raw.image_width, raw.image_height, raw.camera_matrix,
                       raw.distortion_coefficients, (q[0], q[1], q[2], q[3]), raw.frame_rate_hz)


def camera_path(name_or_path: str) -> Path:
    """configs/camera/NAME.yaml for a bare name, else the path itself."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        return path
    return config_dir() / "camera" / f"{name_or_path}.yaml"


def load_camera(name_or_path: str = DEFAULT_CAMERA) -> CameraModel:
    """A camera file by name (configs/camera/NAME.yaml) or path."""
    path = camera_path(name_or_path)
    return parse_camera(read_yaml(path), str(path))


def camera_from_section(section: dict[str, Any], source: str) -> CameraModel:
    """The camera a scenario's ``camera:`` section describes: ``file`` (default pinhole-320) with any camera
    key overridden; renderer keys (RENDERER_KEYS) are not the camera model's and are skipped."""
    name = section.get("file", DEFAULT_CAMERA)
    if not isinstance(name, str):
        raise ConfigError(f"{source}: camera.file: expected a camera file name")
    path = camera_path(name)
    base = read_yaml(path)
    if not isinstance(base, dict):
        raise ConfigError(f"{path}: (top level): expected a mapping of camera keys")
    overrides = {k: v for k, v in section.items() if k != "file" and k not in RENDERER_KEYS}
    unknown = sorted(set(overrides) - {f for f in _CameraFile.__dataclass_fields__})
    if unknown:
        raise ConfigError(f"{source}: camera.{unknown[0]}: unknown key")
    return parse_camera({**base, **overrides}, f"{source} (camera: {path.name})" if overrides else str(path))
