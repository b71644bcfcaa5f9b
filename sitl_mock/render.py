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
_Layer = tuple[tuple[slice, slice], "npt.NDArray[np.float32]", "npt.NDArray[np.float32]"]
"""A layer over the image: its box (rows, columns), α·luminance and 1 − α on it."""
_Octave = tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], float, F32]
"""A texture octave: ground → texel matrix (2×2), texel offset (2), weight offset beta, tile."""

TILE_TEXELS = 256
OCTAVE_TEXEL_M = (0.001, 0.004, 0.016, 0.064, 0.256, 1.024, 4.096)
"""Texel size of each ground octave (m); features span 4–16 texels, so 4 mm … 64 m."""
_FADE_LO, _FADE_HI = -0.5, 1.5  # log2(pixels per texel) where an octave's weight is 0 and 1
_DECIMATE = True  # evaluate octaves that are smooth over every pixel on a coarse lattice (tests switch it off)
_LATTICE_STEP = 4  # px between lattice points
_SMOOTH_WEIGHT = 2.5  # weight-ramp value (1 = full) from which an octave is smooth enough: ≥ 2^4.5 px per texel
_MIN_RAY_DOWN = 1e-4  # a ray with a smaller downward component is treated as parallel to the ground
_MARKER_CELL_TEXELS = 64  # texels per marker cell at pyramid level 0
_ATLAS_PAD = 3  # white texels around each pyramid level in the atlas (bilinear reads one beyond the clamp)
MARKER_TEXTURE_OCTAVES = 3
"""The marker's print texture uses the finest ground octaves' texel sizes (1, 4, 16 mm: features 4 mm … 0.26 m),
so it is seen only near touchdown (fisheye-320: below ~2 m; pinhole-320: below ~4 m) and averages out higher up."""
_MARKER_TEXTURE_SEED = 0x4D4B  # second seed word of the marker texture's generator (the ground's draws stay)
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
        self._q_pa = (-np.log2(np.maximum(pa, 1e-9)) / (_FADE_HI - _FADE_LO)).astype(np.float32)  # see render
        self._pa = pa.astype(np.float32)
        self._pa_min = float(np.maximum(pa, 1e-9).min())
        rng = np.random.default_rng(s.seed)
        self._tiles = [_band_limited_tile(rng) for _ in OCTAVE_TEXEL_M]
        angles = rng.uniform(0.0, 2.0 * math.pi, len(OCTAVE_TEXEL_M))
        offsets = rng.uniform(0.0, TILE_TEXELS, (len(OCTAVE_TEXEL_M), 2))
        self._octaves: list[_Octave] = [
            (_octave_matrix(a, s_m), off, _octave_beta(s_m), tile)
            for a, off, s_m, tile in zip(angles, offsets, OCTAVE_TEXEL_M, self._tiles, strict=True)
        ]
        self._marker_levels = _marker_pyramid(s.marker_dictionary, s.marker_id, s.marker_black_dn, s.marker_white_dn)
        self._atlas, atlas_tabs = _marker_atlas(self._marker_levels, s.marker_white_dn)
        self._atlas_luts = _atlas_luts(atlas_tabs)
        # The print texture: the ground's tiles at its finest texel sizes, with their own rotations and offsets
        # (from a generator of their own, so the ground's draws are unchanged), uncorrelated with the ground.
        mrng = np.random.default_rng((s.seed, _MARKER_TEXTURE_SEED))
        m_angles = mrng.uniform(0.0, 2.0 * math.pi, MARKER_TEXTURE_OCTAVES)
        m_offsets = mrng.uniform(0.0, TILE_TEXELS, (MARKER_TEXTURE_OCTAVES, 2))
        self._marker_octaves: list[_Octave] = [
            (_octave_matrix(a, s_m), off, _octave_beta(s_m), tile)
            for a, off, s_m, tile in zip(m_angles, m_offsets, OCTAVE_TEXEL_M, self._tiles, strict=False)
        ]
        cells = self._marker_bits(s) + 2  # marker side in cells: the bits plus the black border
        self._marker_texel_m = s.marker_size_m / (cells * _MARKER_CELL_TEXELS)
        self._patch_half_m = self._marker_levels[0].shape[0] * self._marker_texel_m / 2.0  # incl. quiet zone
        # The marker is not drawn where a pixel's footprint is more than 16 patches wide (its coverage α is then
        # < 1/256, < 0.4 DN): that keeps the box it is computed on small.
        self._marker_max_footprint_m = 32.0 * self._patch_half_m
        # The footprint from which on every ground octave's weight is 0 (see render).
        self._dead_footprint_m = OCTAVE_TEXEL_M[-1] * 2.0**-_FADE_LO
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
        h_pos = max(height, 0.0)
        dz_c = np.maximum(dz, np.float32(_MIN_RAY_DOWN))
        # q = −log2(footprint) / (hi − lo), footprint = h · pa / dz² (range h/dz over cos(incidence) dz): every
        # texture weight is clip(beta_k + q, 0, 1). Pixels off the ground (dz clamped) get weight 0 everywhere.
        inv_ramp = np.float32(1.0 / (_FADE_HI - _FADE_LO))
        q = np.log2(dz_c)
        q *= np.float32(2.0) * inv_ramp
        q += self._q_pa
        q += np.float32(-math.log2(max(height, 1e-9)) / (_FADE_HI - _FADE_LO))
        t = np.float32(h_pos) / dz_c  # range to the ground (finite everywhere; sky masked later)
        gn = (d[0] * t).reshape(h_img, w_img)  # ground point − camera, north and east (m)
        ge = (d[1] * t).reshape(h_img, w_img)
        # The ground texture's copy of them: rays whose footprint is too large for any octave to count are cut at
        # the range where that begins (their weights are 0 anyway), so the coordinates stay bounded and most
        # octaves need no per-pixel fold into the tile period.
        dz_dead = self._dead_dz(h_pos)
        if dz_dead > _MIN_RAY_DOWN:
            t_g = np.minimum(t, np.float32(h_pos / dz_dead))  # = h / max(dz, dz_dead)
            gn_g, ge_g = (d[0] * t_g).reshape(h_img, w_img), (d[1] * t_g).reshape(h_img, w_img)
        else:
            gn_g, ge_g = gn, ge
        q2 = q.reshape(h_img, w_img)
        ground2 = ground.reshape(h_img, w_img)
        o_ne = (float(o[0]), float(o[1]))
        layer = self._marker_layer(gn, ge, q2, ground2, o_ne)
        if self._marker_covers_frame(gn, ge, q2, ground2, o_ne):
            # Near touchdown over the target the marker and its quiet zone fill the view: the ground under
            # them (weight 1 − alpha = 0 everywhere) need not be computed.
            img = np.full((h_img, w_img), np.float32(s.ground_mean_dn), np.float32)
        else:
            # Nor is it computed under the opaque part of the marker where that spares a texture octave whole
            # rows or columns of its box: the octaves' boxes are found from q with those pixels left out.
            q_seen = q2
            if layer is not None:
                q_seen = q2.copy()
                np.putmask(q_seen[layer[0]], layer[2] == 0.0, np.float32(-np.inf))
            img = self._ground(gn_g, ge_g, q2, q_seen, ground2, o_ne, (r_nb, height))
        if layer is not None:
            self._blend(img, layer)
        flat = img.reshape(-1)
        np.putmask(flat, ~ground, np.float32(s.sky_dn))
        if self.scene.obstacles:
            # The range to the ground behind each pixel, ∞ off the ground (h / 0; a branch-free mask, which
            # is several times cheaper than a masked store over a fisheye's ragged sky).
            if h_pos > 0.0:
                depth = dz_c * ground  # dz_c > 0: +0 off the ground, so +∞
                with np.errstate(divide="ignore"):
                    np.divide(np.float32(h_pos), depth, out=depth)
            else:
                depth = np.full(dz.shape, np.float32(np.inf), np.float32)
            self._draw_spheres(flat, d, depth, (float(o[0]), float(o[1]), float(o[2])))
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
        pose: tuple[F32, float],
    ) -> F32:
        s = self.settings
        acc = np.zeros(q.shape, np.float32)
        if not ground.any():
            acc += np.float32(s.ground_mean_dn)
            return acc
        g_img = np.asarray(cv2.merge([gn, ge]), np.float32)
        self._add_octaves(acc, g_img, gn, ge, q, self._octaves, o_ne, pose, q_seen)
        acc *= np.float32(s.ground_contrast_dn)
        acc += np.float32(s.ground_mean_dn)
        return acc

    def _add_octaves(
        self,
        acc: F32,
        g_img: F32,
        gn: F32,
        ge: F32,
        q: F32,
        octaves: list[_Octave],
        origin_ne: tuple[float, float],
        pose: tuple[F32, float] | None,
        q_seen: F32 | None = None,
    ) -> None:
        """acc += Σ_k clip(beta_k + q, 0, 1) · tile_k(A_k (g + origin) + offset_k), unit σ per octave.

        ``g_img`` (h×w×2; also as its channels ``gn``, ``ge``) holds each pixel's ground point g (north, east;
        m) relative to a point that sits at ``origin_ne`` in the texture's frame (the camera for the ground, the
        camera relative to the target for the marker): the texture is a function of g + origin only. Each
        octave is computed on the bounding box of the pixels where its weight is > 0 (fine octaves: around the
        nadir, where the footprint is smallest) and skipped when that box is empty. ``pose`` (rotation,
        height) allows the coarse lattice for an octave that is smooth on every pixel of a whole frame (the
        ground; None for a part of one). ``q_seen`` (default q) is q with −∞ where the result will not be seen
        (under an opaque marker): the boxes are found from it.
        """
        qs = q if q_seen is None else q_seen
        q_row, q_col = qs.max(axis=1), qs.max(axis=0)
        # The ground extent of the whole array: where it fits an octave's tile period, so does any box's.
        whole_n_lo, whole_n_hi, _, _ = cv2.minMaxLoc(gn)
        whole_e_lo, whole_e_hi, _, _ = cv2.minMaxLoc(ge)
        coarse: F32 | None = None  # the lattice accumulator of the smooth octaves
        g_lat: F32 | None = None
        for a, off, beta, tile in octaves:
            rows = np.flatnonzero(q_row > -beta)
            cols = np.flatnonzero(q_col > -beta)
            if rows.size == 0 or cols.size == 0:
                continue
            r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
            shift = (a @ np.array(origin_ne) + off) % TILE_TEXELS  # the origin folded into the tile period
            m = np.hstack([a, shift[:, None]]).astype(np.float32)
            qb = q[r0:r1, c0:c1]
            qb_min = float(qb.min())
            if pose is not None and _DECIMATE and qb.shape == q.shape and qb_min + beta >= _SMOOTH_WEIGHT:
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
            gb = g_img[r0:r1, c0:c1]
            # If the box's ground extent maps to less than one tile period, one shift by whole periods puts every
            # coordinate inside the (doubled) tile and the per-pixel fold is not needed.
            fold = True
            for k in range(2):
                if k == 0:
                    n_lo, n_hi, e_lo, e_hi = whole_n_lo, whole_n_hi, whole_e_lo, whole_e_hi
                elif qb.shape != q.shape:
                    n_lo, n_hi, _, _ = cv2.minMaxLoc(gn[r0:r1, c0:c1])
                    e_lo, e_hi, _, _ = cv2.minMaxLoc(ge[r0:r1, c0:c1])
                else:
                    break
                corners = a @ np.array([[n_lo, n_hi, n_lo, n_hi], [e_lo, e_lo, e_hi, e_hi]]) + shift[:, None]
                lo_c, hi_c = corners.min(axis=1), corners.max(axis=1)
                if (hi_c - lo_c).max() < TILE_TEXELS - 2:
                    m[:, 2] -= (TILE_TEXELS * np.floor(lo_c / TILE_TEXELS)).astype(np.float32)
                    fold = False
                    break
            sample = _sample_tile(tile, np.asarray(cv2.transform(gb, m), np.float32), fold)
            accb = acc[r0:r1, c0:c1]  # a view: cv2's accumulate functions write into it in place
            if qb_min + beta >= 1.0:
                cv2.accumulate(sample, accb)  # full weight over the whole box
            else:
                w = qb + np.float32(beta)
                np.clip(w, 0.0, 1.0, out=w)
                cv2.accumulateProduct(w, sample, accb)
        if coarse is not None:
            # Bilinear upsampling by exactly _LATTICE_STEP: cv2.resize puts output pixel X on lattice coordinate
            # (X + 0.5)/step − 0.5, which is image pixel X − step (the lattice starts one step before the image).
            st = _LATTICE_STEP
            hl, wl = coarse.shape
            up = cv2.resize(coarse, (wl * st, hl * st), interpolation=cv2.INTER_LINEAR)
            acc += up[st : st + acc.shape[0], st : st + acc.shape[1]]

    def _lattice_ground(self, r_nb: F32, height: float) -> F32:
        """Ground point − camera (north, east; m) at the lattice points (h×w×2), for a pose whose lattice rays
        all hit the ground (the caller only uses it when every pixel's weight says so)."""
        d = r_nb @ self._lattice_rays_body
        t = np.float32(height) / np.maximum(d[2], np.float32(_MIN_RAY_DOWN))
        hl, wl = self._lattice_shape
        return np.asarray(cv2.merge([(d[0] * t).reshape(hl, wl), (d[1] * t).reshape(hl, wl)]), np.float32)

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
    ) -> _Layer | None:
        """The marker patch as a layer: its box in the image, α·luminance and 1 − α there (None: not in view).

        Computed on the bounding box of the pixels whose footprint box reaches the patch; α is exactly 0 on the
        rest of the box, which therefore keeps its pixels exactly (see _blend).
        """
        s = self.settings
        tn, te, _ = self.scene.target_ned_m
        half = np.float32(self._patch_half_m)
        dn, de = np.float32(o_ne[0] - tn), np.float32(o_ne[1] - te)
        ramp = np.float32(_FADE_HI - _FADE_LO)
        # Candidates: the footprint box (side fp = 2^(−ramp·q)) overlaps the patch on both axes, and is not too
        # large to draw the marker at all. First the box of the pixels within the largest reach (cheap
        # comparisons), then the exact test on it.
        reach_max = float(half) + 0.5 * self._marker_max_footprint_m
        near = (gn > np.float32(-reach_max - dn)) & (gn < np.float32(reach_max - dn))
        near &= ge > np.float32(-reach_max - de)
        near &= ge < np.float32(reach_max - de)
        box0 = _true_box(near)
        if box0 is None:
            return None
        rb, cb = box0
        reach = np.exp2(q[rb, cb] * -ramp)
        reach *= np.float32(0.5)
        reach += half
        inside = np.abs(gn[rb, cb] + dn) < reach
        inside &= np.abs(ge[rb, cb] + de) < reach
        inside &= ground[rb, cb]
        inside &= reach < np.float32(reach_max)
        box1 = _true_box(inside)
        if box1 is None:
            return None
        r0, r1 = rb.start + box1[0].start, rb.start + box1[0].stop
        c0, c1 = cb.start + box1[1].start, cb.start + box1[1].stop
        rn = gn[r0:r1, c0:c1] + dn  # ground point relative to the target: north and east (m)
        re = ge[r0:r1, c0:c1] + de
        qb = q[r0:r1, c0:c1]
        lfp = qb * -ramp  # log2 footprint
        fp = np.exp2(lfp)
        # Coverage of the patch square by the pixel's footprint box, per axis: exact box-filter antialiasing of
        # the quiet zone's outer edge (continuous in the pose, so the edge does not crawl).
        alpha = _box_coverage(rn, fp, half)
        alpha *= _box_coverage(re, fp, half)
        np.putmask(alpha, fp >= np.float32(self._marker_max_footprint_m), np.float32(0.0))
        inv_texel = np.float32(1.0 / self._marker_texel_m)
        col = re + half
        col *= inv_texel
        col -= np.float32(0.5)
        row = half - rn
        row *= inv_texel
        row -= np.float32(0.5)
        n_levels = len(self._marker_levels)
        level = lfp - np.float32(math.log2(self._marker_texel_m))
        np.clip(level, 0.0, n_levels - 1.0, out=level)
        lo_lv, hi_lv = math.floor(float(level.min())), math.ceil(float(level.max()))
        if hi_lv == lo_lv:
            lum = self._sample_level(lo_lv, col, row)
        elif hi_lv == lo_lv + 1:
            lum = self._sample_level(lo_lv, col, row)
            frac = level - np.float32(lo_lv)
            upper = self._sample_level(hi_lv, col, row)
            upper -= lum
            cv2.accumulateProduct(frac, upper, lum)
        else:
            lum = self._sample_atlas(level, col, row)
        if s.marker_texture_dn > 0.0:
            tex = np.zeros(qb.shape, np.float32)
            gnb, geb = gn[r0:r1, c0:c1], ge[r0:r1, c0:c1]
            g_box = np.asarray(cv2.merge([gnb, geb]), np.float32)
            self._add_octaves(tex, g_box, gnb, geb, qb, self._marker_octaves, (float(dn), float(de)), None)
            tex *= np.float32(s.marker_texture_dn)
            lum += tex
        lum *= alpha
        np.subtract(np.float32(1.0), alpha, out=alpha)
        return (slice(r0, r1), slice(c0, c1)), lum, alpha

    @staticmethod
    def _blend(img: F32, layer: _Layer) -> None:
        """img = α·lum + (1 − α)·img on the layer's box, in place: not img + α·(lum − img), so that it is exact
        where α is 0 or 1 (the ground under an opaque marker does not matter; the rest of the box is kept)."""
        box, lum_alpha, one_minus_alpha = layer
        view = img[box]
        view *= one_minus_alpha
        view += lum_alpha

    def _sample_atlas(self, level: F32, col: F32, row: F32) -> F32:
        """Trilinear samples of the pyramid at level-0 coordinates (col, row) and fractional ``level``.

        Two remaps of the atlas whatever the spread of levels (a fisheye near touchdown spans all of them): level
        lv = ⌊level⌋ and lv + 1, blended by the fraction, with each level's coordinates clamped to [−1, size]
        so that outside it the white padding is read, as the border value would be.
        """
        lv_u8 = level.astype(np.uint8)  # level ≥ 0: truncation is the floor
        base_tab, tabs = self._atlas_luts
        frac = level - np.asarray(cv2.LUT(lv_u8, base_tab), np.float32)
        lum: F32 | None = None
        for scale_lut, ox_lut, oy_lut, lim_lut in tabs:  # the lower level, then the upper one
            # Per-pixel level constants by table look-up (cv2.LUT: far cheaper than numpy's gather).
            scale = np.asarray(cv2.LUT(lv_u8, scale_lut), np.float32)
            lim = np.asarray(cv2.LUT(lv_u8, lim_lut), np.float32)
            x = col * scale
            np.maximum(x, np.float32(-1.0), out=x)
            np.minimum(x, lim, out=x)
            x += np.asarray(cv2.LUT(lv_u8, ox_lut), np.float32)
            y = row * scale
            np.maximum(y, np.float32(-1.0), out=y)
            np.minimum(y, lim, out=y)
            y += np.asarray(cv2.LUT(lv_u8, oy_lut), np.float32)
            sample = np.asarray(cv2.remap(self._atlas, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE),
                                np.float32)
            if lum is None:
                lum = sample
            else:
                sample -= lum
                cv2.accumulateProduct(frac, sample, lum)
        assert lum is not None
        return lum

    def _sample_level(self, level: int, col: F32, row: F32) -> F32:
        scale = np.float32(0.5**level)
        # cv2.pyrDown centres its output pixel i on input pixel 2i (a 5-tap kernel over 2i−2 … 2i+2), so level
        # L's pixel i sits on level-0 pixel 2^L·i: the level-L coordinate of level-0 coordinate c is c·2^−L.
        mx, my = (col, row) if level == 0 else (col * scale, row * scale)
        out = cv2.remap(
            self._marker_levels[level],
            mx,
            my,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=self.settings.marker_white_dn,
        )
        return np.asarray(out, np.float32)

    def _draw_spheres(self, img: F32, d: F32, t_ground: F32, o: Vec3) -> None:
        spheres = self.scene.obstacles
        oc = np.array(o, np.float64)[None, :] - np.array([sph.center_ned_m for sph in spheres], np.float64)
        cc = np.einsum("ij,ij->i", oc, oc) - np.array([sph.radius_m for sph in spheres]) ** 2
        b_all = oc.astype(np.float32) @ d  # ray · (camera − centre), every sphere in one product
        depth = t_ground
        owner = np.full(d.shape[1], -1, np.int16)
        hits: list[tuple[int, npt.NDArray[np.intp]]] = []
        for j in range(len(spheres)):
            if cc[j] <= 0.0:
                continue  # the camera is inside this sphere (a collision; the monitor reports it)
            # A ray hits the sphere ahead when b < 0 and b² > cc, i.e. b < −√cc.
            cand = np.flatnonzero(b_all[j] < np.float32(-math.sqrt(cc[j])))
            if cand.size == 0:
                continue
            bc = b_all[j, cand].astype(np.float64)
            ts = (-bc - np.sqrt(np.maximum(bc * bc - cc[j], 0.0))).astype(np.float32)
            nearer = ts < depth[cand]
            depth[cand[nearer]] = ts[nearer]
            owner[cand[nearer]] = j
            hits.append((j, cand))
        for j, cand in hits:  # the pixels each sphere still owns once every sphere is in (a nearer one wins)
            idx = cand[owner[cand] == j]
            if idx.size:
                img[idx] = self._shade_sphere(j, spheres[j], d[:, idx].T, depth[idx], o, idx)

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


def _true_box(mask: npt.NDArray[np.bool_]) -> tuple[slice, slice] | None:
    """The bounding box (rows, columns) of a 2-D mask's True entries; None if there are none."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    return slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1)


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


def _marker_atlas(levels: list[F32], white_dn: float) -> tuple[F32, tuple[F32, F32, F32, F32]]:
    """All pyramid levels in one image, each in a white margin of ``_ATLAS_PAD`` texels: level 0 on the left,
    the others stacked to its right. Returns the atlas and, per level, the coordinate scale 2^−L, the x and y
    offsets of its texel (0, 0) in the atlas, and its size − 1 + 1 (the clamp limit: one texel beyond its last)."""
    p = _ATLAS_PAD
    side0 = levels[0].shape[0]
    width = side0 + levels[1].shape[0] + 3 * p if len(levels) > 1 else side0 + 2 * p
    height = max(side0 + 2 * p, sum(lv.shape[0] + p for lv in levels[1:]) + p)
    atlas = np.full((height, width), np.float32(white_dn), np.float32)
    ox, oy = [float(p)], [float(p)]
    atlas[p : p + side0, p : p + side0] = levels[0]
    y = p
    for lv in levels[1:]:
        x = side0 + 2 * p
        atlas[y : y + lv.shape[0], x : x + lv.shape[1]] = lv
        ox.append(float(x))
        oy.append(float(y))
        y += lv.shape[0] + p
    scale = np.array([0.5**k for k in range(len(levels))], np.float32)
    size = np.array([float(lv.shape[0]) for lv in levels], np.float32)
    return atlas, (scale, np.array(ox, np.float32), np.array(oy, np.float32), size)


def _atlas_luts(tabs: tuple[F32, F32, F32, F32]) -> tuple[F32, list[tuple[F32, F32, F32, F32]]]:
    """cv2.LUT tables (256 entries) indexed by ⌊level⌋: the base level lv = min(⌊level⌋, n − 2) as a float, and
    for lv and lv + 1 the atlas constants (scale, x offset, y offset, clamp limit) of _marker_atlas."""
    n = tabs[0].size
    lv = np.minimum(np.arange(256), max(n - 2, 0))
    base = lv.astype(np.float32).reshape(1, 256)
    out = []
    for k in (0, 1):
        idx = np.minimum(lv + k, n - 1)
        out.append(tuple(np.ascontiguousarray(t[idx].astype(np.float32).reshape(1, 256)) for t in tabs))
    return base, [(a, b, c, d) for a, b, c, d in out]


def _box_coverage(x: F32, width: F32, half: np.float32) -> F32:
    """Fraction of the box [x − w/2, x + w/2] inside [−half, half] (1-D, vectorized)."""
    # The overlap of [x − w/2, x + w/2] with [−half, half] is min(half + w/2 − |x|, w, 2·half), at least 0.
    # Divided by w and clipped to [0, 1]: exactly 1 where the box lies inside.
    inv_w = np.float32(1.0) / width
    cover = np.abs(x)
    np.subtract(np.float32(0.5) * width + half, cover, out=cover)
    cover *= inv_w
    inv_w *= np.float32(2.0) * half
    np.minimum(cover, inv_w, out=cover)
    np.clip(cover, 0.0, 1.0, out=cover)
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
