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
  cell wide surrounds it. It is sampled from a premultiplied-alpha mip pyramid with trilinear blending by
  footprint (continuous again), so its edges antialias into the ground.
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
from typing import Any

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
_MARKER_TEXTURE_SEED = 0x4D4B  # second seed word of the marker texture's generator (the ground's draws stay as they were)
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
        if not getattr(s, key) >= 0.0:  # NaN too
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

    Construction precomputes everything pose-independent (rays, pixel angles, texture tiles, marker pyramid);
    ``render`` is then a pure function of the state (no mutable state is shared between calls).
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
        self._log2_pa = np.log2(np.maximum(pa, 1e-9)).astype(np.float32)
        self._pa = pa.astype(np.float32)
        rng = np.random.default_rng(s.seed)
        self._tiles = [_band_limited_tile(rng) for _ in OCTAVE_TEXEL_M]
        angles = rng.uniform(0.0, 2.0 * math.pi, len(OCTAVE_TEXEL_M))
        offsets = rng.uniform(0.0, TILE_TEXELS, (len(OCTAVE_TEXEL_M), 2))
        self._octaves = [
            (np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]]) / s_m, off, s_m)
            for a, off, s_m in zip(angles, offsets, OCTAVE_TEXEL_M, strict=True)
        ]
        self._marker_levels = _marker_pyramid(s.marker_dictionary, s.marker_id, s.marker_black_dn, s.marker_white_dn)
        # The print texture: the ground's tiles at its finest texel sizes, with their own rotations and offsets
        # (from a generator of their own, so the ground's draws are unchanged), uncorrelated with the ground.
        mrng = np.random.default_rng((s.seed, _MARKER_TEXTURE_SEED))
        m_angles = mrng.uniform(0.0, 2.0 * math.pi, MARKER_TEXTURE_OCTAVES)
        m_offsets = mrng.uniform(0.0, TILE_TEXELS, (MARKER_TEXTURE_OCTAVES, 2))
        self._marker_octaves = [
            (np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]]) / s_m, off, s_m, self._tiles[k])
            for k, (a, off, s_m) in enumerate(zip(m_angles, m_offsets, OCTAVE_TEXEL_M, strict=False))
        ]
        cells = self._marker_bits(s) + 2  # marker side in cells: the bits plus the black border
        self._marker_texel_m = s.marker_size_m / (cells * _MARKER_CELL_TEXELS)
        self._patch_half_m = self._marker_levels[0].shape[0] * self._marker_texel_m / 2.0  # incl. quiet zone
        sun = np.array(_SUN_NED)
        self._sun = sun / np.linalg.norm(sun)
        self._sphere_waves = [_sphere_waves(rng, o.radius_m) for o in scene.obstacles]
        # The coarse lattice for octaves that are smooth over every pixel (see _ground): points every
        # _LATTICE_STEP px, reaching one step beyond the image so upsampling never extrapolates.
        st = _LATTICE_STEP
        lx = (st - 1) / 2.0 + st * np.arange(-1, -(-w // st) + 1)
        ly = (st - 1) / 2.0 + st * np.arange(-1, -(-h // st) + 1)
        gx, gy = np.meshgrid(lx, ly)
        lrays = camera.unproject(np.column_stack([gx.ravel(), gy.ravel()]))
        self._lattice_shape = gx.shape
        self._lattice_rays_body = np.ascontiguousarray((camera.body_from_camera @ lrays.T).astype(np.float32))
        ux, uy = np.meshgrid((np.arange(w) - lx[0]) / st, (np.arange(h) - ly[0]) / st)
        self._lattice_up = (ux.astype(np.float32), uy.astype(np.float32))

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
        height = -float(o[2])
        dz = d[2]
        ground = dz > _MIN_RAY_DOWN
        if height <= 0.0:
            ground[:] = False  # at or below the ground plane nothing but the plane's edge-on line is visible
        dz_c = np.maximum(dz, np.float32(_MIN_RAY_DOWN))
        t = np.float32(max(height, 0.0)) / dz_c  # range to the ground (finite everywhere; sky masked later)
        # log2 footprint = log2(h · pa / dz²): range h/dz over cos(incidence) dz.
        log2_fp = np.log2(dz_c)
        log2_fp *= np.float32(-2.0)
        log2_fp += self._log2_pa
        log2_fp += np.float32(math.log2(max(height, 1e-9)))
        gn, ge = d[0] * t, d[1] * t  # ground point − camera, north and east (m)
        o_ne = (float(o[0]), float(o[1]))
        if self._marker_covers_frame(gn, ge, log2_fp, ground, o_ne):
            # Near touchdown over the target the marker and its quiet zone fill the view: the ground under
            # them (weight 1 − alpha = 0 everywhere) need not be computed.
            img = np.full(gn.size, np.float32(s.ground_mean_dn), np.float32)
        else:
            img = self._ground(gn, ge, log2_fp, ground, o_ne, (r_nb, height))
        img = self._draw_marker(img, gn, ge, log2_fp, ground, o_ne)
        np.putmask(img, ~ground, np.float32(s.sky_dn))
        if self.scene.obstacles:
            self._draw_spheres(img, d, np.where(ground, t, np.float32(np.inf)), (float(o[0]), float(o[1]), float(o[2])))
        return self._finish(img.reshape(h_img, w_img), state.time_s)

    def _ground(
        self,
        gn: F32,
        ge: F32,
        log2_fp: F32,
        ground: npt.NDArray[np.bool_],
        o_ne: tuple[float, float],
        pose: tuple[F32, float],
    ) -> F32:
        s = self.settings
        h_img, w_img = self._shape
        acc = np.zeros((h_img, w_img), np.float32)
        coarse: F32 | None = None  # the lattice accumulator of the smooth octaves
        g_lat: F32 | None = None
        if not ground.any():
            return acc.reshape(-1) + np.float32(s.ground_mean_dn)
        # weight_k = clip((log2 s_k − log2 fp − lo) / (hi − lo)) = clip(beta_k + q), q = −log2 fp / (hi − lo).
        # Pixels off the ground have a huge footprint (dz clamped), so every weight is 0 there.
        q = (log2_fp * np.float32(-1.0 / (_FADE_HI - _FADE_LO))).reshape(h_img, w_img)
        q_row, q_col = q.max(axis=1), q.max(axis=0)
        g_img = cv2.merge([gn.reshape(h_img, w_img), ge.reshape(h_img, w_img)])
        # The ground box the frame sees (all pixels on the ground): if an octave maps it to less than one tile
        # period, one shift by whole periods puts every coordinate inside the (doubled) tile and no per-pixel
        # fold is needed.
        g_box = (
            np.array([[gn.min(), gn.max(), gn.min(), gn.max()], [ge.min(), ge.min(), ge.max(), ge.max()]])
            if ground.all()
            else None
        )
        for (a, off, s_m), tile in zip(self._octaves, self._tiles, strict=True):
            beta = (math.log2(s_m) - _FADE_LO) / (_FADE_HI - _FADE_LO)
            # The octave is computed on the bounding box of the pixels where its weight is > 0 (fine octaves:
            # around the nadir, where the footprint is smallest), and skipped when that box is empty.
            rows = np.flatnonzero(q_row > -beta)
            cols = np.flatnonzero(q_col > -beta)
            if rows.size == 0 or cols.size == 0:
                continue
            r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
            shift = (a @ np.array(o_ne) + off) % TILE_TEXELS  # camera offset folded into the tile period
            m = np.hstack([a, shift[:, None]]).astype(np.float32)
            qb = q[r0:r1, c0:c1]
            qb_min = float(qb.min())
            if _DECIMATE and qb.shape == q.shape and qb_min + beta >= _SMOOTH_WEIGHT:
                # At least ~22 px per texel on every pixel, so the tile's shortest wavelengths (2.8 texels, the
                # band's shoulder) span ≥ 60 px: bilinear interpolation from a lattice every 4 px is then within
                # ~0.5 % of the octave's amplitude (measured: < 1 DN after rounding, mean < 0.01 DN), at 1/16 of
                # the cost.
                if g_lat is None:
                    g_lat = self._lattice_ground(*pose)
                    coarse = np.zeros(g_lat.shape[:2], np.float32)
                assert coarse is not None
                coarse += _sample_tile(tile, np.asarray(cv2.transform(g_lat, m), np.float32))
                continue
            fold = True
            if g_box is not None:
                corners = a @ g_box + shift[:, None]
                lo_c, hi_c = corners.min(axis=1), corners.max(axis=1)
                if (hi_c - lo_c).max() < TILE_TEXELS - 2:
                    m[:, 2] -= (TILE_TEXELS * np.floor(lo_c / TILE_TEXELS)).astype(np.float32)
                    fold = False
            maps = np.asarray(cv2.transform(g_img[r0:r1, c0:c1], m), np.float32)
            sample = _sample_tile(tile, maps, fold)
            if qb_min + beta >= 1.0:
                acc[r0:r1, c0:c1] += sample  # full weight over the whole box
            else:
                w = qb + np.float32(beta)
                np.clip(w, 0.0, 1.0, out=w)
                w *= sample
                acc[r0:r1, c0:c1] += w
        if coarse is not None:
            ux, uy = self._lattice_up
            acc += np.asarray(cv2.remap(coarse, ux, uy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), np.float32)
        acc *= np.float32(s.ground_contrast_dn)
        acc += np.float32(s.ground_mean_dn)
        return acc.reshape(-1)

    def _lattice_ground(self, r_nb: F32, height: float) -> F32:
        """Ground point − camera (north, east; m) at the lattice points (h×w×2), for a pose whose lattice rays
        all hit the ground (the caller only uses it when every pixel's weight says so)."""
        d = r_nb @ self._lattice_rays_body
        t = np.float32(height) / np.maximum(d[2], np.float32(_MIN_RAY_DOWN))
        hl, wl = self._lattice_shape
        return np.asarray(cv2.merge([(d[0] * t).reshape(hl, wl), (d[1] * t).reshape(hl, wl)]), np.float32)

    def _marker_covers_frame(
        self, gn: F32, ge: F32, log2_fp: F32, ground: npt.NDArray[np.bool_], o_ne: tuple[float, float]
    ) -> bool:
        """Whether every pixel's footprint lies wholly inside the marker's patch (its alpha is 1 everywhere)."""
        if not ground.all():
            return False
        tn, te, _ = self.scene.target_ned_m
        half_fp = 0.5 * math.exp2(float(log2_fp.max()))
        reach = self._patch_half_m - half_fp
        dn, de = o_ne[0] - tn, o_ne[1] - te
        return bool(
            max(abs(float(gn.min()) + dn), abs(float(gn.max()) + dn)) < reach
            and max(abs(float(ge.min()) + de), abs(float(ge.max()) + de)) < reach
        )

    def _draw_marker(
        self, img: F32, gn: F32, ge: F32, log2_fp: F32, ground: npt.NDArray[np.bool_], o_ne: tuple[float, float]
    ) -> F32:
        tn, te, _ = self.scene.target_ned_m
        half = np.float32(self._patch_half_m)
        # Ground point relative to the target: north and east (m).
        rn = gn + np.float32(o_ne[0] - tn)
        re = ge + np.float32(o_ne[1] - te)
        # Candidates: within the patch plus a footprint (cheap bound first, exact coverage later).
        reach = np.float32(self._patch_half_m + 4.0 * self._marker_texel_m)
        inside = ground & (np.abs(rn) < reach) & (np.abs(re) < reach)
        count = int(np.count_nonzero(inside))
        if count == 0:
            return img
        idx = np.flatnonzero(inside)
        rn, re, lfp = rn[idx], re[idx], log2_fp[idx]
        fp = np.exp2(lfp)
        # Coverage of the patch square by the pixel's footprint box, per axis: exact box-filter antialiasing of
        # the quiet zone's outer edge (continuous in the pose, so the edge does not crawl).
        alpha = _box_coverage(rn, fp, half) * _box_coverage(re, fp, half)
        inv_texel = np.float32(1.0 / self._marker_texel_m)
        col = (re + half) * inv_texel - np.float32(0.5)
        row = (half - rn) * inv_texel - np.float32(0.5)
        n_levels = len(self._marker_levels)
        level = np.clip(lfp - np.float32(math.log2(self._marker_texel_m)), 0.0, n_levels - 1.0)
        lo_lv, hi_lv = math.floor(float(level.min())), math.ceil(float(level.max()))
        lum = np.zeros(level.size, np.float32)
        for lv in range(lo_lv, hi_lv + 1):
            # Trilinear blending as a tent over levels: weight 1 − |level − lv|, continuous in the footprint.
            if hi_lv == lo_lv:
                lum += self._sample_level(lv, col, row)
                continue
            wgt = np.maximum(np.float32(1.0) - np.abs(level - np.float32(lv)), np.float32(0.0))
            used = np.flatnonzero(wgt > 0.0)
            if used.size == 0:
                continue
            if used.size > level.size // 2:
                lum += self._sample_level(lv, col, row) * wgt
            else:
                lum[used] += self._sample_level(lv, col[used], row[used]) * wgt[used]
        if self.settings.marker_texture_dn > 0.0:
            lum += self._marker_texture(rn, re, lfp)
        # lum·α + base·(1 − α), not base + α·(lum − base): exact where α is 0 or 1 (a frame-filling marker then
        # gives the same pixels whatever the ground under it).
        lum *= alpha
        img[idx] = lum + img[idx] * (np.float32(1.0) - alpha)
        return img

    def _marker_texture(self, rn: F32, re: F32, lfp: F32) -> F32:
        """The print texture (DN) at points (north, east of the target, m) with log2 footprints ``lfp``: the
        ground's octave sum, each octave faded by the same footprint ramp, so it is continuous in the pose."""
        q = lfp * np.float32(-1.0 / (_FADE_HI - _FADE_LO))
        q_max = float(q.max())
        tex = np.zeros(rn.size, np.float32)
        for a, off, s_m, tile in self._marker_octaves:
            beta = (math.log2(s_m) - _FADE_LO) / (_FADE_HI - _FADE_LO)
            if q_max + beta <= 0.0:
                continue  # too fine for every pixel's footprint: weight 0 everywhere
            u = rn * np.float32(a[0, 0]) + re * np.float32(a[0, 1]) + np.float32(off[0])
            v = rn * np.float32(a[1, 0]) + re * np.float32(a[1, 1]) + np.float32(off[1])
            for c in (u, v):  # fold into one period (bilinear sampling stays inside the doubled tile)
                c -= np.floor(c * np.float32(1.0 / TILE_TEXELS)) * np.float32(TILE_TEXELS)
            w = q + np.float32(beta)
            np.clip(w, 0.0, 1.0, out=w)
            tex += w * _remap_points(tile, u, v)
        tex *= np.float32(self.settings.marker_texture_dn)
        return tex

    def _sample_level(self, level: int, col: F32, row: F32) -> F32:
        scale = np.float32(0.5**level)
        # cv2.pyrDown centres its output pixel i on input pixel 2i (a 5-tap kernel over 2i−2 … 2i+2), so level
        # L's pixel i sits on level-0 pixel 2^L·i: the level-L coordinate of level-0 coordinate c is c·2^−L.
        mx = col * scale
        my = row * scale
        return _remap_points(self._marker_levels[level], mx, my, border=self.settings.marker_white_dn)

    def _draw_spheres(self, img: F32, d: F32, t_ground: F32, o: Vec3) -> None:
        depth = t_ground.copy()
        owner = np.full(d.shape[1], -1, np.int16)
        for j, sph in enumerate(self.scene.obstacles):
            oc = np.array(o, np.float64) - np.array(sph.center_ned_m, np.float64)
            cc = float(oc @ oc) - sph.radius_m**2
            if cc <= 0.0:
                continue  # the camera is inside this sphere (a collision; the monitor reports it)
            b = oc.astype(np.float32) @ d
            cand = np.flatnonzero((b < 0.0) & (b * b > cc))
            if cand.size == 0:
                continue
            bc = b[cand].astype(np.float64)
            ts = (-bc - np.sqrt(bc * bc - cc)).astype(np.float32)
            nearer = ts < depth[cand]
            depth[cand[nearer]] = ts[nearer]
            owner[cand[nearer]] = j
        for j, sph in enumerate(self.scene.obstacles):
            idx = np.flatnonzero(owner == j)
            if idx.size:
                img[idx] = self._shade_sphere(j, sph, d[:, idx].T, depth[idx], o, idx)

    def _shade_sphere(self, j: int, sph: Sphere, d: F32, t: F32, o: Vec3, idx: npt.NDArray[np.intp]) -> F32:
        s = self.settings
        rel = (np.array(o, np.float32) - np.array(sph.center_ned_m, np.float32)) + d * t[:, None]  # hit − centre
        n = rel / np.float32(sph.radius_m)
        cos_inc = np.maximum(np.abs(np.sum(n * d, axis=1)), 0.05)
        log2_fp = np.log2(t * self._pa[idx] / cos_inc)
        k_vec, phase, log2_wl = self._sphere_waves[j]
        # weight_i = clip((log2 λ_i − log2 fp − 2 − lo) / (hi − lo)): a wave needs ≥ ~4 px per period to count
        # fully. Waves with weight 0 on every pixel of this sphere (too fine for its range) are left out.
        scale = np.float32(1.0 / (_FADE_HI - _FADE_LO))
        live = (log2_wl - float(log2_fp.min()) - 2.0 - _FADE_LO) * scale > 0.0
        if not live.any():
            tex = np.zeros(t.size, np.float32)
        else:
            k_vec, phase, log2_wl = k_vec[:, live], phase[live], log2_wl[live]
            wgt = np.clip((log2_wl[None, :] - log2_fp[:, None] - np.float32(2.0 + _FADE_LO)) * scale, 0.0, 1.0)
            tex = np.sum(wgt * np.cos(rel @ k_vec + phase[None, :]), axis=1) * np.float32(0.35)
        lambert = np.maximum(n @ self._sun.astype(np.float32), 0.0)
        return np.asarray(70.0 + 60.0 * lambert + s.sphere_contrast_dn * tex, np.float32)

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


def _sample_tile(tile: F32, maps: F32, fold: bool = True) -> F32:
    """Bilinear samples of a periodic tile (stored as 2×2 periods plus one wrapped row and column) at texel
    coordinates, which must lie in [0, 512) unless ``fold``.

    ``fold`` first folds them into [0, 256): cv2.remap's border path for out-of-range coordinates is 3–5×
    slower than its interior path, and the stored copies make every folded coordinate an interior one.
    """
    if fold:
        fl = maps * np.float32(1.0 / TILE_TEXELS)
        np.floor(fl, out=fl)
        fl *= np.float32(TILE_TEXELS)
        maps = maps - fl
    return np.asarray(cv2.remap(tile, maps, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP), np.float32)


def _remap_points(image: F32, x: F32, y: F32, border: float = 0.0) -> F32:
    """Bilinear samples (N) of a one-channel ``image`` at points (x, y), ``border`` outside (cv2.remap)."""
    n = x.size
    cols = 1024  # cv2.remap wants both map sides below 32767
    rows = -(-n // cols)
    mx = np.full(rows * cols, -10.0, np.float32)
    my = np.full(rows * cols, -10.0, np.float32)
    mx[:n], my[:n] = x, y
    out = cv2.remap(
        image,
        mx.reshape(rows, cols),
        my.reshape(rows, cols),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=border,
    )
    return np.asarray(out, np.float32).reshape(-1)[:n]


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


def _box_coverage(x: F32, width: F32, half: np.float32) -> F32:
    """Fraction of the box [x − w/2, x + w/2] inside [−half, half] (1-D, vectorized)."""
    hw = np.float32(0.5) * width
    overlap = np.minimum(x + hw, half) - np.maximum(x - hw, -half)
    cover = np.clip(overlap / width, 0.0, 1.0)
    # Exactly 1 where the box lies inside (the quotient can round to 1 − 2⁻²⁴ there); the formula meets it.
    np.putmask(cover, np.abs(x) + hw <= half, np.float32(1.0))
    return cover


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
