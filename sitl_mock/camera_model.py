"""Camera models for the renderer: OpenCV pinhole (radial-tangential) and OpenCV fisheye (equidistant).

Conventions are OpenCV's, so a real calibration drops in (format in docs/camera.md and configs/camera/):
``camera_matrix`` is the row-major 3×3 K in pixels, ``distortion_coefficients`` are cv2's (k1 k2 p1 p2 k3)
for ``pinhole`` and cv2.fisheye's (k1 k2 k3 k4) for ``fisheye``. Pixel centres sit at integer coordinates
(OpenCV's convention: the top-left pixel's centre is (0, 0)).

Camera frame: x right, y down, z along the optical axis. ``body_from_camera_q`` (w, x, y, z) rotates camera
vectors into the body FRD frame.

The fisheye is equidistant, θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸), with θ the angle from the optical
axis. cv2.fisheye computes θ = atan(r/z), which folds every ray behind the image plane (z < 0) onto one in
front, so a lens wider than 180° cannot go through it. Here θ = atan2(√(x²+y²), z) ∈ [0, π], and the inverse
solves the polynomial for θ by Newton's method; both agree with cv2.fisheye wherever cv2's is defined (z > 0),
which tests/render pins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
import numpy.typing as npt

from sitl_mock.config import STRICT, ConfigError, config_dir, parse_as, read_yaml
from sitl_mock.geometry import Quat

FloatArray = npt.NDArray[np.float64]
Float32Array = npt.NDArray[np.float32]

CameraKind = Literal["pinhole", "fisheye"]
MIN_IMAGE_PX = 16  # smaller images are refused: nothing to track or render (and numpy's gradients fail)

DEFAULT_BODY_FROM_CAMERA_Q: Quat = (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))
"""Looking straight down, image up = body forward: camera z = body z, camera x = body y, camera y = −body x."""

_NEWTON_ITERATIONS = 20  # fisheye inverse: converges to 1e-12 rad in < 8 for calibrations that are monotonic


@dataclass(frozen=True)
class _CameraFile:
    """The camera file's schema (configs/camera/*.yaml); see docs/camera.md."""

    __pydantic_config__ = STRICT
    name: str
    model: CameraKind
    image_width: int
    image_height: int
    camera_matrix: tuple[float, float, float, float, float, float, float, float, float]
    distortion_coefficients: tuple[float, ...]
    body_from_camera_q: tuple[float, float, float, float] = DEFAULT_BODY_FROM_CAMERA_Q
    frame_rate_hz: float = 30.0


@dataclass(frozen=True)
class CameraModel:
    """A calibrated camera: intrinsics, distortion, mounting and frame rate. Pure; methods take numpy arrays.

    ``camera_matrix`` is row-major 3×3 (fx 0 cx / 0 fy cy / 0 0 1), pixels. ``distortion_coefficients``: 5
    for pinhole, 4 for fisheye. ``body_from_camera_q`` rotates camera-frame vectors into body FRD.
    """

    name: str
    model: CameraKind
    image_width: int
    image_height: int
    camera_matrix: tuple[float, ...]
    distortion_coefficients: tuple[float, ...]
    body_from_camera_q: Quat = DEFAULT_BODY_FROM_CAMERA_Q
    frame_rate_hz: float = 30.0
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False, hash=False)

    @property
    def K(self) -> FloatArray:
        """The 3×3 camera matrix."""
        return np.array(self.camera_matrix, dtype=np.float64).reshape(3, 3)

    @property
    def D(self) -> FloatArray:
        """Distortion coefficients as cv2 wants them (1×N)."""
        return np.array(self.distortion_coefficients, dtype=np.float64).reshape(1, -1)

    @property
    def body_from_camera(self) -> FloatArray:
        """3×3 rotation matrix taking camera-frame vectors to body FRD."""
        return rotation_matrix(self.body_from_camera_q)

    # --- projection -------------------------------------------------------------------------------------

    def project(self, points_cam: npt.ArrayLike) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        """Project camera-frame points (N×3, any scale) to pixels (N×2).

        Returns (pixels, valid). A pinhole point is valid when z > 0; a fisheye point whenever it is not at the
        origin (any direction, including behind the image plane). Invalid rows hold NaN.
        """
        p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        fx, _, cx, _, fy, cy = self.camera_matrix[:6]
        skew = self.camera_matrix[1]
        if self.model == "pinhole":
            valid = p[:, 2] > 1e-12
            z = np.where(valid, p[:, 2], 1.0)
            a, b = p[:, 0] / z, p[:, 1] / z
            k1, k2, p1, p2, k3 = self.distortion_coefficients
            r2 = a * a + b * b
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            xd = a * radial + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a)
            yd = b * radial + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b
        else:
            rho = np.hypot(p[:, 0], p[:, 1])
            valid = (rho > 0.0) | (p[:, 2] > 0.0)
            theta = np.arctan2(rho, p[:, 2])
            k1, k2, k3, k4 = self.distortion_coefficients
            t2 = theta * theta
            theta_d = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
            safe = np.where(rho > 0.0, rho, 1.0)
            xd = np.where(rho > 0.0, theta_d * p[:, 0] / safe, 0.0)
            yd = np.where(rho > 0.0, theta_d * p[:, 1] / safe, 0.0)
        uv = np.stack([fx * xd + skew * yd + cx, fy * yd + cy], axis=1)
        uv[~valid] = np.nan
        return uv, valid

    def unproject(self, pixels: npt.ArrayLike) -> FloatArray:
        """Unit rays (N×3, camera frame) through pixels (N×2). Pinhole rays have z > 0; fisheye rays may not."""
        uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        if self.model == "pinhole":
            # The iterative undistortion with a tight criterion: the default 5 iterations leave ~0.1 px error
            # in the corners of a wide lens.
            criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
            n = cv2.undistortPoints(uv.reshape(-1, 1, 2), self.K, self.D, None, None, None, criteria)
            n = n.reshape(-1, 2)
            rays = np.column_stack([n[:, 0], n[:, 1], np.ones(len(n))])
        else:
            fx, skew, cx, _, fy, cy = self.camera_matrix[:6]
            yd = (uv[:, 1] - cy) / fy
            xd = (uv[:, 0] - cx - skew * yd) / fx
            theta_d = np.hypot(xd, yd)
            theta = _solve_fisheye_theta(theta_d, self.distortion_coefficients)
            safe = np.where(theta_d > 0.0, theta_d, 1.0)
            s = np.sin(theta) / safe
            rays = np.column_stack([xd * s, yd * s, np.cos(theta)])
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        return rays

    # --- per-pixel precomputation -------------------------------------------------------------------------

    def pixel_rays(self) -> Float32Array:
        """Unit rays of every pixel centre, H×W×3 float32, camera frame (computed once, cached; read-only)."""
        rays = self._cache.get("rays")
        if rays is None:
            u, v = np.meshgrid(np.arange(self.image_width), np.arange(self.image_height))
            uv = np.column_stack([u.ravel(), v.ravel()]).astype(np.float64)
            rays = self.unproject(uv).reshape(self.image_height, self.image_width, 3).astype(np.float32)
            rays.setflags(write=False)
            self._cache["rays"] = rays
        return np.asarray(rays, np.float32)

    def pixel_angle_rad(self) -> Float32Array:
        """Angular size of every pixel (rad, H×W float32): √(solid angle), from the ray grid's differentials."""
        ang = self._cache.get("pixel_angle")
        if ang is None:
            rays = self.pixel_rays().astype(np.float64)
            du = np.gradient(rays, axis=1)
            dv = np.gradient(rays, axis=0)
            ang = np.sqrt(np.linalg.norm(np.cross(du, dv), axis=2)).astype(np.float32)
            ang.setflags(write=False)
            self._cache["pixel_angle"] = ang
        return np.asarray(ang, np.float32)


def _solve_fisheye_theta(theta_d: FloatArray, k: tuple[float, ...]) -> FloatArray:
    """θ with θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸) = θ_d, by Newton from θ = θ_d, clamped to [0, π]."""
    k1, k2, k3, k4 = k
    theta = np.clip(theta_d.copy(), 0.0, math.pi)
    for _ in range(_NEWTON_ITERATIONS):
        t2 = theta * theta
        f = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d
        df = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))
        step = f / np.where(np.abs(df) > 1e-9, df, 1e-9)
        theta = np.clip(theta - step, 0.0, math.pi)
        if float(np.max(np.abs(step), initial=0.0)) < 1e-13:
            break
    return theta


def rotation_matrix(q: tuple[float, ...]) -> FloatArray:
    """3×3 rotation matrix of a unit quaternion (w, x, y, z) (the one geometry.rotate applies)."""
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


# --- loading ------------------------------------------------------------------------------------------------


def camera_from_mapping(data: Any, source: str, prefix: str = "") -> CameraModel:
    """Validate a camera document (the camera file format) into a CameraModel; ConfigError names file + key."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: {prefix or '(top level)'}: expected a mapping of camera keys")
    raw = parse_as(_CameraFile, data, source, prefix)
    p = f"{prefix}." if prefix else ""
    want = 5 if raw.model == "pinhole" else 4
    if len(raw.distortion_coefficients) != want:
        raise ConfigError(
            f"{source}: {p}distortion_coefficients: a {raw.model} camera takes {want} coefficients, "
            f"got {len(raw.distortion_coefficients)}"
        )
    if not (MIN_IMAGE_PX <= raw.image_width <= 8192 and MIN_IMAGE_PX <= raw.image_height <= 8192):
        raise ConfigError(f"{source}: {p}image_width: image size must be {MIN_IMAGE_PX}..8192 px, got "
                          f"{raw.image_width}×{raw.image_height}")
    k = raw.camera_matrix
    if not (k[0] > 0.0 and k[4] > 0.0 and k[3] == 0.0 and k[6] == 0.0 and k[7] == 0.0 and k[8] == 1.0):
        raise ConfigError(f"{source}: {p}camera_matrix: expected [fx, s, cx, 0, fy, cy, 0, 0, 1] with fx, fy > 0")
    qn = math.sqrt(sum(c * c for c in raw.body_from_camera_q))
    if abs(qn - 1.0) > 1e-3:
        raise ConfigError(f"{source}: {p}body_from_camera_q: not a unit quaternion (norm {qn:.6f})")
    if not raw.frame_rate_hz > 0.0:
        raise ConfigError(f"{source}: {p}frame_rate_hz: must be > 0")
    q = tuple(c / qn for c in raw.body_from_camera_q)
    if raw.model == "fisheye":
        _check_fisheye_monotonic(raw, source, p)
    return CameraModel(
        name=raw.name,
        model=raw.model,
        image_width=raw.image_width,
        image_height=raw.image_height,
        camera_matrix=tuple(float(c) for c in raw.camera_matrix),
        distortion_coefficients=tuple(float(c) for c in raw.distortion_coefficients),
        body_from_camera_q=(q[0], q[1], q[2], q[3]),
        frame_rate_hz=raw.frame_rate_hz,
    )


def _check_fisheye_monotonic(raw: _CameraFile, source: str, p: str) -> None:
    """Reject a fisheye whose θ → θ_d is not increasing over the image (the inverse would be ambiguous)."""
    fx, _, cx, _, fy, cy = raw.camera_matrix[:6]
    corners_rad = max(
        math.hypot((u - cx) / fx, (v - cy) / fy) for u in (0, raw.image_width) for v in (0, raw.image_height)
    )
    k1, k2, k3, k4 = raw.distortion_coefficients
    for theta in np.linspace(0.0, math.pi, 721):
        t2 = theta * theta
        if theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) > corners_rad:
            return
        if 1.0 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4))) <= 0.0:
            raise ConfigError(
                f"{source}: {p}distortion_coefficients: the fisheye mapping folds back at θ = "
                f"{math.degrees(theta):.1f}° inside the image"
            )


def resolve_camera_path(name_or_path: str) -> Path:
    """A camera file: a path as given if it exists, else configs/camera/<name>.yaml."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    return config_dir() / "camera" / f"{name_or_path}.yaml"


def load_camera(name_or_path: str | Path) -> CameraModel:
    """Read a camera file (a path, or a name under configs/camera/)."""
    path = resolve_camera_path(str(name_or_path))
    return camera_from_mapping(read_yaml(path), str(path))


CAMERA_KEYS = frozenset(f.name for f in fields(_CameraFile))
DEFAULT_CAMERA = "pinhole-320"


def camera_from_section(section: dict[str, Any], source: str, prefix: str = "camera") -> CameraModel:
    """The camera a scenario's ``camera:`` section describes.

    Accepted keys: ``file`` (a name under configs/camera/ or a path; default pinhole-320) and any key of the
    camera file format, which overrides the file's value. Renderer keys (``render``) are read by
    render.render_settings_from_section, not here, and are ignored.
    """
    sec = {k: v for k, v in section.items() if k != "render"}
    file = sec.pop("file", DEFAULT_CAMERA)
    if not isinstance(file, str):
        raise ConfigError(f"{source}: {prefix}.file: expected a camera name or path")
    unknown = sorted(set(sec) - CAMERA_KEYS)
    if unknown:
        raise ConfigError(f"{source}: {prefix}.{unknown[0]}: unknown key")
    path = resolve_camera_path(file)
    base = read_yaml(path)
    if not isinstance(base, dict):
        raise ConfigError(f"{path}: (top level): expected a mapping of camera keys")
    cam = camera_from_mapping(base, str(path))
    if not sec:
        return cam
    merged = dict(base)
    merged.update(sec)
    return camera_from_mapping(merged, source, prefix)


def with_size(camera: CameraModel, width: int, height: int) -> CameraModel:
    """The same lens at another resolution (K scaled; pixel centres stay OpenCV-consistent)."""
    if not (width >= MIN_IMAGE_PX and height >= MIN_IMAGE_PX):
        raise ValueError(f"image size must be at least {MIN_IMAGE_PX} px each way, got {width}×{height}")
    sx, sy = width / camera.image_width, height / camera.image_height
    fx, s, cx, _, fy, cy = camera.camera_matrix[:6]
    k = (fx * sx, s * sx, (cx + 0.5) * sx - 0.5, 0.0, fy * sy, (cy + 0.5) * sy - 0.5, 0.0, 0.0, 1.0)
    return replace(camera, image_width=width, image_height=height, camera_matrix=k, _cache={})
