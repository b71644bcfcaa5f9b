"""The renderer's landing pads: each pad's ArUco markers (cv2.aruco), printed on the ground as layers over it.

A marker of side ``size_m`` (the black square, ArUco's convention) is axis-aligned: marker image right = east,
image down = south, so a level camera at yaw 0 with the default mounting sees it upright. A white quiet zone
one cell wide surrounds it; cells and quiet zone are printed at ``marker_black_dn``/``marker_white_dn``. It is
sampled from a mip pyramid (one atlas image) with trilinear blending by footprint (continuous in the pose), and
blended over what is under it by the exact box coverage of the pixel's footprint, so its edges antialias. The
print has a fine texture (``marker_texture_dn``): the ground's tiles at the three finest texel sizes, own
rotations and offsets, fixed to the pad, faded by footprint like the ground. A pad's markers are drawn in its
layout's order, so a marker nested in another's white cells is printed over them.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import cv2
import numpy as np
import numpy.typing as npt

from sitl_mock import render_kernels as kernels
from sitl_mock.render_ground import F32, FADE_HI, FADE_LO, GroundTexture, Octave, absdiff, affine
from sitl_mock.setup_cache import disk_cached

Layer = tuple[tuple[slice, slice], "npt.NDArray[np.float32]", "npt.NDArray[np.float32]"]
"""A layer over the image: its box (rows, columns), α·luminance and 1 − α on it."""

MARKER_CELL_TEXELS = 64  # texels per marker cell at pyramid level 0


class MarkerPyramid(NamedTuple):
    """A marker's print, pose- and size-independent: its mip levels and their atlas (see marker_pyramid)."""

    levels: list[F32]
    atlas: _Atlas
    cells: int  # the marker's side in cells: its bits plus the black border


@functools.lru_cache(maxsize=64)
@disk_cached("marker_print")
def cached_marker_print(dictionary: str, marker_id: int, black_dn: float, white_dn: float) -> MarkerPyramid:
    """marker_print, computed once per process for each marker and ink (a sweep's renderers share the prints;
    the arrays are read-only)."""
    pyramid = marker_print(dictionary, marker_id, black_dn, white_dn)
    for a in (*pyramid.levels, pyramid.atlas.image):
        a.setflags(write=False)
    return pyramid


def marker_print(dictionary: str, marker_id: int, black_dn: float, white_dn: float) -> MarkerPyramid:
    """The pyramid and atlas of one marker of a cv2.aruco dictionary, printed with this ink and paper."""
    levels = marker_pyramid(dictionary, marker_id, black_dn, white_dn)
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    return MarkerPyramid(levels, marker_atlas(levels, white_dn), int(d.markerSize) + 2)


class MarkerPatch:
    """One printed marker on the ground: where it is, how large, and how it is drawn as a layer.

    ``center_ne_m``: the marker's centre (north, east; m); ``pad_center_ne_m``: its pad's centre, the origin of
    the print texture (``print_texture`` with ``print_octaves``; None: flat cells); ``pa_max``: the camera's
    largest pixel angle (rad), which bounds footprints (see reach); ``parent``: the index, among the
    renderer's patches, of the marker this one is printed in (None: printed on the ground), within whose
    layer's box it is computed."""

    def __init__(self, pyramid: MarkerPyramid, size_m: float, center_ne_m: tuple[float, float],
                 pad_center_ne_m: tuple[float, float], white_dn: float, pa_max: float,
                 print_texture: GroundTexture | None, print_octaves: list[Octave], parent: int | None = None,
                 packed: tuple[F32, F32] | None = None) -> None:
        self.parent = parent
        self.levels = pyramid.levels
        self.atlas = pyramid.atlas
        self.size_m = size_m
        self.center_ne_m = center_ne_m
        self.pad_center_ne_m = pad_center_ne_m
        self.white_dn = white_dn
        self.pa_max = pa_max
        self.print_texture = print_texture
        self.print_octaves = print_octaves
        self.texel_m = size_m / (pyramid.cells * MARKER_CELL_TEXELS)
        self.patch_half_m = float(self.levels[0].shape[0]) * self.texel_m / 2.0  # incl. quiet zone
        # The marker is not drawn where a pixel's footprint is more than 16 patches wide (its coverage α is then
        # < 1/256, < 0.4 DN): that keeps the box it is computed on small.
        self.max_footprint_m = 32.0 * self.patch_half_m
        # The compiled layer's pyramid, packed (render_kernels.marker_layer; None: the reference code draws).
        # ``packed``: the same, given (the renderer passes cached_packed_levels of this print and ink).
        self._packed = (packed if packed is not None else kernels.pack_levels(pyramid.levels, white_dn)) \
            if kernels.ENABLED else None
        self._layer_params: npt.NDArray[np.float64] | None = None  # marker_layer's constants (render_kernels)
        if kernels.ENABLED:
            self._layer_params = np.array([self.patch_half_m, FADE_HI - FADE_LO, 1.0 / self.texel_m,
                                           math.log2(self.texel_m), 2.0 * self.patch_half_m / self.max_footprint_m])
            self._layer_params.setflags(write=False)

    def covers_frame(
        self, gn: F32, ge: F32, q: F32, ground: npt.NDArray[np.bool_], o_ne: tuple[float, float]
    ) -> bool:
        """Whether every pixel's footprint lies wholly inside the marker's patch (its alpha is 1 everywhere)."""
        if not ground.all():
            return False
        tn, te = self.center_ne_m
        half_fp = 0.5 * math.exp2(-(FADE_HI - FADE_LO) * float(q.min()))
        reach = self.patch_half_m - half_fp
        dn, de = o_ne[0] - tn, o_ne[1] - te
        n_lo, n_hi, _, _ = cv2.minMaxLoc(gn)
        e_lo, e_hi, _, _ = cv2.minMaxLoc(ge)
        return bool(max(abs(n_lo + dn), abs(n_hi + dn)) < reach and max(abs(e_lo + de), abs(e_hi + de)) < reach)

    def layer_within(self, box: tuple[slice, slice], gn: F32, ge: F32, q: F32, ground: npt.NDArray[np.bool_],
                     o_ne: tuple[float, float], height: float) -> Layer | None:
        """``layer`` computed on an image box only: for a marker nested in another, whose layer's box holds
        every pixel whose footprint reaches the outer patch, hence the inner one (the box comes back in image
        coordinates)."""
        out = self.layer(gn[box], ge[box], q[box], ground[box], o_ne, height)
        if out is None:
            return None
        (rows, cols), lum, keep = out
        r0, c0 = box[0].start, box[1].start
        return (slice(rows.start + r0, rows.stop + r0), slice(cols.start + c0, cols.stop + c0)), lum, keep

    def layer(
        self,
        gn: F32,
        ge: F32,
        q: F32,
        ground: npt.NDArray[np.bool_],
        o_ne: tuple[float, float],
        height: float,
    ) -> Layer | None:
        """The marker patch as a layer: its box in the image, α·luminance and 1 − α there (None: not in view).
        The print texture is not in it: it is the same for every marker of a pad and is added once per pad
        (print_texture_layer).

        Computed on a box holding every pixel whose footprint box reaches the patch (the pixels whose ground
        point lies within reach() of the marker centre on both axes; where that bound is no tighter than the
        largest footprint drawn, the bounding box of the pixels that pass the exact test); α is exactly 0 on
        the rest of the box, which therefore keeps its pixels exactly (see blend).
        """
        tn, te = self.center_ne_m
        half = self.patch_half_m
        dn, de = o_ne[0] - tn, o_ne[1] - te
        ramp = FADE_HI - FADE_LO
        # Candidates: the footprint box (side fp = 2^(−ramp·q)) overlaps the patch on both axes, and is not too
        # large to draw the marker at all. First the box of the pixels whose ground point is within ρ of the
        # target (cheap comparisons), then, only if ρ is no tighter than the largest reach, the exact test on it.
        reach_max = half + 0.5 * self.max_footprint_m
        rho = self.reach(height, math.hypot(dn, de))
        abs_n = absdiff(gn, -dn)  # |ground point − target|, north (m)
        abs_e = absdiff(ge, -de)  # and east
        near = np.asarray(cv2.max(abs_n, abs_e), np.float32) < np.float32(rho)
        x0, y0, bw, bh = cv2.boundingRect(near.view(np.uint8))
        if bw == 0:
            return None
        b0 = (slice(y0, y0 + bh), slice(x0, x0 + bw))
        fp0 = np.exp2(q[b0] * np.float32(-ramp))  # footprint (m)
        reach0 = affine(fp0, fp0, 0.5, 0.0, half)  # half + fp/2: how far from the centre a footprint box reaches
        abs_n0, abs_e0 = abs_n[b0], abs_e[b0]
        sub = (slice(0, bh), slice(0, bw))  # the layer's box within the first one
        if rho >= reach_max:  # no tighter bound: the exact test shrinks the box
            inside = abs_n0 < reach0
            inside &= abs_e0 < reach0
            inside &= ground[b0]
            inside &= fp0 < np.float32(self.max_footprint_m)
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
        cv2.threshold(lim, 2.0 * half / self.max_footprint_m, 0.0, cv2.THRESH_TOZERO, dst=lim)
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
        lum = self.luminance(gnb, geb, qb, dn, de)
        lum *= alpha
        np.subtract(np.float32(1.0), alpha, out=alpha)
        return box, lum, alpha

    def box_compiled(self, box: tuple[slice, slice], gn: F32, ge: F32, inv_fp: F32, ground: npt.NDArray[np.bool_],
                     o_ne: tuple[float, float], height: float) -> tuple[slice, slice] | None:
        """The box ``layer_within`` would compute the layer on (None: not in view), by the compiled kernels
        (render_kernels; only when kernels.ENABLED): the same tests, one pass each. ``gn``, ``ge``, ``inv_fp``
        (1/footprint, 1/m), ``ground`` are the whole image's; the box comes back in image coordinates."""
        tn, te = self.center_ne_m
        half = self.patch_half_m
        dn, de = o_ne[0] - tn, o_ne[1] - te
        reach_max = half + 0.5 * self.max_footprint_m
        rho = self.reach(height, math.hypot(dn, de))
        r0, r1, c0, c1 = kernels.K_near_rect(gn, ge, box[0].start, box[0].stop, box[1].start, box[1].stop, dn, de,
                                             rho)
        if r1 == r0:
            return None
        if rho >= reach_max:  # no tighter bound: the exact test shrinks the box
            r0, r1, c0, c1 = kernels.K_exact_rect(gn, ge, inv_fp, ground, r0, r1, c0, c1, dn, de, half,
                                                  self.max_footprint_m)
            if r1 == r0:
                return None
        return slice(r0, r1), slice(c0, c1)

    def layer_compiled(self, box: tuple[slice, slice], gn: F32, ge: F32, q: F32, inv_fp: F32,
                       o_ne: tuple[float, float], hidden: npt.NDArray[np.uint8], lum: F32 | None = None,
                       keep: F32 | None = None) -> Layer:
        """The layer on ``box`` (from box_compiled) in one compiled pass: α and the luminance as ``layer``
        computes them, but for rounding. Pixels marked in ``hidden`` (under an opaque marker drawn later) are left
        as they are (α = 0: what they would get is multiplied by 0); this layer's opaque pixels are marked.
        ``lum``, ``keep``: where to write α·luminance and 1 − α (box-shaped, C-contiguous, distinct; default
        fresh arrays)."""
        assert self._packed is not None and self._layer_params is not None
        tn, te = self.center_ne_m
        half = self.patch_half_m
        dn, de = o_ne[0] - tn, o_ne[1] - te
        flat, table = self._packed
        inv_texel = 1.0 / self.texel_m
        r0, r1, c0, c1 = box[0].start, box[0].stop, box[1].start, box[1].stop
        if lum is None:
            lum = np.empty((r1 - r0, c1 - c0), np.float32)
        if keep is None:
            keep = np.empty((r1 - r0, c1 - c0), np.float32)
        kernels.K_marker_layer(gn, ge, q, inv_fp, r0, r1, c0, c1, dn, de, (de + half) * inv_texel - 0.5,
                               (half - dn) * inv_texel - 0.5, self._layer_params, flat, table, hidden, lum, keep)
        return box, lum, keep

    def reach(self, height: float, r_target: float) -> float:
        """A bound ρ (m): every pixel whose footprint box reaches the patch has its ground point within ρ of the
        target on both axes (``r_target``: the target's horizontal distance from the camera's nadir, m).

        A ground point within m of the target on both axes is within r_target + √2·m of the nadir, so its
        pixel's footprint (pa·(h² + r²)/h for a ray at horizontal distance r) is at most F(m) =
        pa_max·(h² + (r_target + √2·m)²)/h; a pixel reaching the patch has m < half + min(fp, fp_max)/2. So
        where F(m) ≤ 2·(m − half) on all of [ρ, half + fp_max/2] no pixel with m ≥ ρ reaches it: ρ is the
        smaller root of that quadratic when its larger root lies beyond half + fp_max/2. Otherwise (low over
        the ground, grazing rays with huge footprints can reach the patch) half + fp_max/2 itself.
        """
        half = self.patch_half_m
        reach_max = half + 0.5 * self.max_footprint_m
        if height <= 0.0:
            return reach_max
        pa = self.pa_max * 1.001  # margin for the float32 footprints the renderer computes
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

    def luminance(self, gn: F32, ge: F32, q: F32, dn: float, de: float) -> F32:
        """The print's pyramid sampled trilinearly by footprint at ground points (gn, ge) + (dn, de) (m, relative
        to the target), with q as in render: level = log2(footprint / texel), clipped to the pyramid."""
        half = self.patch_half_m
        inv_texel = 1.0 / self.texel_m
        n_levels = len(self.levels)
        level = affine(q, q, -(FADE_HI - FADE_LO), 0.0, -math.log2(self.texel_m))
        np.clip(level, 0.0, n_levels - 1.0, out=level)
        lv_min, lv_max, _, _ = cv2.minMaxLoc(level)
        lo_lv, hi_lv = math.floor(lv_min), math.ceil(lv_max)
        # Level-0 texel coordinates: column east from the patch's west edge, row south from its north edge (the
        # texel centres at integers, so the edges at −0.5).
        col_shift = (de + half) * inv_texel - 0.5
        row_shift = (half - dn) * inv_texel - 0.5
        if hi_lv > lo_lv + 1:
            return self.sample_atlas(level, ge, gn, col_shift, row_shift)
        lum = self.sample_level(lo_lv, ge, gn, col_shift, row_shift)
        if hi_lv == lo_lv + 1:
            frac = level - np.float32(lo_lv)
            upper = self.sample_level(hi_lv, ge, gn, col_shift, row_shift)
            upper -= lum
            cv2.accumulateProduct(frac, upper, lum)
        return lum

    def sample_atlas(self, level: F32, ge: F32, gn: F32, col_shift: float, row_shift: float) -> F32:
        """Trilinear samples of the pyramid at fractional ``level``: two remaps of the atlas whatever the spread of
        levels (a fisheye near touchdown spans all of them), lv = ⌊level⌋ (at most n − 2) and lv + 1, blended by
        the fraction. Level-0 coordinates are col = ge/texel + col_shift, row = −gn/texel + row_shift.

        In the atlas (see marker_atlas) level L's coordinates are (col − X)·2^−L + X + P and row·2^−L + P once
        col and row are clamped to the margin: one multiply-add per axis and level, where each level's padding
        reads white exactly where clamping to its border would.
        """
        at = self.atlas
        inv_texel = 1.0 / self.texel_m
        lo, hi = -at.margin, self.levels[0].shape[0] + at.margin
        colx = affine(ge, ge, inv_texel, 0.0, col_shift - at.fix_x)  # col − X
        np.clip(colx, lo - at.fix_x, hi - at.fix_x, out=colx)
        row = affine(gn, gn, -inv_texel, 0.0, row_shift)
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
        white = self.white_dn
        lum = np.asarray(cv2.remap(at.image, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                   borderValue=white), np.float32)
        # Level lv + 1: half the scale about the same fixed point, x' = (x + ox)/2, y' = (y + oy)/2.
        x = affine(x, x, 0.5, 0.0, 0.5 * ox)
        y = affine(y, y, 0.5, 0.0, 0.5 * oy)
        upper = np.asarray(cv2.remap(at.image, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                     borderValue=white), np.float32)
        upper -= lum
        cv2.accumulateProduct(frac, upper, lum)
        return lum

    def sample_level(self, level: int, ge: F32, gn: F32, col_shift: float, row_shift: float) -> F32:
        """Bilinear samples of one pyramid level (white outside it) at level-0 coordinates col = ge/texel +
        col_shift, row = −gn/texel + row_shift."""
        # cv2.pyrDown centres its output pixel i on input pixel 2i (a 5-tap kernel over 2i−2 … 2i+2), so level
        # L's pixel i sits on level-0 pixel 2^L·i: the level-L coordinate of level-0 coordinate c is c·2^−L.
        scale = 0.5**level / self.texel_m
        mx = affine(ge, ge, scale, 0.0, col_shift * 0.5**level)
        my = affine(gn, gn, -scale, 0.0, row_shift * 0.5**level)
        out = cv2.remap(
            self.levels[level],
            mx,
            my,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=self.white_dn,
        )
        return np.asarray(out, np.float32)


@functools.lru_cache(maxsize=64)
@disk_cached("packed_levels")
def cached_packed_levels(dictionary: str, marker_id: int, black_dn: float, white_dn: float) -> tuple[F32, F32]:
    """The compiled layer's packing (render_kernels.pack_levels) of cached_marker_print's pyramid for this marker
    and ink, once per process and kept in the set-up cache (the packing is ≈ 1.3 ms a marker)."""
    return kernels.pack_levels(cached_marker_print(dictionary, marker_id, black_dn, white_dn).levels, white_dn)


def print_texture_layer(patch: MarkerPatch, box: tuple[slice, slice], gn: F32, ge: F32, q: F32,
                        o_ne: tuple[float, float], height: float) -> F32 | None:
    """The print texture of ``patch``'s pad (DN about 0, fixed to the pad: origin its centre, continuous across
    its markers) on an image box (None: the print is flat, or no pixel of the box has a footprint fine enough
    for any of its octaves to count: above ~2 m with the fisheye)."""
    if patch.print_texture is None:
        return None
    if cv2.minMaxLoc(q[box])[1] + max((o.beta for o in patch.print_octaves), default=-math.inf) <= 0.0:
        return None  # every weight clip(beta + q, 0, 1) is 0: adding the texture would add zeros
    pn, pe = patch.pad_center_ne_m
    tex = np.zeros(q[box].shape, np.float32)
    patch.print_texture.add_octaves(tex, gn[box], ge[box], q[box], patch.print_octaves,
                                    (o_ne[0] - pn, o_ne[1] - pe), height, None)
    return tex


def blend_pad(img: F32, layers: list[Layer], box: tuple[slice, slice], texture: F32 | None) -> None:
    """A pad's layers (in drawing order, all within ``box``) blended over img, then its print texture added
    where the pad is seen. Layer k's print is seen with weight α_k·Π_(j>k)(1 − α_j), which sums to
    1 − Π_k (1 − α_k): the texture is added once with that weight instead of to each layer's luminance
    (the same picture, but for float rounding)."""
    for layer in layers:
        blend(img, layer)
    if texture is None:
        return
    r0, c0 = box[0].start, box[1].start
    keep = np.ones(texture.shape, np.float32)
    for (rows, cols), _, one_minus_alpha in layers:
        keep[rows.start - r0 : rows.stop - r0, cols.start - c0 : cols.stop - c0] *= one_minus_alpha
    np.subtract(np.float32(1.0), keep, out=keep)  # 1 − Π(1 − α): exactly 0 where no marker is seen
    keep *= texture
    img[box] += keep


def blend(img: F32, layer: Layer) -> None:
    """img = α·lum + (1 − α)·img on the layer's box, in place: not img + α·(lum − img), so that it is exact
    where α is 0 or 1 (the ground under an opaque marker does not matter; the rest of the box is kept)."""
    box, lum_alpha, one_minus_alpha = layer
    view = img[box]
    view *= one_minus_alpha
    view += lum_alpha


def marker_pyramid(dictionary: str, marker_id: int, black_dn: float, white_dn: float) -> list[F32]:
    """A mip pyramid (level 0 first, float32 DN) of the marker with its one-cell white quiet zone, black cells at
    ``black_dn`` and white ones at ``white_dn`` (a print's ink and paper: room for the texture on both)."""
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    cells = int(d.markerSize) + 2
    side = cells * MARKER_CELL_TEXELS
    marker = cv2.aruco.generateImageMarker(d, marker_id, side).astype(np.float32)
    marker = black_dn + marker * np.float32((white_dn - black_dn) / 255.0)
    q = MARKER_CELL_TEXELS
    level = cv2.copyMakeBorder(marker, q, q, q, q, cv2.BORDER_CONSTANT, value=white_dn)
    levels: list[F32] = [np.asarray(level, np.float32)]
    while min(levels[-1].shape) > 4:
        # Reflection at the border repeats the white quiet zone: what a larger white surround would give.
        levels.append(np.asarray(cv2.pyrDown(levels[-1], borderType=cv2.BORDER_REFLECT), np.float32))
    return levels


class _Atlas(NamedTuple):
    """The pyramid's levels in one image (see marker_atlas) and what addresses them."""

    image: F32
    fix_x: float  # X: level L's texel (0, 0) sits at atlas (X·(1 − 2^−L) + P, P)
    pad: float  # P
    margin: float  # C: level-0 coordinates are clamped to [−C, size₀ + C]
    lut_base: F32  # cv2.LUT table by ⌊level⌋: lv = min(⌊level⌋, n − 2) as a float
    lut_scale: F32  # and 2^−lv


def marker_atlas(levels: list[F32], white_dn: float) -> _Atlas:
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
