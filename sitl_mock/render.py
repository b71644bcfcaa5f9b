"""The mock's camera: what a camera on the vehicle sees, by per-pixel ray casting. Pure: state in, pixels out.

Each pixel's unit ray (precomputed once from the camera model, camera frame) is rotated camera → body → NED
by the vehicle's attitude and intersected with the ground plane z = 0 and the scenario's spheres; the nearest
hit wins, and rays that hit nothing see a flat sky. Position is the camera's (VehicleState convention).

Why the textures look the way they do — they must not fake optical flow:
- Ground (render_ground.py): a sum of octaves of band-limited, tileable noise (each a 256×256 tile whose spectrum holds
  wavelengths of 4–16 texels, generated once from a seed), texel sizes 1 mm … 4 m in steps of ×4, each octave
  rotated and offset so the tiles never line up. The texture is a function of the ground point only; what the
  pixel sees of it is weighted by the pixel's footprint on the ground,
  footprint = range · pixel angle / cos(incidence): an octave's weight ramps linearly in log2(texel /
  footprint) from 0 (a texel smaller than 1/√2 pixel, where it would alias) to 1 (2√2 pixels per texel).
  The weight is a continuous function of the pose, so descending changes the picture smoothly (no mip level
  pops), and the octaves are spaced exactly one ramp width apart, so the total contrast stays about constant
  from 20 m to touchdown. Bilinear sampling of a band-limited tile is exact enough below the fade.
- Landing pads (render_pad.py): each pad of the Scene is printed with its layout's ArUco markers (a scene
  without pads: one marker from the settings, DICT_4X4_50 id 0 of side ``marker_size_m`` by default, centred
  on the target), axis-aligned: marker image right = east, image down = south. Each marker has a one-cell
  white quiet zone, is sampled from a mip pyramid by footprint and blended by the exact box coverage of the
  pixel's footprint, and carries the print's fine texture, so that near touchdown, where the pad fills the
  view, a tracker finds corners on it; higher up it averages out.
- Spheres (render_spheres.py): a texture fixed to the sphere — a sum of 3-D cosines of the hit point
  relative to the centre, in four wavelength bands from r/24 to r/1.5 with six evenly spread directions each
  (no stripes), each faded by the footprint like the ground octaves — on a Lambert-shaded base with a fixed
  sun (the shading moves with the sphere, not the camera).
- Optional sensor effects (render_effects.py, RenderSettings): exposure gain and a sinusoidal exposure
  flicker, Gaussian blur, Gaussian pixel noise (seeded by the settings' seed and the state's time: the
  same state renders the same frame).

The settings are render_settings.py's. This module holds the Renderer: it computes each frame's rays, ground
points and footprints once (``_Frame``) and hands them to the parts.

Two paths draw the same picture but for rounding. The numpy/OpenCV code is the reference, and the one used with
``OFLOW_JIT=0``, without numba, or where any kernel fails to compile or to agree with its Python self at import.
With numba (the ``fast`` extra) the per-pixel work runs in compiled, vectorized kernels (render_kernels.py,
``Renderer._render_compiled``): one pass for the frame's geometry, one per marker's box test and per marker's
layer, one call for all ground octaves (and one for a pad's print texture), one for the blending of every pad and
one for the sky, gain and rounding, instead of ~10–40 numpy/OpenCV passes each with their temporaries (on the
benchmark landing ≈ 4× cheaper a frame than the reference; docs/camera.md, "Speed"); the lattice octaves, the
spheres, blur and noise are the reference's code on both paths. What
differs between them is rounding only: the kernels' own bilinear interpolation instead of ``cv2.remap``'s, the
marker pyramid read per level instead of through the atlas, float32 texel coordinates formed in one expression (no
fold-or-clamp choice: every coordinate is folded), the footprint as h·pa/dz² instead of 2^(−ramp·q). The test
(tests/render/test_render_kernels.py) holds a compiled frame to the reference's: ≤ 1 DN on ≥ 99.9 % of the
pixels, ≤ 3 DN anywhere. Measured over 254 frames (descents onto the pads, ground only, grazing views): 0.016 %
of the pixels off by 1 DN, none by more. So camera-mode flights with and without numba differ by what that
rounding does to the estimator; the ideal mode renders nothing and is unaffected. The shortcuts of both paths
(boxes, skipped pixels) are exact: they leave out only pixels whose result is multiplied by 0.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import cv2
import numpy as np
import numpy.typing as npt

from sitl_mock import render_kernels as kernels
from sitl_mock.camera_model import CameraModel, camera_from_section, rotation_matrix
from sitl_mock.geometry import Vec3, is_finite
from sitl_mock.pad_layout import PadLayout, single_marker_layout
from sitl_mock.render_effects import U8, exposure_gain, finish
from sitl_mock.render_ground import (
    F32,
    FADE_HI,
    FADE_LO,
    MIN_RAY_DOWN,
    OCTAVE_TEXEL_M,
    TILE_TEXELS,
    Box,
    GroundTexture,
    LatticeRays,
    Octave,
    affine,
    band_limited_tile,
    lattice_rays,
    make_octave,
)
from sitl_mock.render_pad import (
    Layer,
    MarkerPatch,
    MarkerPyramid,
    blend_pad,
    cached_marker_print,
    cached_packed_levels,
    print_texture_layer,
)
from sitl_mock.render_settings import RenderSettings, render_settings_from_section
from sitl_mock.render_spheres import CullBlocks, Spheres, cull_blocks
from sitl_mock.scenario import Scenario
from sitl_mock.setup_cache import disk_cached
from sitl_mock.vehicle import VehicleState
from sitl_mock.world import Sphere

__all__ = [
    "MARKER_TEXTURE_OCTAVES",
    "RenderSettings",
    "Renderer",
    "Scene",
    "ScenePad",
    "render_settings_from_section",
    "renderer_for_scenario",
    "scene_for_scenario",
]

MARKER_TEXTURE_OCTAVES = 3
"""The marker's print texture uses the finest ground octaves' texel sizes (1, 4, 16 mm: features 4 mm … 0.26 m),
so it is seen only near touchdown (fisheye-320: below ~2 m; pinhole-320: below ~4 m) and averages out higher up."""
_MARKER_TEXTURE_SEED = 0x4D4B  # second seed word of the marker texture's generator (the ground's draws stay)


@dataclass(frozen=True)
class ScenePad:
    """A landing pad on the ground: its centre (the landing point, on z = 0, NED m) and its printed layout
    (marker ids, sizes, offsets from the centre; sitl_mock.pad_layout)."""

    center_ned_m: Vec3
    layout: PadLayout


@dataclass(frozen=True)
class Scene:
    """What there is to see: the landing point (on z = 0, NED m), the sphere obstacles and the pads. Without
    ``pads`` the scene has one pad at ``target_ned_m``: the settings' single marker (marker_dictionary,
    marker_id, marker_size_m)."""

    target_ned_m: Vec3
    obstacles: tuple[Sphere, ...] = ()
    pads: tuple[ScenePad, ...] = ()


class _Frame:
    """One frame's per-pixel geometry, computed once in ``Renderer.render`` and read by the parts: the NED rays
    (3×N, and as 3×H×W), their downward components floored at MIN_RAY_DOWN (H×W), the mask of rays that hit
    the ground plane, q = −log2(footprint)/(hi − lo) (every texture weight is clip(beta + q, 0, 1)), each
    ground point − camera (north ``gn``, east ``ge``; m), the camera position (NED m), its height (m; ``h_pos``
    floored at 0) and the NED-from-body rotation."""

    __slots__ = ("d", "d_img", "dz_c", "ge", "gn", "ground", "h_pos", "height", "inv_fp", "n_ground", "o", "o_ne", "q",
                 "r_nb")

    def __init__(self, d: F32, d_img: F32, dz_c: F32, ground: npt.NDArray[np.bool_], q: F32, gn: F32, ge: F32,
                 o: Vec3, height: float, r_nb: F32) -> None:
        self.d, self.d_img, self.dz_c, self.ground, self.q = d, d_img, dz_c, ground, q
        self.gn, self.ge = gn, ge
        self.o = o
        self.o_ne = (o[0], o[1])
        self.height = height
        self.h_pos = max(height, 0.0)
        self.r_nb = r_nb
        self.inv_fp: F32 | None = None  # 1/footprint (1/m), the compiled path's (_frame_compiled)
        self.n_ground = -1  # how many rays hit the ground, the compiled path's (−1: not counted)


class _FrameBuffers:
    """The compiled path's frame-size working arrays, reused from frame to frame by one call at a time (each is
    written whole, or cleared, before it is read in a frame): _Frame's NED rays (3×N, only with spheres; else
    3×0), dz_c, ground, q, gn, ge and 1/footprint, the mask of pixels an opaque marker covers, the float picture and
    a row of scratch. The flat views are frame_geometry's outputs."""

    def __init__(self, shape: tuple[int, int], rays: bool) -> None:
        h, w = shape
        self.d = np.empty((3, h * w if rays else 0), np.float32)
        self.d_img = self.d.reshape(3, h, w) if rays else self.d
        self.dz_c, self.q, self.gn, self.ge, self.inv_fp, self.img = (np.empty(shape, np.float32) for _ in range(6))
        self.ground = np.empty(shape, np.bool_)
        self.hidden = np.empty(shape, np.uint8)
        self.row = np.empty(w, np.float32)  # blend_layers' scratch row
        self.dz_c_flat, self.gn_flat, self.ge_flat, self.inv_fp_flat = (a.reshape(-1) for a in (self.dz_c, self.gn,
                                                                                                 self.ge, self.inv_fp))
        self.ground_flat = self.ground.reshape(-1)


class Renderer:
    """Renders grayscale frames (H×W uint8, the camera's size) of a Scene from vehicle states.

    Construction precomputes everything pose-independent (rays, pixel angles, texture tiles in DN, each
    marker's pyramid and atlas, the blocks spheres are culled by); ``render`` is then a pure function of the
    state. The compiled path reuses its frame-size working arrays (``_FrameBuffers``) from one call to the next:
    a call takes a set from the renderer's pool (or makes one) and puts it back when done, so that calls at once
    (threads: the kernels release the GIL) each have their own; the frame returned is always a fresh array, never
    one of them.
    """

    def __init__(self, camera: CameraModel, scene: Scene, settings: RenderSettings | None = None) -> None:
        self.camera = camera
        self.scene = scene
        self.settings = settings or RenderSettings()
        s = self.settings
        h, w = camera.image_height, camera.image_width
        self._shape = (h, w)
        tables = _camera_tables(camera)
        self._rays_body, self._q_pa, pa = tables.rays_body, tables.q_pa, tables.pixel_angle
        self._q_pa_max = float(tables.q_pa.max())  # for a bound on q (see _print_compiled)
        self._pa_flat = pa
        self._sky = np.full((h, w), np.float32(s.sky_dn), np.float32)
        self._no_hidden = np.zeros((h, w), np.uint8)  # the print texture's mask for the compiled octaves (never set)
        self._pool: list[_FrameBuffers] = []  # the compiled path's working arrays not in use (_render_compiled)
        pa_min, pa_max = tables.pa_min, tables.pa_max
        textures = _textures(s.seed, s.ground_contrast_dn, s.marker_texture_dn)
        rng = np.random.default_rng(s.seed)
        rng.bit_generator.state = textures.rng_state  # as after the tiles' and octaves' draws
        self.ground_texture = GroundTexture(camera, textures.octaves, s.ground_mean_dn, pa_min, tables.lattice)
        print_octaves = textures.print_octaves
        self.pads = scene.pads or (
            ScenePad(scene.target_ned_m, single_marker_layout(s.marker_dictionary, s.marker_id, s.marker_size_m)),)
        prints: dict[tuple[str, int], MarkerPyramid] = {}
        self.patches: list[MarkerPatch] = []  # every marker of every pad, in drawing order (each layout's)
        self._pad_ranges: list[tuple[int, int]] = []  # each pad's markers in ``patches``: [start, stop)
        for pad in self.pads:
            pn, pe = float(pad.center_ned_m[0]), float(pad.center_ned_m[1])
            first = len(self.patches)
            for m in pad.layout.markers:
                key = (pad.layout.dictionary, m.id)
                if key not in prints:
                    prints[key] = cached_marker_print(key[0], m.id, s.marker_black_dn, s.marker_white_dn)
                patch = MarkerPatch(
                    prints[key], m.size_m, (pn + m.center_ne_m[0], pe + m.center_ne_m[1]), (pn, pe),
                    s.marker_white_dn, pa_max, self.ground_texture if s.marker_texture_dn > 0.0 else None,
                    print_octaves, packed=cached_packed_levels(key[0], m.id, s.marker_black_dn, s.marker_white_dn)
                    if kernels.ENABLED else None)
                patch.parent = _printed_in(self.patches[first:], patch, first)
                self.patches.append(patch)
            self._pad_ranges.append((first, len(self.patches)))
        # Markers sharing what they are printed in (a pad's top-level markers share the frame, a marker's nested
        # ones its layer's box): where there are several, one test of the rectangle that holds all their
        # candidate pixels narrows the box each of them is then computed on (see _group_box).
        siblings: dict[tuple[int, int | None], list[int]] = {}
        for pad_index, (start, stop) in enumerate(self._pad_ranges):
            for k in range(start, stop):
                siblings.setdefault((pad_index, self.patches[k].parent), []).append(k)
        self._siblings = {key: ks for key, ks in siblings.items() if len(ks) > 1}
        self.spheres = Spheres(scene.obstacles, rng, tables.cull, pa, s.sphere_contrast_dn)

    def marker_corners_ned_m(self, index: int = 0) -> tuple[Vec3, Vec3, Vec3, Vec3]:
        """A marker's black-square corners in NED (``index`` into ``patches``: every pad's markers in order;
        0 is the first pad's first marker), in cv2.aruco's order (top-left, top-right, bottom-right,
        bottom-left of the marker image): image right = east, image down = south."""
        p = self.patches[index]
        n, e = p.center_ne_m
        a = p.size_m / 2.0
        return ((n + a, e - a, 0.0), (n + a, e + a, 0.0), (n - a, e + a, 0.0), (n - a, e - a, 0.0))

    # --- rendering ------------------------------------------------------------------------------------------

    def render(self, state: VehicleState) -> U8:
        """The frame the camera sees at ``state`` (H×W uint8). Pure: the same state gives the same frame.

        Raises ValueError for a non-finite position, attitude or time (a frame of NaNs is no picture).
        """
        if not is_finite((*state.position_ned_m, *state.attitude_q, state.time_s)):
            raise ValueError(f"cannot render a non-finite state: {state}")
        if kernels.ENABLED:
            return self._render_compiled(state)
        f = self._frame(state)
        s = self.settings
        layers: list[Layer] = []
        pads: list[tuple[list[Layer], tuple[slice, slice], F32 | None]] = []  # per pad in view: layers, box, print
        boxes: list[tuple[slice, slice] | None] = []  # per patch, its layer's box (None: not in view)
        full = (slice(0, self._shape[0]), slice(0, self._shape[1]))
        for pad_index, (start, stop) in enumerate(self._pad_ranges):
            pad_layers: list[Layer] = []
            group_boxes: dict[int | None, tuple[slice, slice] | None] = {}
            for p in self.patches[start:stop]:
                outer = self._outer_box(pad_index, p, boxes, group_boxes, full, f)
                if outer is None:
                    layer = None
                elif outer is full:
                    layer = p.layer(f.gn, f.ge, f.q, f.ground, f.o_ne, f.height)
                else:
                    layer = p.layer_within(outer, f.gn, f.ge, f.q, f.ground, f.o_ne, f.height)
                boxes.append(None if layer is None else layer[0])
                if layer is not None:
                    pad_layers.append(layer)
            if pad_layers:
                # Every layer of a pad lies within the union of its outermost ones' boxes.
                box = _union([b for b, p in zip(boxes[start:stop], self.patches[start:stop], strict=True)
                              if b is not None and p.parent is None])
                pads.append((pad_layers, box, print_texture_layer(self.patches[start], box, f.gn, f.ge, f.q,
                                                                  f.o_ne, f.height)))
                layers.extend(pad_layers)
        covered = self._covered(f, boxes)
        # From here on the ground texture's copy of the ground points: rays whose footprint is too large for any
        # octave to count (dz below dz_dead) have their points clipped to the square that every other point
        # lies in (|g| ≤ h/dz_dead; their weights are 0 anyway), so the coordinates stay bounded and most octaves
        # need no per-pixel fold into the tile period.
        dz_dead = self.ground_texture.dead_dz(f.h_pos)
        if dz_dead > MIN_RAY_DOWN:
            g_max = f.h_pos / dz_dead
            np.clip(f.gn, -g_max, g_max, out=f.gn)
            np.clip(f.ge, -g_max, g_max, out=f.ge)
        if covered:
            # Near touchdown over a pad a marker and its quiet zone fill the view: the ground under them
            # (weight 1 − alpha = 0 everywhere) need not be computed.
            img = np.full(self._shape, np.float32(s.ground_mean_dn), np.float32)
        else:
            # Nor is it computed under the opaque part of the markers where that spares a texture octave whole
            # rows or columns of its box: the octaves' boxes are found from q with those pixels left out.
            q_seen = f.q
            hole: Box | None = None
            if layers:
                q_seen = f.q.copy()
                largest = 0
                for box, _, keep in layers:
                    opaque = keep == 0.0
                    np.putmask(q_seen[box], opaque, np.float32(-np.inf))
                    if opaque.size > largest:
                        largest = opaque.size
                        hole = _opaque_box(box, opaque)
            img = self.ground_texture.ground(f.gn, f.ge, f.q, q_seen, f.ground, f.o_ne, f.r_nb, f.height, hole)
        for pad_layers, box, texture in pads:
            blend_pad(img, pad_layers, box, texture)
        cv2.copyTo(self._sky, np.logical_not(f.ground).view(np.uint8), img)
        if self.scene.obstacles:
            self.spheres.draw(img.reshape(-1), f.d, f.dz_c.reshape(-1), f.ground.reshape(-1), f.o, f.r_nb)
        return finish(img, state.time_s, s)

    def _covered(self, f: _Frame, boxes: list[tuple[slice, slice] | None]) -> bool:
        """Whether a marker covers the whole frame: a nested marker covers it only if the one it is printed in
        does, and a marker only if its layer's box is the whole image."""
        h_img, w_img = self._shape
        return any(p.covers_frame(f.gn, f.ge, f.q, f.ground, f.o_ne)
                   for p, b in zip(self.patches, boxes, strict=True)
                   if p.parent is None and b is not None and b[0].stop - b[0].start == h_img
                   and b[1].stop - b[1].start == w_img)

    def _render_compiled(self, state: VehicleState) -> U8:
        """``render`` by the compiled kernels (render_kernels): the same steps as the reference, but the layers
        of every pad computed in one sweep, last drawn first, sharing one mask of the pixels an opaque later
        marker covers (render_kernels.marker_layer), which is also what the ground leaves out (its q_seen), and all
        ground octaves added in one kernel call (GroundTexture.add_octaves_compiled). The ground points are not
        clipped (the compiled octaves fold every coordinate). The working arrays: a set from the pool, put back when
        done (list.pop and append are atomic, so a call at the same time takes another set or makes its own)."""
        try:
            buffers = self._pool.pop()
        except IndexError:
            buffers = _FrameBuffers(self._shape, bool(self.scene.obstacles))
        try:
            return self._render_into(state, buffers)
        finally:
            self._pool.append(buffers)

    def _render_into(self, state: VehicleState, buffers: _FrameBuffers) -> U8:
        """_render_compiled with the working arrays ``buffers``."""
        f = self._frame_compiled(state, buffers)
        assert f.inv_fp is not None
        s = self.settings
        boxes = self._boxes_compiled(f)
        hidden = buffers.hidden  # the pixels an opaque marker covers
        hidden.fill(0)
        # Every layer's α·luminance and 1 − α in two buffers (blend_layers reads them in one call); per layer its
        # box (r0, r1, c0, c1) and offset in them, as Python lists until blend_layers' arrays are built.
        n_layers = len(self.patches)
        layer_boxes: list[tuple[int, int, int, int]] = [(0, 0, 0, 0)] * n_layers
        offsets = [0] * n_layers
        total = 0
        for k, box in enumerate(boxes):
            if box is not None:
                r0, r1, c0, c1 = box[0].start, box[0].stop, box[1].start, box[1].stop
                layer_boxes[k] = (r0, r1, c0, c1)
                offsets[k] = total
                total += (r1 - r0) * (c1 - c0)
        lum_all = np.empty(total, np.float32)
        keep_all = np.empty(total, np.float32)
        drawn: list[Layer | None] = [None] * n_layers
        for k in range(n_layers - 1, -1, -1):
            box = boxes[k]
            if box is not None:
                r0, r1, c0, c1 = layer_boxes[k]
                shape = (r1 - r0, c1 - c0)
                o = offsets[k]
                area = shape[0] * shape[1]
                mask = hidden if _SKIP_HIDDEN else np.zeros(self._shape, np.uint8)
                drawn[k] = self.patches[k].layer_compiled(box, f.gn, f.ge, f.q, f.inv_fp, f.o_ne, mask,
                                                          lum_all[o : o + area].reshape(shape),
                                                          keep_all[o : o + area].reshape(shape))
                if not _SKIP_HIDDEN:
                    hidden |= mask
        # Per pad in view: its layers (indices into drawn, in order), its box and its print texture.
        order: list[int] = []
        pad_layers = [0]
        pad_boxes: list[tuple[int, int, int, int]] = []
        textures: list[F32 | None] = []
        for start, stop in self._pad_ranges:
            ks = [k for k in range(start, stop) if drawn[k] is not None]
            if ks:
                box = _union([b for b, p in zip(boxes[start:stop], self.patches[start:stop], strict=True)
                              if b is not None and p.parent is None])
                order.extend(ks)
                pad_layers.append(len(order))
                pad_boxes.append((box[0].start, box[0].stop, box[1].start, box[1].stop))
                textures.append(self._print_compiled(start, box, f))
        img = buffers.img
        img.fill(np.float32(s.ground_mean_dn))
        # The ground is not computed where a marker covers the whole frame, nor under the opaque markers (hidden).
        if f.n_ground > 0 and not self._covered(f, boxes):
            h_img, w_img = self._shape
            self.ground_texture.add_octaves_compiled(img, (0, 0), f.gn, f.ge, f.q, hidden, (0, h_img, 0, w_img),
                                                     self.ground_texture.octaves, f.o_ne, f.height, f.r_nb)
        if order:
            # The pads' print textures in one buffer too (tex_offsets −1: a pad without one).
            tex_offsets: list[int] = []
            parts: list[F32] = []
            pos = 0
            for tex in textures:
                tex_offsets.append(-1 if tex is None else pos)
                if tex is not None:
                    parts.append(tex.reshape(-1))
                    pos += tex.size
            parts = parts or [np.zeros(1, np.float32)]
            tex_all = parts[0] if len(parts) == 1 else np.concatenate(parts)
            kernels.K_blend_layers(img, np.array([layer_boxes[k] for k in order], np.int64),
                                   np.array([offsets[k] for k in order], np.int64), lum_all, keep_all,
                                   np.array(pad_layers, np.int64), np.array(pad_boxes, np.int64),
                                   np.array(tex_offsets, np.int64), tex_all, buffers.row)
        if self.scene.obstacles or s.blur_sigma_px > 0.0 or s.noise_sigma_dn > 0.0:
            kernels.K_sky(img, f.ground, s.sky_dn)
            if self.scene.obstacles:
                self.spheres.draw(img.reshape(-1), f.d, f.dz_c.reshape(-1), f.ground.reshape(-1), f.o, f.r_nb)
            return finish(img, state.time_s, s)
        out = np.empty(self._shape, np.uint8)
        kernels.K_sky_to_u8(img, f.ground, s.sky_dn, exposure_gain(state.time_s, s), out)
        return out

    def _print_compiled(self, first: int, box: tuple[slice, slice], f: _Frame) -> F32 | None:
        """print_texture_layer by the compiled octaves: the print texture of the pad whose first marker is patch
        ``first``, on the image box ``box`` (None: flat print, or every weight 0 there)."""
        patch = self.patches[first]
        if patch.print_texture is None:
            return None
        beta_max = max((o.beta for o in patch.print_octaves), default=-math.inf)
        # Every pixel's q is at most q_pa's maximum − log2(h)/ramp (its log2(dz_c) term is ≤ 0 but for float32
        # rounding, in the margin): where that bound already gives every weight 0, so would the box's maximum (the
        # test below, the reference's), without a pass over the box; above ~2 m with the fisheye.
        q_bound = self._q_pa_max - math.log2(max(f.height, 1e-9)) / (FADE_HI - FADE_LO) + 1e-3
        if q_bound + beta_max <= 0.0 or cv2.minMaxLoc(f.q[box])[1] + beta_max <= 0.0:
            return None  # every weight clip(beta + q, 0, 1) is 0: adding the texture would add zeros
        pn, pe = patch.pad_center_ne_m
        r0, r1, c0, c1 = box[0].start, box[0].stop, box[1].start, box[1].stop
        tex = np.zeros((r1 - r0, c1 - c0), np.float32)
        patch.print_texture.add_octaves_compiled(tex, (r0, c0), f.gn, f.ge, f.q, self._no_hidden, (r0, r1, c0, c1),
                                                 patch.print_octaves, (f.o_ne[0] - pn, f.o_ne[1] - pe), f.height,
                                                 None)
        return tex

    def _outer_box(self, pad_index: int, p: MarkerPatch, boxes: list[tuple[slice, slice] | None],
                   group_boxes: dict[int | None, tuple[slice, slice] | None], full: tuple[slice, slice],
                   f: _Frame) -> tuple[slice, slice] | None:
        """The image box patch ``p`` can be seen in (None: nowhere), for the reference and the compiled path
        alike: a nested marker only where the one it is printed in is (``boxes``, the earlier patches' boxes),
        narrowed to its siblings' common rectangle (``group_boxes``, filled once per parent per frame)."""
        outer = full if p.parent is None else boxes[p.parent]
        group = self._siblings.get((pad_index, p.parent))
        if outer is not None and group is not None:
            if p.parent not in group_boxes:
                group_boxes[p.parent] = _group_box([self.patches[k] for k in group], outer, f)
            outer = group_boxes[p.parent]
        return outer

    def _boxes_compiled(self, f: _Frame) -> list[tuple[slice, slice] | None]:
        """Every patch's layer box (None: not in view), in order, by the compiled tests: the boxes the reference
        loop in ``render`` finds (a nested marker within its outer one's box, siblings within their common
        rectangle)."""
        assert f.inv_fp is not None
        boxes: list[tuple[slice, slice] | None] = []
        full = (slice(0, self._shape[0]), slice(0, self._shape[1]))
        for pad_index, (start, stop) in enumerate(self._pad_ranges):
            group_boxes: dict[int | None, tuple[slice, slice] | None] = {}
            for p in self.patches[start:stop]:
                outer = self._outer_box(pad_index, p, boxes, group_boxes, full, f)
                boxes.append(None if outer is None else p.box_compiled(outer, f.gn, f.ge, f.inv_fp, f.ground, f.o_ne,
                                                                        f.height))
        return boxes

    def _frame_compiled(self, state: VehicleState, b: _FrameBuffers) -> _Frame:
        """``_frame`` by the compiled kernel (render_kernels.frame_geometry, one pass for the rays, ground points
        and 1/footprint; q by the reference's own numpy/OpenCV ops on dz_c), for the compiled layers, in the
        working arrays ``b``. The NED rays (``d``, ``d_img``) are empty (3×0) in a scene
        without spheres, the only part that reads them."""
        o = state.position_ned_m
        r_nb = rotation_matrix(state.attitude_q).astype(np.float32)
        height = -float(o[2])
        # The NED rays only for the spheres (an empty array otherwise: the kernel does not write them).
        rays = bool(self.scene.obstacles)
        d, dz_c, gn, ge, inv_fp, ground, q = b.d, b.dz_c, b.gn, b.ge, b.inv_fp, b.ground, b.q
        hits = kernels.K_frame_geometry(self._rays_body, r_nb, self._pa_flat, height, MIN_RAY_DOWN, d, b.dz_c_flat,
                                        b.ground_flat, b.gn_flat, b.ge_flat, b.inv_fp_flat, rays)
        # q as the reference computes it (numpy's log2, then cv2.addWeighted: the same bits), into q's buffer.
        ramp = FADE_HI - FADE_LO
        np.log2(dz_c, out=q)
        cv2.addWeighted(q, 2.0 / ramp, self._q_pa, 1.0, -math.log2(max(height, 1e-9)) / ramp, dst=q)
        f = _Frame(d, b.d_img if rays else d, dz_c, ground, q, gn, ge, (float(o[0]), float(o[1]), float(o[2])),
                   height, r_nb)
        f.inv_fp = inv_fp
        f.n_ground = hits
        return f

    def _frame(self, state: VehicleState) -> _Frame:
        """The state's per-pixel rays, ground points and footprints (see _Frame)."""
        h_img, w_img = self._shape
        o = state.position_ned_m
        r_nb = rotation_matrix(state.attitude_q).astype(np.float32)
        d = r_nb @ self._rays_body  # 3×N unit rays in NED (rows contiguous: the ops below stream them)
        d_img = d.reshape(3, h_img, w_img)
        height = -float(o[2])
        dz = d_img[2]
        ground = dz > MIN_RAY_DOWN
        if height <= 0.0:
            ground[:] = False  # at or below the ground plane nothing but the plane's edge-on line is visible
        h_pos = max(height, 0.0)
        dz_c = np.maximum(dz, np.float32(MIN_RAY_DOWN))
        # q = −log2(footprint) / (hi − lo), footprint = h · pa / dz² (range h/dz over cos(incidence) dz): every
        # texture weight is clip(beta_k + q, 0, 1). Pixels off the ground (dz clamped) get weight 0 everywhere.
        ramp = FADE_HI - FADE_LO
        q = affine(np.log2(dz_c), self._q_pa, 2.0 / ramp, 1.0, -math.log2(max(height, 1e-9)) / ramp)
        # Ground point − camera, north and east (m): the ray times the range h/dz (finite everywhere; the sky is
        # masked later), one pass each.
        gn = np.asarray(cv2.divide(d_img[0], dz_c, scale=h_pos), np.float32)
        ge = np.asarray(cv2.divide(d_img[1], dz_c, scale=h_pos), np.float32)
        return _Frame(d, d_img, dz_c, ground, q, gn, ge, (float(o[0]), float(o[1]), float(o[2])), height, r_nb)


# --- set-up shared between renderers -------------------------------------------------------------------------
# A sweep builds one Renderer per flight, mostly of the same camera and settings: what depends only on the camera
# or only on the texture settings is computed once per process (arrays read-only) and shared. Keyed by value
# (CameraModel compares by its fields), so a changed calibration or seed gets its own entry.
_SETUP_CACHE_SIZE = 8
_SKIP_HIDDEN = True  # the compiled layers skip pixels a later opaque marker covers (tests switch it off)


class _CameraTables(NamedTuple):
    """Per-pixel constants of a camera: body-frame rays (3×N), q's pixel-angle term, pixel angles (flat), their
    extremes, the ground's coarse lattice and the spheres' cull blocks."""

    rays_body: F32
    q_pa: F32
    pixel_angle: F32
    pa_min: float
    pa_max: float
    lattice: LatticeRays
    cull: CullBlocks


@functools.lru_cache(maxsize=_SETUP_CACHE_SIZE)
@disk_cached("camera_tables")
def _camera_tables(camera: CameraModel) -> _CameraTables:
    h, w = camera.image_height, camera.image_width
    rays_cam = camera.pixel_rays().reshape(-1, 3).astype(np.float64)
    rays_body = np.ascontiguousarray((camera.body_from_camera @ rays_cam.T).astype(np.float32))  # 3×N
    pa = camera.pixel_angle_rad().reshape(-1).astype(np.float64)
    q_pa = (-np.log2(np.maximum(pa, 1e-9)) / (FADE_HI - FADE_LO)).astype(np.float32).reshape(h, w)
    cull = cull_blocks(rays_body.T.reshape(h, w, 3).astype(np.float64))
    pa32 = pa.astype(np.float32)
    for a in (rays_body, q_pa, pa32):
        a.setflags(write=False)
    return _CameraTables(rays_body, q_pa, pa32, float(np.maximum(pa, 1e-9).min()), float(pa.max()),
                         lattice_rays(camera), cull)


class _Textures(NamedTuple):
    """The ground's octaves and the print's (tiles in DN), and the state of the seed's generator after them."""

    octaves: list[Octave]
    print_octaves: list[Octave]
    rng_state: Mapping[str, Any]


@functools.lru_cache(maxsize=_SETUP_CACHE_SIZE)
@disk_cached("textures")
def _textures(seed: int, ground_contrast_dn: float, marker_texture_dn: float) -> _Textures:
    rng = np.random.default_rng(seed)
    tiles = [band_limited_tile(rng) for _ in OCTAVE_TEXEL_M]
    angles = rng.uniform(0.0, 2.0 * math.pi, len(OCTAVE_TEXEL_M))
    offsets = rng.uniform(0.0, TILE_TEXELS, (len(OCTAVE_TEXEL_M), 2))
    # The tiles are stored scaled to DN (σ = ground_contrast_dn; the print's copies σ = marker_texture_dn), so
    # the octave sums accumulate straight into the picture.
    octaves = [
        make_octave(a, off, s_m, _read_only(tile * np.float32(ground_contrast_dn)))
        for a, off, s_m, tile in zip(angles, offsets, OCTAVE_TEXEL_M, tiles, strict=True)
    ]
    # The print texture: the ground's tiles at its finest texel sizes, with their own rotations and offsets (from
    # a generator of their own, so the ground's draws are unchanged), uncorrelated with the ground.
    mrng = np.random.default_rng((seed, _MARKER_TEXTURE_SEED))
    m_angles = mrng.uniform(0.0, 2.0 * math.pi, MARKER_TEXTURE_OCTAVES)
    m_offsets = mrng.uniform(0.0, TILE_TEXELS, (MARKER_TEXTURE_OCTAVES, 2))
    print_octaves = [
        make_octave(a, off, s_m, _read_only(tile * np.float32(marker_texture_dn)))
        for a, off, s_m, tile in zip(m_angles, m_offsets, OCTAVE_TEXEL_M, tiles, strict=False)
    ]
    return _Textures(octaves, print_octaves, rng.bit_generator.state)


def _read_only(a: F32) -> F32:
    a.setflags(write=False)
    return a


def _union(boxes: list[tuple[slice, slice]]) -> tuple[slice, slice]:
    """The bounding box of image boxes (rows, columns)."""
    return (slice(min(b[0].start for b in boxes), max(b[0].stop for b in boxes)),
            slice(min(b[1].start for b in boxes), max(b[1].stop for b in boxes)))


def _opaque_box(box: tuple[slice, slice], opaque: npt.NDArray[np.bool_]) -> Box | None:
    """A box (image rows r0:r1, columns c0:c1) wholly inside a layer's opaque pixels (``opaque`` on the layer's
    ``box``), or None: the bounding box of those pixels shrunk by 10, 20 or 30 % of its size on each side (the
    least that leaves only opaque pixels; a marker's opaque square images as a convex blob, and a 45° one
    holds the middle half of its bounding box) when it is at least 16 × 16 px."""
    x, y, bw, bh = cv2.boundingRect(opaque.view(np.uint8))
    if bw < 20 or bh < 20:
        return None
    for frac in (0.1, 0.2, 0.3):
        dr, dc = int(frac * bh), int(frac * bw)
        r0, r1, c0, c1 = y + dr, y + bh - dr, x + dc, x + bw - dc
        if r1 - r0 >= 16 and c1 - c0 >= 16 and bool(opaque[r0:r1, c0:c1].all()):
            rs, cs = box[0].start or 0, box[1].start or 0
            return rs + r0, rs + r1, cs + c0, cs + c1
    return None


def _group_box(patches: list[MarkerPatch], box: tuple[slice, slice], f: _Frame) -> tuple[slice, slice] | None:
    """The part of image ``box`` that holds every pixel any of ``patches`` keeps as a candidate (its ground
    point within the patch's reach ρ of its centre on both axes, MarkerPatch.layer), or None when there is none:
    the bounding box of the pixels whose ground point lies in the rectangle holding those squares. Each patch's
    own test on it then finds the same pixels as on ``box`` (a superset is kept: the bounds are widened for
    float32 rounding), so the layers are unchanged and computed on a smaller box."""
    on, oe = f.o_ne
    n_lo = e_lo = math.inf
    n_hi = e_hi = -math.inf
    for p in patches:
        tn, te = p.center_ne_m
        rho = p.reach(f.height, math.hypot(on - tn, oe - te))
        n_lo, n_hi = min(n_lo, tn - rho), max(n_hi, tn + rho)
        e_lo, e_hi = min(e_lo, te - rho), max(e_hi, te + rho)
    # Ground point − camera bounds (gn, ge are relative to the camera), widened by a margin far above float32's
    # rounding of the patches' own |g − centre| < ρ tests.
    margin = 1e-3 + 1e-5 * max(abs(n_lo - on), abs(n_hi - on), abs(e_lo - oe), abs(e_hi - oe))
    if kernels.ENABLED:
        r0, r1, c0, c1 = kernels.K_range_rect(f.gn, f.ge, box[0].start, box[0].stop, box[1].start, box[1].stop,
                                              n_lo - on - margin, n_hi - on + margin, e_lo - oe - margin,
                                              e_hi - oe + margin)
        return None if r1 == r0 else (slice(r0, r1), slice(c0, c1))
    gn, ge = f.gn[box], f.ge[box]
    inside = gn >= np.float32(n_lo - on - margin)
    inside &= gn <= np.float32(n_hi - on + margin)
    inside &= ge >= np.float32(e_lo - oe - margin)
    inside &= ge <= np.float32(e_hi - oe + margin)
    x, y, bw, bh = cv2.boundingRect(inside.view(np.uint8))
    if bw == 0:
        return None
    r0, c0 = box[0].start or 0, box[1].start or 0
    return slice(r0 + y, r0 + y + bh), slice(c0 + x, c0 + x + bw)


def _printed_in(earlier: list[MarkerPatch], patch: MarkerPatch, offset: int) -> int | None:
    """The index (``offset`` + position in ``earlier``, a pad's markers so far) of the last marker whose black
    square holds ``patch`` wholly (the marker it is printed in), or None."""
    for k in range(len(earlier) - 1, -1, -1):
        o = earlier[k]
        inner = 0.5 * o.size_m - patch.patch_half_m + 1e-9
        if (abs(o.center_ne_m[0] - patch.center_ne_m[0]) <= inner
                and abs(o.center_ne_m[1] - patch.center_ne_m[1]) <= inner):
            return offset + k
    return None


def scene_for_scenario(scenario: Scenario, default_layout: PadLayout | None = None) -> Scene:
    """The Scene of a scenario: its obstacles and pads. A pad without a layout (a scenario's ``target:``) is
    drawn with ``default_layout``, or, if that is None, as the render settings' single marker (the Scene then
    has no pads: the settings decide)."""
    pads: list[ScenePad] = []
    for p in scenario.pads:
        layout = p.layout or default_layout
        if layout is None:
            return Scene(scenario.target_ned_m, scenario.obstacles)  # only a target: section has no layout
        pads.append(ScenePad(p.position_ned_m, layout))
    return Scene(scenario.target_ned_m, scenario.obstacles, tuple(pads))


def renderer_for_scenario(scenario: Scenario, section: dict[str, Any] | None = None) -> Renderer:
    """A Renderer of a scenario: camera and settings from its ``camera:`` section (or ``section``), the
    pads and obstacles from the scenario. ConfigError (naming the scenario file and key) on a bad section."""
    sec = scenario.camera if section is None else section
    camera = camera_from_section(sec, scenario.source)
    settings = render_settings_from_section(sec, scenario.source)
    return Renderer(camera, scene_for_scenario(scenario), settings)
