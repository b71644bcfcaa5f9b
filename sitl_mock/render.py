"""The mock's camera: what a camera on the vehicle sees, by per-pixel ray casting. Pure: state in, pixels out.

Each pixel's unit ray (precomputed once from the camera model, camera frame) is rotated camera → body → NED
by the vehicle's attitude and intersected with the ground plane z = 0 and the scenario's spheres; the nearest
hit wins, and rays that hit nothing see a flat sky. Position is the camera's (VehicleState convention).

Why the textures look the way they do — they must not fake optical flow:
- Ground: a sum of octaves of band-limited, tileable noise (each a 256×256 tile whose spectrum holds
  wavelengths of 4–16 texels, generated once from a seed), texel sizes 1 mm … 4 m in steps of ×4, each octave
  rotated and offset so the tiles never line up. The texture is a function of the ground point only; what the
  pixel sees of it is weighted by the pixel's footprint on the ground,
  footprint = range · pixel angle / cos(incidence): an octave's weight ramps linearly in log2(texel /
  footprint) from 0 (a texel smaller than 1/√2 pixel, where it would alias) to 1 (2√2 pixels per texel).
  The weight is a continuous function of the pose, so descending changes the picture smoothly (no mip level
  pops), and the octaves are spaced exactly one ramp width apart, so the total contrast stays about constant
  from 20 m to touchdown. Bilinear sampling of a band-limited tile is exact enough below the fade.
- Landing marker: an ArUco marker (cv2.aruco, DICT_4X4_50 id 0 by default) of side ``marker_size_m`` (the
  black square, ArUco's convention) centred on the target, axis-aligned: marker image right = east, image
  down = south, so a level camera at yaw 0 with the default mounting sees it upright. A white quiet zone one
  cell wide surrounds it; cells and quiet zone are printed at ``marker_black_dn``/``marker_white_dn``. It is
  sampled from a mip pyramid (one atlas image) with trilinear blending by footprint (continuous again), and
  blended over the ground by the exact box coverage of the pixel's footprint, so its edges antialias into
  the ground. The print has a fine texture (``marker_texture_dn``): the ground's tiles at the three finest
  texel sizes, own rotations and offsets, faded by footprint like the ground, so that near touchdown, where
  the marker fills the view, a tracker finds corners on it; higher up it averages out.
- Spheres: a texture fixed to the sphere — a sum of 3-D cosines of the hit point relative to the centre, in
  four wavelength bands from r/24 to r/1.5 with six evenly spread directions each (no stripes), each faded by
  the footprint like the ground octaves — on a Lambert-shaded base with a fixed sun (the shading moves with
  the sphere, not the camera).
- Optional sensor effects (RenderSettings): exposure gain and a sinusoidal exposure flicker, Gaussian blur,
  Gaussian pixel noise (seeded by the settings' seed and the state's time: the same state renders the same
  frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple, cast

import cv2
import numpy as np
import numpy.typing as npt

from sitl_mock.camera_model import CameraModel, camera_from_section, rotation_matrix
from sitl_mock.config import STRICT, ConfigError, parse_as
from sitl_mock.geometry import Vec3, is_finite
from sitl_mock.scenario import Scenario
from sitl_mock.vehicle import VehicleState
from sitl_mock.world import Sphere

F32 = npt.NDArray[np.float32]
U8 = npt.NDArray[np.uint8]
_Layer = tuple[tuple[slice, slice], "npt.NDArray[np.float32]", "npt.NDArray[np.float32]"]
"""A layer over the image: its box (rows, columns), α·luminance and 1 − α on it."""


class _Octave(NamedTuple):
    """A texture octave: texel = A·(ground point + origin) + offset, weight clip(beta + q, 0, 1), from ``tile``.

    Python floats, so that the per-frame bookkeeping (the origin's shift, the boxes' texel extents) is scalar
    arithmetic rather than small numpy calls."""

    a: tuple[float, float, float, float]  # A, row-major: ground (north, east; m) → tile texels (x, y)
    off: tuple[float, float]  # texel offset (x, y)
    beta: float  # weight offset (see _octave_beta)
    tile: F32


def _make_octave(angle_rad: float, offset: npt.NDArray[np.float64], texel_m: float, tile: F32) -> _Octave:
    a = _octave_matrix(angle_rad, texel_m)
    return _Octave((float(a[0, 0]), float(a[0, 1]), float(a[1, 0]), float(a[1, 1])),
                   (float(offset[0]), float(offset[1])), _octave_beta(texel_m), tile)

TILE_TEXELS = 256
OCTAVE_TEXEL_M = (0.001, 0.004, 0.016, 0.064, 0.256, 1.024, 4.096)
"""Texel size of each ground octave (m); features span 4–16 texels, so 4 mm … 64 m."""
_FADE_LO, _FADE_HI = -0.5, 1.5  # log2(pixels per texel) where an octave's weight is 0 and 1
_DECIMATE = True  # evaluate octaves that are smooth over every pixel on a coarse lattice (tests switch it off)
_LATTICE_STEP = 4  # px between lattice points
_SMOOTH_WEIGHT = 2.5  # weight-ramp value (1 = full) from which an octave is smooth enough: ≥ 2^4.5 px per texel
_MIN_RAY_DOWN = 1e-4  # a ray with a smaller downward component is treated as parallel to the ground
_MARKER_CELL_TEXELS = 64  # texels per marker cell at pyramid level 0
MARKER_TEXTURE_OCTAVES = 3
"""The marker's print texture uses the finest ground octaves' texel sizes (1, 4, 16 mm: features 4 mm … 0.26 m),
so it is seen only near touchdown (fisheye-320: below ~2 m; pinhole-320: below ~4 m) and averages out higher up."""
_MARKER_TEXTURE_SEED = 0x4D4B  # second seed word of the marker texture's generator (the ground's draws stay)
_CULL_BLOCK = 16  # px: the blocks a sphere's disc is first tested against (see _draw_spheres)
_SPHERE_BANDS = 4  # sphere texture: wavelength bands of six waves each
_SUN_NED = (0.3, 0.2, -0.93)  # towards the sun (up is −z), normalized below


@dataclass(frozen=True)
class RenderSettings:
    """How the picture is made (the scenario's ``camera.render`` section; all optional).

    Intensities are in digital numbers (DN, 0..255). ``ground_contrast_dn``: σ of each ground octave;
    ``exposure_gain`` multiplies the image; ``exposure_flicker``: relative amplitude of a sinusoidal gain
    change of period ``exposure_flicker_period_s``; ``blur_sigma_px``: Gaussian blur (0 = none);
    ``noise_sigma_dn``: Gaussian pixel noise; ``seed``: texture and noise seed.
    ``marker_black_dn``/``marker_white_dn``: the printed marker's ink and paper (quiet zone too);
    ``marker_texture_dn``: σ of each octave of the print's fine texture (0 = flat cells), which gives a
    tracker corners on the pad near touchdown, where the marker fills the view.
    """

    __pydantic_config__ = STRICT
    marker_dictionary: str = "DICT_4X4_50"
    marker_id: int = 0
    marker_size_m: float = 0.5
    marker_black_dn: float = 30.0
    marker_white_dn: float = 230.0
    marker_texture_dn: float = 12.0
    ground_mean_dn: float = 128.0
    ground_contrast_dn: float = 18.0
    sphere_contrast_dn: float = 35.0
    sky_dn: float = 215.0
    exposure_gain: float = 1.0
    exposure_flicker: float = 0.0
    exposure_flicker_period_s: float = 1.0
    blur_sigma_px: float = 0.0
    noise_sigma_dn: float = 0.0
    seed: int = 0


def render_settings_from_section(section: dict[str, Any], source: str, prefix: str = "camera") -> RenderSettings:
    """RenderSettings from a scenario ``camera:`` section's ``render`` key (absent → defaults)."""
    raw = section.get("render", {})
    s = parse_as(RenderSettings, raw, source, f"{prefix}.render")
    p = f"{prefix}.render"
    if not hasattr(cv2.aruco, s.marker_dictionary) or not s.marker_dictionary.startswith("DICT_"):
        raise ConfigError(f"{source}: {p}.marker_dictionary: not a cv2.aruco dictionary: {s.marker_dictionary}")
    n_markers = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, s.marker_dictionary)).bytesList.shape[0]
    if not 0 <= s.marker_id < n_markers:
        raise ConfigError(f"{source}: {p}.marker_id: must be in 0..{n_markers - 1}")
    for key in ("marker_size_m", "exposure_gain", "exposure_flicker_period_s"):
        if not getattr(s, key) > 0.0:
            raise ConfigError(f"{source}: {p}.{key}: must be > 0")
    for key in ("ground_contrast_dn", "sphere_contrast_dn", "blur_sigma_px", "noise_sigma_dn", "exposure_flicker",
                "marker_texture_dn"):
        if not getattr(s, key) >= 0.0:
            raise ConfigError(f"{source}: {p}.{key}: must be >= 0")
    if not 0.0 <= s.marker_black_dn < s.marker_white_dn <= 255.0:
        raise ConfigError(f"{source}: {p}.marker_black_dn: need 0 <= marker_black_dn < marker_white_dn <= 255")
    return s


@dataclass(frozen=True)
class Scene:
    """What there is to see: the landing point (on z = 0, NED m) and the sphere obstacles."""

    target_ned_m: Vec3
    obstacles: tuple[Sphere, ...] = ()


class Renderer:
    """Renders grayscale frames (H×W uint8, the camera's size) of a Scene from vehicle states.

    Construction precomputes everything pose-independent (rays, pixel angles, texture tiles in DN, the marker
    pyramid and its atlas, the blocks spheres are culled by); ``render`` is then a pure function of the state (no
    mutable state is shared between calls).
    """

    def __init__(self, camera: CameraModel, scene: Scene, settings: RenderSettings | None = None) -> None:
        self.camera = camera
        self.scene = scene
        self.settings = settings or RenderSettings()
        s = self.settings
        h, w = camera.image_height, camera.image_width
        self._shape = (h, w)
        rays_cam = camera.pixel_rays().reshape(-1, 3).astype(np.float64)
        self._rays_body = np.ascontiguousarray((camera.body_from_camera @ rays_cam.T).astype(np.float32))  # 3×N
        pa = camera.pixel_angle_rad().reshape(-1).astype(np.float64)
        self._q_pa = (-np.log2(np.maximum(pa, 1e-9)) / (_FADE_HI - _FADE_LO)).astype(np.float32).reshape(h, w)
        self._sky = np.full((h, w), np.float32(s.sky_dn), np.float32)
        self._pa = pa.astype(np.float32)
        self._pa_min = float(np.maximum(pa, 1e-9).min())
        self._pa_max = float(pa.max())
        rng = np.random.default_rng(s.seed)
        tiles = [_band_limited_tile(rng) for _ in OCTAVE_TEXEL_M]
        angles = rng.uniform(0.0, 2.0 * math.pi, len(OCTAVE_TEXEL_M))
        offsets = rng.uniform(0.0, TILE_TEXELS, (len(OCTAVE_TEXEL_M), 2))
        # The tiles are stored scaled to DN (σ = ground_contrast_dn; the print's copies σ = marker_texture_dn),
        # so the octave sums accumulate straight into the picture.
        self._octaves: list[_Octave] = [
            _make_octave(a, off, s_m, tile * np.float32(s.ground_contrast_dn))
            for a, off, s_m, tile in zip(angles, offsets, OCTAVE_TEXEL_M, tiles, strict=True)
        ]
        self._marker_levels = _marker_pyramid(s.marker_dictionary, s.marker_id, s.marker_black_dn, s.marker_white_dn)
        self._atlas = _marker_atlas(self._marker_levels, s.marker_white_dn)
        # The print texture: the ground's tiles at its finest texel sizes, with their own rotations and offsets
        # (from a generator of their own, so the ground's draws are unchanged), uncorrelated with the ground.
        mrng = np.random.default_rng((s.seed, _MARKER_TEXTURE_SEED))
        m_angles = mrng.uniform(0.0, 2.0 * math.pi, MARKER_TEXTURE_OCTAVES)
        m_offsets = mrng.uniform(0.0, TILE_TEXELS, (MARKER_TEXTURE_OCTAVES, 2))
        self._marker_octaves: list[_Octave] = [
            _make_octave(a, off, s_m, tile * np.float32(s.marker_texture_dn))
            for a, off, s_m, tile in zip(m_angles, m_offsets, OCTAVE_TEXEL_M, tiles, strict=False)
        ]
        cells = self._marker_bits(s) + 2  # marker side in cells: the bits plus the black border
        self._marker_texel_m = s.marker_size_m / (cells * _MARKER_CELL_TEXELS)
        self._patch_half_m = float(self._marker_levels[0].shape[0]) * self._marker_texel_m / 2.0  # incl. quiet zone
        # The marker is not drawn where a pixel's footprint is more than 16 patches wide (its coverage α is then
        # < 1/256, < 0.4 DN): that keeps the box it is computed on small.
        self._marker_max_footprint_m = 32.0 * self._patch_half_m
        # The footprint from which on every ground octave's weight is 0 (see render).
        self._dead_footprint_m = OCTAVE_TEXEL_M[-1] * 2.0**-_FADE_LO
        sun = np.array(_SUN_NED)
        self._sun32 = (sun / np.linalg.norm(sun)).astype(np.float32)
        self._sphere_centres = np.array([o.center_ned_m for o in scene.obstacles], np.float64).reshape(-1, 3)
        self._sphere_radii = np.array([o.radius_m for o in scene.obstacles], np.float64)
        # Per sphere its waves' vectors, phases and weight offsets: weight = clip((log2 λ − log2 fp − 2 − lo) /
        # (hi − lo), 0, 1), i.e. a wave needs ≥ ~4 px per period to count fully.
        self._sphere_waves = [
            (k, ph, ((lw - np.float32(2.0 + _FADE_LO)) * np.float32(1.0 / (_FADE_HI - _FADE_LO))).astype(np.float32))
            for k, ph, lw in (_sphere_waves(rng, o.radius_m) for o in scene.obstacles)
        ]
        self._cull_rays, self._cull_radius, self._cull_grid = _cull_blocks(
            self._rays_body.T.reshape(h, w, 3).astype(np.float64)
        )
        # The coarse lattice for octaves that are smooth over every pixel (see _ground): points every
        # _LATTICE_STEP px, reaching one step beyond the image so upsampling never extrapolates.
        st = _LATTICE_STEP
        lx = (st - 1) / 2.0 + st * np.arange(-1, -(-w // st) + 1)
        ly = (st - 1) / 2.0 + st * np.arange(-1, -(-h // st) + 1)
        gx, gy = np.meshgrid(lx, ly)
        lrays = camera.unproject(np.column_stack([gx.ravel(), gy.ravel()]))
        self._lattice_shape = gx.shape
        self._lattice_rays_body = np.ascontiguousarray((camera.body_from_camera @ lrays.T).astype(np.float32))

    @staticmethod
    def _marker_bits(s: RenderSettings) -> int:
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, s.marker_dictionary))
        return int(d.markerSize)

    def marker_corners_ned_m(self) -> tuple[Vec3, Vec3, Vec3, Vec3]:
        """The marker's black-square corners in NED, in cv2.aruco's order (top-left, top-right, bottom-right,
        bottom-left of the marker image): image right = east, image down = south."""
        n, e, _ = self.scene.target_ned_m
        a = self.settings.marker_size_m / 2.0
        return ((n + a, e - a, 0.0), (n + a, e + a, 0.0), (n - a, e + a, 0.0), (n - a, e - a, 0.0))

    # --- rendering ------------------------------------------------------------------------------------------

    def render(self, state: VehicleState) -> U8:
        """The frame the camera sees at ``state`` (H×W uint8). Pure: the same state gives the same frame.

        Raises ValueError for a non-finite position, attitude or time (a frame of NaNs is no picture).
        """
        if not is_finite((*state.position_ned_m, *state.attitude_q, state.time_s)):
            raise ValueError(f"cannot render a non-finite state: {state}")
        s = self.settings
        h_img, w_img = self._shape
        o = state.position_ned_m
        r_nb = rotation_matrix(state.attitude_q).astype(np.float32)
        d = r_nb @ self._rays_body  # 3×N unit rays in NED (rows contiguous: the ops below stream them)
        d_img = d.reshape(3, h_img, w_img)
        height = -float(o[2])
        dz = d_img[2]
        ground = dz > _MIN_RAY_DOWN
        if height <= 0.0:
            ground[:] = False  # at or below the ground plane nothing but the plane's edge-on line is visible
        h_pos = max(height, 0.0)
        dz_c = np.maximum(dz, np.float32(_MIN_RAY_DOWN))
        # q = −log2(footprint) / (hi − lo), footprint = h · pa / dz² (range h/dz over cos(incidence) dz): every
        # texture weight is clip(beta_k + q, 0, 1). Pixels off the ground (dz clamped) get weight 0 everywhere.
        ramp = _FADE_HI - _FADE_LO
        q = _affine(np.log2(dz_c), self._q_pa, 2.0 / ramp, 1.0, -math.log2(max(height, 1e-9)) / ramp)
        # Ground point − camera, north and east (m): the ray times the range h/dz (finite everywhere; the sky is
        # masked later), one pass each.
        gn = np.asarray(cv2.divide(d_img[0], dz_c, scale=h_pos), np.float32)
        ge = np.asarray(cv2.divide(d_img[1], dz_c, scale=h_pos), np.float32)
        o_ne = (float(o[0]), float(o[1]))
        layer = self._marker_layer(gn, ge, q, ground, o_ne, height)
        covered = self._marker_covers_frame(gn, ge, q, ground, o_ne)
        # From here on the ground texture's copy of the ground points: rays whose footprint is too large for any
        # octave to count (dz below dz_dead) have their points clipped to the square that every other point
        # lies in (|g| ≤ h/dz_dead; their weights are 0 anyway), so the coordinates stay bounded and most octaves
        # need no per-pixel fold into the tile period.
        dz_dead = self._dead_dz(h_pos)
        if dz_dead > _MIN_RAY_DOWN:
            g_max = h_pos / dz_dead
            np.clip(gn, -g_max, g_max, out=gn)
            np.clip(ge, -g_max, g_max, out=ge)
        if covered:
            # Near touchdown over the target the marker and its quiet zone fill the view: the ground under
            # them (weight 1 − alpha = 0 everywhere) need not be computed.
            img = np.full((h_img, w_img), np.float32(s.ground_mean_dn), np.float32)
        else:
            # Nor is it computed under the opaque part of the marker where that spares a texture octave whole
            # rows or columns of its box: the octaves' boxes are found from q with those pixels left out.
            q_seen = q
            if layer is not None:
                q_seen = q.copy()
                np.putmask(q_seen[layer[0]], layer[2] == 0.0, np.float32(-np.inf))
            img = self._ground(gn, ge, q, q_seen, ground, o_ne, r_nb, height)
        if layer is not None:
            self._blend(img, layer)
        cv2.copyTo(self._sky, np.logical_not(ground).view(np.uint8), img)
        if self.scene.obstacles:
            self._draw_spheres(img.reshape(-1), d, dz_c.reshape(-1), ground.reshape(-1),
                               (float(o[0]), float(o[1]), float(o[2])), r_nb)
        return self._finish(img, state.time_s)

    def _dead_dz(self, height: float) -> float:
        """The ray's downward component below which every pixel's footprint exceeds ``_dead_footprint_m``."""
        return math.sqrt(height * self._pa_min / self._dead_footprint_m)

    def _ground(
        self,
        gn: F32,
        ge: F32,
        q: F32,
        q_seen: F32,
        ground: npt.NDArray[np.bool_],
        o_ne: tuple[float, float],
        r_nb: F32,
        height: float,
    ) -> F32:
        acc = np.full(q.shape, np.float32(self.settings.ground_mean_dn), np.float32)
        if ground.any():
            self._add_octaves(acc, gn, ge, q, self._octaves, o_ne, height, r_nb, q_seen)
        return acc

    def _add_octaves(
        self,
        acc: F32,
        gn: F32,
        ge: F32,
        q: F32,
        octaves: list[_Octave],
        origin_ne: tuple[float, float],
        height: float,
        r_nb: F32 | None,
        q_seen: F32 | None = None,
    ) -> None:
        """acc += Σ_k clip(beta_k + q, 0, 1) · tile_k(A_k (g + origin) + offset_k) (the tiles are in DN).

        ``gn``, ``ge`` hold each pixel's ground point g (north, east; m) relative to the camera, which sits at
        ``origin_ne`` in the texture's frame (the camera's position for the ground, its position relative to the
        target for the marker): the texture is a function of g + origin only. Each octave is computed on the
        bounding box of the pixels where its weight is > 0 (fine octaves: around the nadir, where the footprint
        is smallest) and skipped when that box is empty. ``height`` is the camera's (m); ``r_nb`` (NED from body)
        allows the coarse lattice for an octave that is smooth on every pixel of a whole frame (the ground; None
        for a part of one). ``q_seen`` (default q) is q with −∞ where the result will not be seen (under an
        opaque marker): the boxes are found from it.
        """
        qs = q if q_seen is None else q_seen
        h, w = q.shape
        # Every octave's box at once: the first and last row and column whose maximum q exceeds −beta.
        neg_beta = np.array([-o.beta for o in octaves], np.float32)[:, None]
        row_hit, col_hit = qs.max(axis=1) > neg_beta, qs.max(axis=0) > neg_beta
        has = row_hit.any(axis=1)
        r0s, r1s = row_hit.argmax(axis=1), h - row_hit[:, ::-1].argmax(axis=1)
        c0s, c1s = col_hit.argmax(axis=1), w - col_hit[:, ::-1].argmax(axis=1)
        # The ground extent of the whole array: where it fits an octave's tile period, so does any box's.
        n_lo, n_hi, _, _ = cv2.minMaxLoc(gn)
        e_lo, e_hi, _, _ = cv2.minMaxLoc(ge)
        whole = (n_lo, n_hi, e_lo, e_hi)
        on, oe = origin_ne
        coarse: F32 | None = None  # the lattice accumulator of the smooth octaves
        g_lat: tuple[F32, F32] | None = None
        for k, ((a00, a01, a10, a11), (o0, o1), beta, tile) in enumerate(octaves):
            if not has[k]:
                continue
            r0, r1, c0, c1 = int(r0s[k]), int(r1s[k]), int(c0s[k]), int(c1s[k])
            # The origin's texel coordinates, folded into the tile period.
            sx = (a00 * on + a01 * oe + o0) % TILE_TEXELS
            sy = (a10 * on + a11 * oe + o1) % TILE_TEXELS
            whole_box = r1 - r0 == h and c1 - c0 == w
            qb = q if whole_box else q[r0:r1, c0:c1]
            qb_min = cv2.minMaxLoc(qb)[0]
            if r_nb is not None and _DECIMATE and whole_box and qb_min + beta >= _SMOOTH_WEIGHT:
                # At least ~22 px per texel on every pixel, so the tile's shortest wavelengths (2.8 texels, the
                # band's shoulder) span ≥ 60 px: bilinear interpolation from a lattice every 4 px is then within
                # ~0.5 % of the octave's amplitude (measured: < 1 DN after rounding, mean < 0.01 DN), at 1/16 of
                # the cost.
                if g_lat is None:
                    g_lat = self._lattice_ground(r_nb, height)
                    coarse = np.zeros(g_lat[0].shape, np.float32)
                assert coarse is not None
                ln, le = g_lat
                coarse += _sample_tile(tile, _affine(ln, le, a00, a01, sx), _affine(ln, le, a10, a11, sy))
                continue
            gnb, geb = (gn, ge) if whole_box else (gn[r0:r1, c0:c1], ge[r0:r1, c0:c1])
            # Every coordinate must lie inside the stored (doubled) tile. If the box's ground extent maps to less
            # than one tile period, one shift by whole periods does that. Failing that, the pixels that count
            # (weight > 0) have their ground points within a radius set by the footprint (_weighted_radius): if
            # that square maps to less than a period, the shift and a clamp of the coordinates to it do (the
            # others are multiplied by 0). Else each coordinate is folded into the period.
            limits: tuple[float, float, float, float] | None = None
            fold = True
            ext = whole
            for attempt in range(3):
                if attempt == 1:
                    if whole_box:
                        continue
                    bn_lo, bn_hi, _, _ = cv2.minMaxLoc(gnb)
                    be_lo, be_hi, _, _ = cv2.minMaxLoc(geb)
                    ext = (bn_lo, bn_hi, be_lo, be_hi)
                elif attempt == 2:
                    reach = self._weighted_radius(height, beta)
                    ext = (max(ext[0], -reach), min(ext[1], reach), max(ext[2], -reach), min(ext[3], reach))
                x_lo, x_hi = _affine_range(a00, a01, sx, ext)
                y_lo, y_hi = _affine_range(a10, a11, sy, ext)
                if max(x_hi - x_lo, y_hi - y_lo) < TILE_TEXELS - 2:
                    shift_x = TILE_TEXELS * math.floor(x_lo / TILE_TEXELS)
                    shift_y = TILE_TEXELS * math.floor(y_lo / TILE_TEXELS)
                    sx -= shift_x
                    sy -= shift_y
                    if attempt == 2:
                        limits = (x_lo - shift_x, x_hi - shift_x, y_lo - shift_y, y_hi - shift_y)
                    fold = False
                    break
            # The texel coordinates as two maps (x, y), one pass each: cheaper than a merged two-channel ground
            # image and cv2.transform, and cv2.remap reads separate maps faster.
            mx, my = _affine(gnb, geb, a00, a01, sx), _affine(gnb, geb, a10, a11, sy)
            if limits is not None:
                np.clip(mx, limits[0], limits[1], out=mx)
                np.clip(my, limits[2], limits[3], out=my)
            sample = _sample_tile(tile, mx, my, fold)
            accb = acc if whole_box else acc[r0:r1, c0:c1]  # a view: cv2's accumulate functions write into it
            if qb_min + beta >= 1.0:
                cv2.accumulate(sample, accb)  # full weight over the whole box
            else:
                wgt = qb + np.float32(beta)
                np.clip(wgt, 0.0, 1.0, out=wgt)
                cv2.accumulateProduct(wgt, sample, accb)
        if coarse is not None:
            # Bilinear upsampling by exactly _LATTICE_STEP: cv2.resize puts output pixel X on lattice coordinate
            # (X + 0.5)/step − 0.5, which is image pixel X − step (the lattice starts one step before the image).
            st = _LATTICE_STEP
            hl, wl = coarse.shape
            up = cv2.resize(coarse, (wl * st, hl * st), interpolation=cv2.INTER_LINEAR)
            acc += up[st : st + h, st : st + w]

    def _weighted_radius(self, height: float, beta: float) -> float:
        """The horizontal distance (m) from the camera within which lies the ground point of every pixel whose
        weight clip(beta + q, 0, 1) is > 0: there the footprint h·pa/dz² is below 2^(ramp·beta), so dz² >
        h·pa_min/2^(ramp·beta) and the distance h·√(1/dz² − 1) is below the bound (with a margin for float32);
        +∞ if every ray qualifies."""
        fp_max = 2.0 ** ((_FADE_HI - _FADE_LO) * beta)
        if height <= 0.0:
            return 0.0  # no pixel sees the ground
        inv_dz2 = fp_max / (height * self._pa_min)
        return math.inf if inv_dz2 >= 1e12 else 1.01 * height * math.sqrt(max(inv_dz2 - 1.0, 0.0)) + 1e-6

    def _lattice_ground(self, r_nb: F32, height: float) -> tuple[F32, F32]:
        """Ground point − camera (north, east; m) at the lattice points (two h×w arrays), for a pose whose lattice
        rays all hit the ground (the caller only uses it when every pixel's weight says so)."""
        d = r_nb @ self._lattice_rays_body
        t = np.float32(height) / np.maximum(d[2], np.float32(_MIN_RAY_DOWN))
        hl, wl = self._lattice_shape
        return (d[0] * t).reshape(hl, wl), (d[1] * t).reshape(hl, wl)

    def _marker_covers_frame(
        self, gn: F32, ge: F32, q: F32, ground: npt.NDArray[np.bool_], o_ne: tuple[float, float]
    ) -> bool:
        """Whether every pixel's footprint lies wholly inside the marker's patch (its alpha is 1 everywhere)."""
        if not ground.all():
            return False
        tn, te, _ = self.scene.target_ned_m
        half_fp = 0.5 * math.exp2(-(_FADE_HI - _FADE_LO) * float(q.min()))
        reach = self._patch_half_m - half_fp
        dn, de = o_ne[0] - tn, o_ne[1] - te
        n_lo, n_hi, _, _ = cv2.minMaxLoc(gn)
        e_lo, e_hi, _, _ = cv2.minMaxLoc(ge)
        return bool(max(abs(n_lo + dn), abs(n_hi + dn)) < reach and max(abs(e_lo + de), abs(e_hi + de)) < reach)

    def _marker_layer(
        self,
        gn: F32,
        ge: F32,
        q: F32,
        ground: npt.NDArray[np.bool_],
        o_ne: tuple[float, float],
        height: float,
    ) -> _Layer | None:
        """The marker patch as a layer: its box in the image, α·luminance and 1 − α there (None: not in view).

        Computed on a box holding every pixel whose footprint box reaches the patch (the pixels whose ground
        point lies within _marker_reach of the target on both axes; where that bound is no tighter than the
        largest footprint drawn, the bounding box of the pixels that pass the exact test); α is exactly 0 on
        the rest of the box, which therefore keeps its pixels exactly (see _blend).
        """
        tn, te, _ = self.scene.target_ned_m
        half = self._patch_half_m
        dn, de = o_ne[0] - tn, o_ne[1] - te
        ramp = _FADE_HI - _FADE_LO
        # Candidates: the footprint box (side fp = 2^(−ramp·q)) overlaps the patch on both axes, and is not too
        # large to draw the marker at all. First the box of the pixels whose ground point is within ρ of the
        # target (cheap comparisons), then, only if ρ is no tighter than the largest reach, the exact test on it.
        reach_max = half + 0.5 * self._marker_max_footprint_m
        rho = self._marker_reach(height, math.hypot(dn, de))
        abs_n = _absdiff(gn, -dn)  # |ground point − target|, north (m)
        abs_e = _absdiff(ge, -de)  # and east
        near = np.asarray(cv2.max(abs_n, abs_e), np.float32) < np.float32(rho)
        x0, y0, bw, bh = cv2.boundingRect(near.view(np.uint8))
        if bw == 0:
            return None
        b0 = (slice(y0, y0 + bh), slice(x0, x0 + bw))
        fp0 = np.exp2(q[b0] * np.float32(-ramp))  # footprint (m)
        reach0 = _affine(fp0, fp0, 0.5, 0.0, half)  # half + fp/2: how far from the centre a footprint box reaches
        abs_n0, abs_e0 = abs_n[b0], abs_e[b0]
        sub = (slice(0, bh), slice(0, bw))  # the layer's box within the first one
        if rho >= reach_max:  # no tighter bound: the exact test shrinks the box
            inside = abs_n0 < reach0
            inside &= abs_e0 < reach0
            inside &= ground[b0]
            inside &= fp0 < np.float32(self._marker_max_footprint_m)
            x1, y1, bw, bh = cv2.boundingRect(inside.view(np.uint8))
            if bw == 0:
                return None
            sub = (slice(y1, y1 + bh), slice(x1, x1 + bw))
        x1, y1 = sub[1].start, sub[0].start
        r0, c0 = y0 + y1, x0 + x1
        box = (slice(r0, r0 + bh), slice(c0, c0 + bw))  # the layer's box
        fp, reach, abs_n, abs_e = fp0[sub], reach0[sub], abs_n0[sub], abs_e0[sub]
        # Coverage of the patch square by the pixel's footprint box, per axis: exact box-filter antialiasing of
        # the quiet zone's outer edge (continuous in the pose, so the edge does not crawl). On an axis it is the
        # overlap of [x − fp/2, x + fp/2] with [−half, half] over fp: clip((reach − |x|)/fp, 0, min(2·half/fp,
        # 1)); the bound is set to 0 where the footprint is too large to draw the marker (2·half/fp ≤ 1/16).
        # numpy, not cv2, where one operand is a scalar: OpenCV reads a 1×1 array beside a scalar as a Scalar
        # and returns 4×1 (a one-pixel box, a far or grazing view of the pad, crashed cv2.divide(1.0, fp)).
        inv_fp = np.float32(1.0) / fp
        lim = inv_fp * np.float32(2.0 * half)
        cv2.threshold(lim, 2.0 * half / self._marker_max_footprint_m, 0.0, cv2.THRESH_TOZERO, dst=lim)
        cv2.threshold(lim, 1.0, 0.0, cv2.THRESH_TRUNC, dst=lim)
        alpha = np.asarray(cv2.subtract(reach, abs_n), np.float32)
        alpha *= inv_fp
        cover_e = np.asarray(cv2.subtract(reach, abs_e), np.float32)
        cover_e *= inv_fp
        for cover in (alpha, cover_e):
            np.minimum(cover, lim, out=cover)
            np.maximum(cover, np.float32(0.0), out=cover)
        alpha *= cover_e
        gnb, geb, qb = gn[box], ge[box], q[box]
        lum = self._marker_luminance(gnb, geb, qb, dn, de)
        if self.settings.marker_texture_dn > 0.0:
            self._add_octaves(lum, gnb, geb, qb, self._marker_octaves, (dn, de), height, None)
        lum *= alpha
        np.subtract(np.float32(1.0), alpha, out=alpha)
        return box, lum, alpha

    def _marker_reach(self, height: float, r_target: float) -> float:
        """A bound ρ (m): every pixel whose footprint box reaches the patch has its ground point within ρ of the
        target on both axes (``r_target``: the target's horizontal distance from the camera's nadir, m).

        A ground point within m of the target on both axes is within r_target + √2·m of the nadir, so its
        pixel's footprint (pa·(h² + r²)/h for a ray at horizontal distance r) is at most F(m) =
        pa_max·(h² + (r_target + √2·m)²)/h; a pixel reaching the patch has m < half + min(fp, fp_max)/2. So
        where F(m) ≤ 2·(m − half) on all of [ρ, half + fp_max/2] no pixel with m ≥ ρ reaches it: ρ is the
        smaller root of that quadratic when its larger root lies beyond half + fp_max/2. Otherwise (low over
        the ground, grazing rays with huge footprints can reach the patch) half + fp_max/2 itself.
        """
        half = self._patch_half_m
        reach_max = half + 0.5 * self._marker_max_footprint_m
        if height <= 0.0:
            return reach_max
        pa = self._pa_max * 1.001  # margin for the float32 footprints the renderer computes
        a = 2.0 * pa / height
        b = 2.0 * math.sqrt(2.0) * pa * r_target / height - 2.0
        c = pa * (height * height + r_target * r_target) / height + 2.0 * half
        disc = b * b - 4.0 * a * c
        if disc <= 0.0:
            return reach_max
        m_lo, m_hi = (-b - math.sqrt(disc)) / (2.0 * a), (-b + math.sqrt(disc)) / (2.0 * a)
        if m_hi < reach_max:
            return reach_max
        return min(m_lo * 1.001, reach_max)

    def _marker_luminance(self, gn: F32, ge: F32, q: F32, dn: float, de: float) -> F32:
        """The print's pyramid sampled trilinearly by footprint at ground points (gn, ge) + (dn, de) (m, relative
        to the target), with q as in render: level = log2(footprint / texel), clipped to the pyramid."""
        half = self._patch_half_m
        inv_texel = 1.0 / self._marker_texel_m
        n_levels = len(self._marker_levels)
        level = _affine(q, q, -(_FADE_HI - _FADE_LO), 0.0, -math.log2(self._marker_texel_m))
        np.clip(level, 0.0, n_levels - 1.0, out=level)
        lv_min, lv_max, _, _ = cv2.minMaxLoc(level)
        lo_lv, hi_lv = math.floor(lv_min), math.ceil(lv_max)
        # Level-0 texel coordinates: column east from the patch's west edge, row south from its north edge (the
        # texel centres at integers, so the edges at −0.5).
        col_shift = (de + half) * inv_texel - 0.5
        row_shift = (half - dn) * inv_texel - 0.5
        if hi_lv > lo_lv + 1:
            return self._sample_atlas(level, ge, gn, col_shift, row_shift)
        lum = self._sample_level(lo_lv, ge, gn, col_shift, row_shift)
        if hi_lv == lo_lv + 1:
            frac = level - np.float32(lo_lv)
            upper = self._sample_level(hi_lv, ge, gn, col_shift, row_shift)
            upper -= lum
            cv2.accumulateProduct(frac, upper, lum)
        return lum

    @staticmethod
    def _blend(img: F32, layer: _Layer) -> None:
        """img = α·lum + (1 − α)·img on the layer's box, in place: not img + α·(lum − img), so that it is exact
        where α is 0 or 1 (the ground under an opaque marker does not matter; the rest of the box is kept)."""
        box, lum_alpha, one_minus_alpha = layer
        view = img[box]
        view *= one_minus_alpha
        view += lum_alpha

    def _sample_atlas(self, level: F32, ge: F32, gn: F32, col_shift: float, row_shift: float) -> F32:
        """Trilinear samples of the pyramid at fractional ``level``: two remaps of the atlas whatever the spread of
        levels (a fisheye near touchdown spans all of them), lv = ⌊level⌋ (at most n − 2) and lv + 1, blended by
        the fraction. Level-0 coordinates are col = ge/texel + col_shift, row = −gn/texel + row_shift.

        In the atlas (see _marker_atlas) level L's coordinates are (col − X)·2^−L + X + P and row·2^−L + P once
        col and row are clamped to the margin: one multiply-add per axis and level, where each level's padding
        reads white exactly where clamping to its border would.
        """
        at = self._atlas
        inv_texel = 1.0 / self._marker_texel_m
        lo, hi = -at.margin, self._marker_levels[0].shape[0] + at.margin
        colx = _affine(ge, ge, inv_texel, 0.0, col_shift - at.fix_x)  # col − X
        np.clip(colx, lo - at.fix_x, hi - at.fix_x, out=colx)
        row = _affine(gn, gn, -inv_texel, 0.0, row_shift)
        np.clip(row, lo, hi, out=row)
        lv_u8 = level.astype(np.uint8)  # level ≥ 0: truncation is the floor
        # Per-pixel level constants by table look-up (cv2.LUT: far cheaper than numpy's gather).
        frac = level - np.asarray(cv2.LUT(lv_u8, at.lut_base), np.float32)
        scale = np.asarray(cv2.LUT(lv_u8, at.lut_scale), np.float32)
        ox, oy = at.fix_x + at.pad, at.pad
        x = colx * scale
        x += np.float32(ox)
        y = row * scale
        y += np.float32(oy)
        white = self.settings.marker_white_dn
        lum = np.asarray(cv2.remap(at.image, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                   borderValue=white), np.float32)
        # Level lv + 1: half the scale about the same fixed point, x' = (x + ox)/2, y' = (y + oy)/2.
        x = _affine(x, x, 0.5, 0.0, 0.5 * ox)
        y = _affine(y, y, 0.5, 0.0, 0.5 * oy)
        upper = np.asarray(cv2.remap(at.image, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                     borderValue=white), np.float32)
        upper -= lum
        cv2.accumulateProduct(frac, upper, lum)
        return lum

    def _sample_level(self, level: int, ge: F32, gn: F32, col_shift: float, row_shift: float) -> F32:
        """Bilinear samples of one pyramid level (white outside it) at level-0 coordinates col = ge/texel +
        col_shift, row = −gn/texel + row_shift."""
        # cv2.pyrDown centres its output pixel i on input pixel 2i (a 5-tap kernel over 2i−2 … 2i+2), so level
        # L's pixel i sits on level-0 pixel 2^L·i: the level-L coordinate of level-0 coordinate c is c·2^−L.
        scale = 0.5**level / self._marker_texel_m
        mx = _affine(ge, ge, scale, 0.0, col_shift * 0.5**level)
        my = _affine(gn, gn, -scale, 0.0, row_shift * 0.5**level)
        out = cv2.remap(
            self._marker_levels[level],
            mx,
            my,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=self.settings.marker_white_dn,
        )
        return np.asarray(out, np.float32)

    def _draw_spheres(
        self, img: F32, d: F32, dz_c: F32, ground: npt.NDArray[np.bool_], o: Vec3, r_nb: F32
    ) -> None:
        """Paints the spheres into ``img`` (flat) where they are nearer than the ground (range h/dz there, ∞ off
        it). Each sphere's rays are searched only in the image box of the cull blocks its disc can reach."""
        h_img, w_img = self._shape
        height = -o[2]
        oc = np.array(o, np.float64)[None, :] - self._sphere_centres  # camera − centre (m)
        dist2 = (oc * oc).sum(axis=1)
        dist = np.sqrt(dist2)
        cc_all = dist2 - self._sphere_radii**2
        # A pixel sees a sphere only if its ray is within the disc's angular radius asin(r / dist) of the centre's
        # direction; a cull block can hold one only if its mean ray is within that plus the block's own radius.
        u_body = (-oc / dist[:, None]) @ r_nb.astype(np.float64)  # unit vectors to the centres, body frame
        reach = np.arcsin(np.minimum(self._sphere_radii / dist, 1.0)) + self._cull_radius
        near_all = np.arccos(np.clip(u_body @ self._cull_rays.T, -1.0, 1.0)) < reach[:, None]  # spheres × blocks
        d_img = d.reshape(3, h_img, w_img)
        hits: list[tuple[int, npt.NDArray[np.intp], F32, F32, F32]] = []
        for j in map(int, np.flatnonzero(near_all.any(axis=1) & (cc_all > 0.0))):  # cc ≤ 0: inside it (a crash)
            cc = float(cc_all[j])
            bx, by, bw, bh = cv2.boundingRect(near_all[j].reshape(self._cull_grid).view(np.uint8))
            b = _CULL_BLOCK
            r0, r1, c0, c1 = by * b, min((by + bh) * b, h_img), bx * b, min((bx + bw) * b, w_img)
            # A ray hits the sphere ahead when b < 0 and b² > cc, b = ray · (camera − centre), i.e. b < −√cc.
            ocj = oc[j].astype(np.float32)
            bb = d_img[0, r0:r1, c0:c1] * ocj[0]
            bb += d_img[1, r0:r1, c0:c1] * ocj[1]
            bb += d_img[2, r0:r1, c0:c1] * ocj[2]
            rows, cols = np.nonzero(bb < np.float32(-math.sqrt(cc)))
            if rows.size == 0:
                continue
            b_hit = bb[rows, cols]
            cand = (rows + r0) * w_img + (cols + c0)
            bc = b_hit.astype(np.float64)
            ts = (-bc - np.sqrt(np.maximum(bc * bc - cc, 0.0))).astype(np.float32)
            # The range to the ground behind each candidate, ∞ off it (h / +0; at or below the plane no ray
            # sees the ground).
            t_ground = dz_c[cand] * ground[cand]
            with np.errstate(divide="ignore"):
                np.divide(np.float32(height if height > 0.0 else np.inf), t_ground, out=t_ground)
            hits.append((j, cand, ts, t_ground, b_hit))
        if len(hits) == 1:
            j, cand, ts, t_ground, b_hit = hits[0]
            sel = ts < t_ground
            self._paint_sphere(img, d, j, cand[sel], ts[sel], b_hit[sel], o)
        elif hits:
            # Several discs may overlap: the nearest surface along each ray wins.
            depth = np.full(d.shape[1], np.float32(np.inf), np.float32)
            owner = np.full(d.shape[1], -1, np.int16)
            for j, cand, ts, t_ground, _ in hits:
                np.minimum(depth[cand], t_ground, out=t_ground)
                nearer = ts < t_ground
                depth[cand] = np.where(nearer, ts, t_ground)
                owner[cand[nearer]] = j
            for j, cand, ts, _, b_hit in hits:
                sel = owner[cand] == j
                self._paint_sphere(img, d, j, cand[sel], ts[sel], b_hit[sel], o)

    def _paint_sphere(self, img: F32, d: F32, j: int, idx: npt.NDArray[np.intp], t: F32, b: F32, o: Vec3) -> None:
        """Shades sphere j at the pixels ``idx`` (flat), whose rays hit it at range ``t`` (m); ``b`` is their ray
        · (camera − centre) (m)."""
        if idx.size == 0:
            return
        s = self.settings
        inv_r = np.float32(1.0 / self.scene.obstacles[j].radius_m)
        rel = d[:, idx].T * t[:, None]  # hit − centre (m), n×3
        rel += (np.array(o, np.float64) - self._sphere_centres[j]).astype(np.float32)
        # cos(incidence) = |normal · ray| = |b + t|/r (|ray| = 1), floored so a grazing hit keeps a finite footprint.
        cos_inc = np.abs(b + t)
        cos_inc *= inv_r
        np.maximum(cos_inc, np.float32(0.05), out=cos_inc)
        # The footprint's log2 over the ramp width: each wave's weight is clip(its offset − that, 0, 1).
        lfp = np.log2(t * self._pa[idx] / cos_inc)
        lfp *= np.float32(1.0 / (_FADE_HI - _FADE_LO))
        k_vec, phase, wave_offset = self._sphere_waves[j]
        shade = rel @ (self._sun32 * (np.float32(60.0) * inv_r))  # 60·Lambert: the normal is (hit − centre)/r
        np.maximum(shade, np.float32(0.0), out=shade)
        shade += np.float32(70.0)
        # Waves with weight 0 on every pixel of this sphere (too fine for its range) are left out.
        live = wave_offset > float(lfp.min())
        if live.any():
            wgt = wave_offset[None, live] - lfp[:, None]
            np.clip(wgt, 0.0, 1.0, out=wgt)
            arg = rel @ k_vec[:, live]
            arg += phase[None, live]
            np.cos(arg, out=arg)
            tex = np.einsum("ij,ij->i", arg, wgt)
            tex *= np.float32(0.35 * s.sphere_contrast_dn)
            shade += tex
        img[idx] = shade

    def _finish(self, img: F32, time_s: float) -> U8:
        s = self.settings
        gain = s.exposure_gain
        if s.exposure_flicker:
            gain *= 1.0 + s.exposure_flicker * math.sin(2.0 * math.pi * time_s / s.exposure_flicker_period_s)
        if gain != 1.0:
            img *= np.float32(gain)
        if s.blur_sigma_px > 0.0:
            img = np.asarray(cv2.GaussianBlur(img, (0, 0), s.blur_sigma_px), np.float32)
        if s.noise_sigma_dn > 0.0:
            rng = np.random.default_rng((s.seed, round(time_s * 1e6) & 0xFFFFFFFFFFFF))
            img += rng.standard_normal(img.shape, np.float32) * np.float32(s.noise_sigma_dn)
        img += np.float32(0.5)
        np.clip(img, 0.0, 255.0, out=img)
        return img.astype(np.uint8)


def renderer_for_scenario(scenario: Scenario, section: dict[str, Any] | None = None) -> Renderer:
    """A Renderer of a scenario: camera and settings from its ``camera:`` section (or ``section``), the
    target and obstacles from the scenario. ConfigError (naming the scenario file and key) on a bad section."""
    sec = scenario.camera if section is None else section
    camera = camera_from_section(sec, scenario.source)
    settings = render_settings_from_section(sec, scenario.source)
    return Renderer(camera, Scene(scenario.target_ned_m, scenario.obstacles), settings)


def _sample_tile(tile: F32, mx: F32, my: F32, fold: bool = True) -> F32:
    """Bilinear samples of a periodic tile (stored as 2×2 periods plus one wrapped row and column) at texel
    coordinates (x map, y map), which must lie in [0, 512) unless ``fold``.

    ``fold`` first folds them into [0, 256) (in place: the maps are the caller's temporaries): cv2.remap's
    border path for out-of-range coordinates is 3–5× slower than its interior path, and the stored copies make
    every folded coordinate an interior one.
    """
    if fold:
        for m in (mx, my):
            fl = m * np.float32(1.0 / TILE_TEXELS)
            np.floor(fl, out=fl)
            fl *= np.float32(TILE_TEXELS)
            m -= fl
    return np.asarray(cv2.remap(tile, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP), np.float32)


def _absdiff(a: F32, value: float) -> F32:
    """|a − value| elementwise: one cv2 pass, or numpy for an array OpenCV would take for a Scalar (≤ 4
    elements beside a scalar come back 4×1)."""
    if a.size <= 4:
        return np.asarray(np.abs(a - np.float32(value)), np.float32)
    return np.asarray(cv2.absdiff(a, cast(Any, value)), np.float32)


def _affine(gn: F32, ge: F32, a0: float, a1: float, shift: float) -> F32:
    """a0·gn + a1·ge + shift, elementwise (one cv2.addWeighted: a single pass, a fresh array)."""
    return np.asarray(cv2.addWeighted(gn, a0, ge, a1, shift), np.float32)


def _affine_range(a0: float, a1: float, shift: float, ext: tuple[float, float, float, float]) -> tuple[float, float]:
    """The range of a0·n + a1·e + shift over the box n ∈ [ext0, ext1], e ∈ [ext2, ext3]."""
    n_lo, n_hi, e_lo, e_hi = ext
    u, v = a0 * n_lo, a0 * n_hi
    p, r = a1 * e_lo, a1 * e_hi
    return min(u, v) + min(p, r) + shift, max(u, v) + max(p, r) + shift


def _cull_blocks(rays: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], float, tuple[int, int]]:
    """The image (H×W×3 unit rays) in blocks of _CULL_BLOCK² px: each block's mean ray (blocks × 3, unit; row-
    major over the block grid), the largest angle between a block's mean ray and its pixels' rays plus a margin
    for float32 rays (rad), and the block grid's shape."""
    h, w, _ = rays.shape
    b = _CULL_BLOCK
    grid = (-(-h // b), -(-w // b))
    mean = np.zeros((grid[0], grid[1], 3))
    radius = 0.0
    for i in range(grid[0]):
        for k in range(grid[1]):
            r = rays[i * b : (i + 1) * b, k * b : (k + 1) * b].reshape(-1, 3)
            m = r.mean(axis=0)
            m /= np.linalg.norm(m)
            mean[i, k] = m
            radius = max(radius, float(np.arccos(np.clip(r @ m, -1.0, 1.0)).max()))
    return mean.reshape(-1, 3), radius + 1e-3, grid


def _octave_matrix(angle_rad: float, texel_m: float) -> npt.NDArray[np.float64]:
    """Ground (north, east; m) → tile texels: a rotation by ``angle_rad`` and a scale of 1/texel."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, s], [-s, c]]) / texel_m


def _octave_beta(texel_m: float) -> float:
    """An octave's weight offset: its weight is clip(beta + q), q = −log2(footprint) / (hi − lo)."""
    return (math.log2(texel_m) - _FADE_LO) / (_FADE_HI - _FADE_LO)


def _band_limited_tile(rng: np.random.Generator) -> F32:
    """A periodic 256² tile of zero-mean, unit-σ noise with wavelengths between 4 and 16 texels."""
    n = TILE_TEXELS
    white = rng.standard_normal((n, n))
    f = np.fft.fftfreq(n)
    fr = np.hypot(f[:, None], f[None, :])
    # A smooth band in log frequency: 1/16 … 1/4 cycles per texel, raised-cosine shoulders of half an octave.
    lf = np.log2(np.maximum(fr, 1e-9))
    lo, hi, shoulder = math.log2(1 / 16), math.log2(1 / 4), 0.5
    win = np.clip(np.minimum(lf - (lo - shoulder), (hi + shoulder) - lf) / shoulder, 0.0, 1.0)
    win = 0.5 - 0.5 * np.cos(np.pi * win)
    tile = np.real(np.fft.ifft2(np.fft.fft2(white) * win))
    tile -= tile.mean()
    tile /= tile.std()
    # Two periods each way plus one wrapped row and column: bilinear sampling anywhere in [0, 512)² stays
    # inside the array (see _sample_tile).
    return np.asarray(cv2.copyMakeBorder(tile.astype(np.float32), 0, n + 1, 0, n + 1, cv2.BORDER_WRAP), np.float32)


def _marker_pyramid(dictionary: str, marker_id: int, black_dn: float, white_dn: float) -> list[F32]:
    """A mip pyramid (level 0 first, float32 DN) of the marker with its one-cell white quiet zone, black cells at
    ``black_dn`` and white ones at ``white_dn`` (a print's ink and paper: room for the texture on both)."""
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    cells = int(d.markerSize) + 2
    side = cells * _MARKER_CELL_TEXELS
    marker = cv2.aruco.generateImageMarker(d, marker_id, side).astype(np.float32)
    marker = black_dn + marker * np.float32((white_dn - black_dn) / 255.0)
    q = _MARKER_CELL_TEXELS
    level = cv2.copyMakeBorder(marker, q, q, q, q, cv2.BORDER_CONSTANT, value=white_dn)
    levels: list[F32] = [np.asarray(level, np.float32)]
    while min(levels[-1].shape) > 4:
        # Reflection at the border repeats the white quiet zone: what a larger white surround would give.
        levels.append(np.asarray(cv2.pyrDown(levels[-1], borderType=cv2.BORDER_REFLECT), np.float32))
    return levels


class _Atlas(NamedTuple):
    """The pyramid's levels in one image (see _marker_atlas) and what addresses them."""

    image: F32
    fix_x: float  # X: level L's texel (0, 0) sits at atlas (X·(1 − 2^−L) + P, P)
    pad: float  # P
    margin: float  # C: level-0 coordinates are clamped to [−C, size₀ + C]
    lut_base: F32  # cv2.LUT table by ⌊level⌋: lv = min(⌊level⌋, n − 2) as a float
    lut_scale: F32  # and 2^−lv


def _marker_atlas(levels: list[F32], white_dn: float) -> _Atlas:
    """All pyramid levels in one white image, level L's texel (0, 0) at (X·(1 − 2^−L) + P, P): level L's
    coordinates x_L = col·2^−L then sit at atlas x = (col − X)·2^−L + X + P, the same map for every level but
    for the scale (levels side by side, shrinking towards the fixed point X + P).

    Sampling clamps level-0 coordinates to [−C, size₀ + C], C = 2^(n−1), instead of each level's to [−1, size_L]
    (one beyond its texels, where the white padding is read): that needs 2^(n−1−L) + 2 white texels around
    level L (then whatever the clamp leaves of an out-of-patch coordinate reads white, as the border would), and
    X is the smallest multiple of 2^(n−1) (so the offsets are whole texels) that keeps the padded levels apart.
    """
    n = len(levels)
    size = [lv.shape[0] for lv in levels]
    margin = 2.0 ** (n - 1)
    pads = [int(margin * 0.5**k) + 2 for k in range(n)]
    p0 = pads[0]
    need = max(((size[k] + pads[k] + pads[k + 1]) / (0.5**k * 0.5) for k in range(n - 1)), default=0.0)
    step = int(margin)
    fix_x = step * math.ceil(need / step)
    ox = [round(fix_x * (1.0 - 0.5**k)) + p0 for k in range(n)]
    width = ox[-1] + size[-1] + pads[-1]
    atlas = np.full((p0 + size[0] + p0, width), np.float32(white_dn), np.float32)
    for k, lv in enumerate(levels):
        atlas[p0 : p0 + lv.shape[0], ox[k] : ox[k] + lv.shape[1]] = lv
    lv_idx = np.minimum(np.arange(256), max(n - 2, 0))
    base = lv_idx.astype(np.float32).reshape(1, 256)
    scale = (0.5**lv_idx).astype(np.float32).reshape(1, 256)
    return _Atlas(atlas, float(fix_x), float(p0), margin, base, scale)


def _sphere_waves(rng: np.random.Generator, radius_m: float) -> tuple[F32, F32, F32]:
    """Wave vectors (3×n, rad/m), phases (n) and log2 wavelengths (n) of a sphere's texture.

    ``_SPHERE_BANDS`` wavelength bands from r/24 to r/1.5, each with the six directions of an icosahedron's
    vertex pairs (evenly spread, so no band is striped one way and tracked features are not aperture-limited),
    randomly rotated per band; wavelengths jittered within the band.
    """
    phi = (1.0 + math.sqrt(5.0)) / 2.0
    ico = np.array([[0, 1, phi], [0, 1, -phi], [1, phi, 0], [1, -phi, 0], [phi, 0, 1], [-phi, 0, 1]], float).T
    ico /= np.linalg.norm(ico, axis=0, keepdims=True)
    centres = radius_m * np.geomspace(1.0 / 24.0, 1.0 / 1.5, _SPHERE_BANDS)
    step = (1.0 / 1.5 * 24.0) ** (1.0 / max(_SPHERE_BANDS - 1, 1))
    dirs, wl = [], []
    for c in centres:
        q = rng.standard_normal(4)
        dirs.append(rotation_matrix(tuple(q / np.linalg.norm(q))) @ ico)
        wl.append(c * step ** rng.uniform(-0.5, 0.5, ico.shape[1]))
    dirs_a, wl_a = np.hstack(dirs), np.concatenate(wl)
    k_vec = dirs_a * (2.0 * math.pi / wl_a)[None, :]
    phase = rng.uniform(0.0, 2.0 * math.pi, wl_a.size)
    return k_vec.astype(np.float32), phase.astype(np.float32), np.log2(wl_a).astype(np.float32)
