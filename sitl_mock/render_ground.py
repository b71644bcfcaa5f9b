"""The renderer's ground: a sum of octaves of band-limited, tileable noise, faded by each pixel's footprint
(see sitl_mock/render.py's docstring and docs/camera.md, "Ground"). Also the texture primitives the pad's print
texture shares (octaves, tiles, their sampling)."""

from __future__ import annotations

import math
from typing import Any, NamedTuple, cast

import cv2
import numpy as np
import numpy.typing as npt

from sitl_mock import render_kernels as kernels
from sitl_mock.camera_model import CameraModel

F32 = npt.NDArray[np.float32]
Box = tuple[int, int, int, int]  # rows r0:r1, columns c0:c1


class Octave(NamedTuple):
    """A texture octave: texel = A·(ground point + origin) + offset, weight clip(beta + q, 0, 1), from ``tile``.

    Python floats, so that the per-frame bookkeeping (the origin's shift, the boxes' texel extents) is scalar
    arithmetic rather than small numpy calls."""

    a: tuple[float, float, float, float]  # A, row-major: ground (north, east; m) → tile texels (x, y)
    off: tuple[float, float]  # texel offset (x, y)
    beta: float  # weight offset (see _octave_beta)
    tile: F32


TILE_TEXELS = 256
OCTAVE_TEXEL_M = (0.001, 0.004, 0.016, 0.064, 0.256, 1.024, 4.096)
"""Texel size of each ground octave (m); features span 4–16 texels, so 4 mm … 64 m."""
FADE_LO, FADE_HI = -0.5, 1.5  # log2(pixels per texel) where an octave's weight is 0 and 1
_DECIMATE = True  # evaluate octaves that are smooth over every pixel on a coarse lattice (tests switch it off)
_LATTICE_STEP = 4  # px between lattice points
_SMOOTH_WEIGHT = 2.5  # weight-ramp value (1 = full) from which an octave is smooth enough: ≥ 2^4.5 px per texel
MIN_RAY_DOWN = 1e-4  # a ray with a smaller downward component is treated as parallel to the ground

def make_octave(angle_rad: float, offset: npt.NDArray[np.float64], texel_m: float, tile: F32) -> Octave:
    a = _octave_matrix(angle_rad, texel_m)
    return Octave((float(a[0, 0]), float(a[0, 1]), float(a[1, 0]), float(a[1, 1])),
                  (float(offset[0]), float(offset[1])), _octave_beta(texel_m), tile)


class LatticeRays(NamedTuple):
    """The coarse lattice's points' body-frame rays (3×n) and its shape (rows, columns)."""

    rays_body: F32
    shape: tuple[int, int]


def lattice_rays(camera: CameraModel) -> LatticeRays:
    """The coarse lattice smooth octaves are evaluated on: points every _LATTICE_STEP px, reaching one step
    beyond the image so upsampling never extrapolates (see GroundTexture.add_octaves)."""
    h, w = camera.image_height, camera.image_width
    st = _LATTICE_STEP
    lx = (st - 1) / 2.0 + st * np.arange(-1, -(-w // st) + 1)
    ly = (st - 1) / 2.0 + st * np.arange(-1, -(-h // st) + 1)
    gx, gy = np.meshgrid(lx, ly)
    lrays = camera.unproject(np.column_stack([gx.ravel(), gy.ravel()]))
    rays = np.ascontiguousarray((camera.body_from_camera @ lrays.T).astype(np.float32))
    rays.setflags(write=False)
    return LatticeRays(rays, (int(gx.shape[0]), int(gx.shape[1])))


class GroundTexture:
    """The ground's octaves (tiles in DN) and the coarse lattice smooth octaves are evaluated on; pose-independent,
    built once per Renderer. ``add_octaves`` also serves the pad's print texture (its own octaves)."""

    def __init__(self, camera: CameraModel, octaves: list[Octave], mean_dn: float, pa_min: float,
                 lattice: LatticeRays | None = None) -> None:
        self.octaves = octaves
        self.mean_dn = mean_dn
        self._pa_min = pa_min
        # The footprint from which on every ground octave's weight is 0 (see Renderer.render).
        self._dead_footprint_m = OCTAVE_TEXEL_M[-1] * 2.0**-FADE_LO
        # The coarse lattice for octaves that are smooth over every pixel (see add_octaves).
        lat = lattice if lattice is not None else lattice_rays(camera)
        self._lattice_shape = lat.shape
        self._lattice_rays_body = lat.rays_body

    def dead_dz(self, height: float) -> float:
        """The ray's downward component below which every pixel's footprint exceeds the largest one any octave
        counts at."""
        return math.sqrt(height * self._pa_min / self._dead_footprint_m)

    def ground(self, gn: F32, ge: F32, q: F32, q_seen: F32, ground: npt.NDArray[np.bool_],
               o_ne: tuple[float, float], r_nb: F32, height: float, hole: Box | None = None) -> F32:
        """The ground's luminance (DN) on the whole image (see add_octaves for the arguments)."""
        acc = np.full(q.shape, np.float32(self.mean_dn), np.float32)
        if ground.any():
            self.add_octaves(acc, gn, ge, q, self.octaves, o_ne, height, r_nb, q_seen, hole)
        return acc

    def add_octaves(
        self,
        acc: F32,
        gn: F32,
        ge: F32,
        q: F32,
        octaves: list[Octave],
        origin_ne: tuple[float, float],
        height: float,
        r_nb: F32 | None,
        q_seen: F32 | None = None,
        hole: Box | None = None,
    ) -> None:
        """acc += Σ_k clip(beta_k + q, 0, 1) · tile_k(A_k (g + origin) + offset_k) (the tiles are in DN).

        ``gn``, ``ge`` hold each pixel's ground point g (north, east; m) relative to the camera, which sits at
        ``origin_ne`` in the texture's frame (the camera's position for the ground, its position relative to the
        target for the marker): the texture is a function of g + origin only. Each octave is computed on the
        bounding box of the pixels where its weight is > 0 (fine octaves: around the nadir, where the footprint
        is smallest) and skipped when that box is empty. ``height`` is the camera's (m); ``r_nb`` (NED from body)
        allows the coarse lattice for an octave that is smooth on every pixel of a whole frame (the ground; None
        for a part of one). ``q_seen`` (default q) is q with −∞ where the result will not be seen (under an
        opaque marker): the boxes are found from it. ``hole`` (rows r0:r1, columns c0:c1) is a box where
        q_seen is −∞ on every pixel (inside an opaque marker, near touchdown most of the view): an octave's box
        is then cut into the up to four boxes around it, so those pixels are not computed at all.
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
        for k, octave in enumerate(octaves):
            if not has[k]:
                continue
            (a00, a01, a10, a11), (o0, o1), beta, tile = octave
            r0, r1, c0, c1 = int(r0s[k]), int(r1s[k]), int(c0s[k]), int(c1s[k])
            whole_box = r1 - r0 == h and c1 - c0 == w
            if r_nb is not None and _DECIMATE and whole_box and cv2.minMaxLoc(q)[0] + beta >= _SMOOTH_WEIGHT:
                # At least ~22 px per texel on every pixel, so the tile's shortest wavelengths (2.8 texels, the
                # band's shoulder) span ≥ 60 px: bilinear interpolation from a lattice every 4 px is then within
                # ~0.5 % of the octave's amplitude (measured: < 1 DN after rounding, mean < 0.01 DN), at 1/16 of
                # the cost.
                if g_lat is None:
                    g_lat = self.lattice_ground(r_nb, height)
                    coarse = np.zeros(g_lat[0].shape, np.float32)
                assert coarse is not None
                ln, le = g_lat
                sx = (a00 * on + a01 * oe + o0) % TILE_TEXELS
                sy = (a10 * on + a11 * oe + o1) % TILE_TEXELS
                coarse += sample_tile(tile, affine(ln, le, a00, a01, sx), affine(ln, le, a10, a11, sy))
                continue
            boxes = [(r0, r1, c0, c1)] if hole is None else _around((r0, r1, c0, c1), hole)
            for br0, br1, bc0, bc1 in boxes:
                self._add_octave_box(acc, gn, ge, q, octave, (on, oe), height, whole, br0, br1, bc0, bc1)
        if coarse is not None:
            # Bilinear upsampling by exactly _LATTICE_STEP: cv2.resize puts output pixel X on lattice coordinate
            # (X + 0.5)/step − 0.5, which is image pixel X − step (the lattice starts one step before the image).
            st = _LATTICE_STEP
            hl, wl = coarse.shape
            up = cv2.resize(coarse, (wl * st, hl * st), interpolation=cv2.INTER_LINEAR)
            acc += up[st : st + h, st : st + w]

    def add_octaves_compiled(self, acc: F32, acc_origin: tuple[int, int], gn: F32, ge: F32, q: F32,
                             hidden: npt.NDArray[np.uint8], box: Box, octaves: list[Octave],
                             origin_ne: tuple[float, float], height: float, r_nb: F32 | None) -> None:
        """add_octaves by the compiled kernels (render_kernels.octave_boxes and octaves; only when
        kernels.ENABLED), on ``box`` (rows r0:r1, columns c0:c1) of the whole image's ``gn``, ``ge``, ``q``:
        ``acc`` holds that box (its pixel (0, 0) is image pixel ``acc_origin``); ``hidden`` marks the pixels
        under an opaque marker (add_octaves's q_seen = −∞), whose ground is not computed. The same sums, octave by
        octave in the same order, with the same coarse lattice for the smooth ones (``r_nb`` given and ``box`` the
        whole image)."""
        tables = octave_tables(octaves)
        n = len(octaves)
        r0, r1, c0, c1 = box
        boxes = np.empty((n, 4), np.int64)
        kernels.K_octave_boxes(q, hidden, r0, r1, c0, c1, tables.neg_betas, boxes)
        box_list = boxes.tolist()
        q_min: float | None = None  # min q over the image, where an octave's box is the whole image
        maps = tables.maps.copy()
        on, oe = origin_ne
        h, w = q.shape
        whole = r1 - r0 == h and c1 - c0 == w
        coarse: F32 | None = None
        g_lat: tuple[F32, F32] | None = None
        for k, ((a00, a01, a10, a11), (o0, o1), beta, tile) in enumerate(octaves):
            br0, br1, bc0, bc1 = box_list[k]
            if br1 == br0:
                continue
            sx = (a00 * on + a01 * oe + o0) % TILE_TEXELS
            sy = (a10 * on + a11 * oe + o1) % TILE_TEXELS
            lattice = False
            if r_nb is not None and _DECIMATE and whole and br1 - br0 == h and bc1 - bc0 == w:
                if q_min is None:
                    q_min = cv2.minMaxLoc(q)[0]
                lattice = q_min + beta >= _SMOOTH_WEIGHT
            if lattice and r_nb is not None:
                # The coarse lattice, as add_octaves: this octave is left out of the kernel's pass.
                if g_lat is None:
                    g_lat = self.lattice_ground(r_nb, height)
                    coarse = np.zeros(g_lat[0].shape, np.float32)
                assert coarse is not None
                ln, le = g_lat
                coarse += sample_tile(tile, affine(ln, le, a00, a01, sx), affine(ln, le, a10, a11, sy))
                boxes[k] = (r0, r0, c0, c0)
                continue
            maps[k, 4], maps[k, 5] = sx, sy
        kernels.K_octaves(acc, acc_origin[0], acc_origin[1], gn, ge, q, hidden, boxes, maps, tables.tiles)
        if coarse is not None:
            st = _LATTICE_STEP
            hl, wl = coarse.shape
            up = cv2.resize(coarse, (wl * st, hl * st), interpolation=cv2.INTER_LINEAR)
            acc += up[st : st + h, st : st + w]

    def _add_octave_box(self, acc: F32, gn: F32, ge: F32, q: F32, octave: Octave, origin_ne: tuple[float, float],
                        height: float, whole: tuple[float, float, float, float], r0: int, r1: int, c0: int,
                        c1: int) -> None:
        """acc += one octave's weighted samples on the box [r0:r1, c0:c1] (``whole``: the ground extent of the
        whole array, min/max north and east)."""
        (a00, a01, a10, a11), (o0, o1), beta, tile = octave
        on, oe = origin_ne
        h, w = q.shape
        # The origin's texel coordinates, folded into the tile period.
        sx = (a00 * on + a01 * oe + o0) % TILE_TEXELS
        sy = (a10 * on + a11 * oe + o1) % TILE_TEXELS
        whole_box = r1 - r0 == h and c1 - c0 == w
        qb = q if whole_box else q[r0:r1, c0:c1]
        qb_min = cv2.minMaxLoc(qb)[0]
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
                reach = self.weighted_radius(height, beta)
                ext = (max(ext[0], -reach), min(ext[1], reach), max(ext[2], -reach), min(ext[3], reach))
            x_lo, x_hi = affine_range(a00, a01, sx, ext)
            y_lo, y_hi = affine_range(a10, a11, sy, ext)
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
        mx, my = affine(gnb, geb, a00, a01, sx), affine(gnb, geb, a10, a11, sy)
        if limits is not None:
            np.clip(mx, limits[0], limits[1], out=mx)
            np.clip(my, limits[2], limits[3], out=my)
        sample = sample_tile(tile, mx, my, fold)
        accb = acc if whole_box else acc[r0:r1, c0:c1]  # a view: cv2's accumulate functions write into it
        if qb_min + beta >= 1.0:
            cv2.accumulate(sample, accb)  # full weight over the whole box
        else:
            wgt = qb + np.float32(beta)
            np.clip(wgt, 0.0, 1.0, out=wgt)
            cv2.accumulateProduct(wgt, sample, accb)

    def weighted_radius(self, height: float, beta: float) -> float:
        """The horizontal distance (m) from the camera within which lies the ground point of every pixel whose
        weight clip(beta + q, 0, 1) is > 0: there the footprint h·pa/dz² is below 2^(ramp·beta), so dz² >
        h·pa_min/2^(ramp·beta) and the distance h·√(1/dz² − 1) is below the bound (with a margin for float32);
        +∞ if every ray qualifies."""
        fp_max = 2.0 ** ((FADE_HI - FADE_LO) * beta)
        if height <= 0.0:
            return 0.0  # no pixel sees the ground
        inv_dz2 = fp_max / (height * self._pa_min)
        return math.inf if inv_dz2 >= 1e12 else 1.01 * height * math.sqrt(max(inv_dz2 - 1.0, 0.0)) + 1e-6

    def lattice_ground(self, r_nb: F32, height: float) -> tuple[F32, F32]:
        """Ground point − camera (north, east; m) at the lattice points (two h×w arrays), for a pose whose lattice
        rays all hit the ground (the caller only uses it when every pixel's weight says so)."""
        d = r_nb @ self._lattice_rays_body
        t = np.float32(height) / np.maximum(d[2], np.float32(MIN_RAY_DOWN))
        hl, wl = self._lattice_shape
        return (d[0] * t).reshape(hl, wl), (d[1] * t).reshape(hl, wl)


class OctaveTables(NamedTuple):
    """A list of octaves as the compiled octaves() reads them: −beta (float32, as add_octaves compares), per
    octave a00, a01, a10, a11, 0, 0, beta (the zeros: the frame's sx, sy) and the tiles cut to what a folded
    coordinate reads (k × 258 × 258). Read-only."""

    neg_betas: F32
    maps: npt.NDArray[np.float64]
    tiles: F32


_TABLES: dict[int, tuple[list[Octave], OctaveTables]] = {}


def octave_tables(octaves: list[Octave]) -> OctaveTables:
    """The compiled kernels' tables of an octave list, built once per list (keyed by identity: the lists are the
    renderer's cached ones, at most a few; the entry holds the list, so its id is not reused)."""
    hit = _TABLES.get(id(octaves))
    if hit is None:
        if len(_TABLES) >= 64:
            _TABLES.clear()
        side = kernels.OCTAVE_TILE_SIDE
        if len(octaves) * side * side >= 2**24:
            raise ValueError(f"{len(octaves)} octaves are too many for float32 texel indices (< 2^24 texels)")
        tiles = np.zeros((len(octaves), side, side), np.float32)
        for k, o in enumerate(octaves):
            tiles[k] = o.tile[:side, :side]
        neg_betas = np.array([-o.beta for o in octaves], np.float32)
        maps = np.array([(*o.a, 0.0, 0.0, o.beta) for o in octaves], np.float64).reshape(len(octaves), 7)
        for a in (tiles, neg_betas, maps):
            a.setflags(write=False)
        hit = _TABLES[id(octaves)] = (octaves, OctaveTables(neg_betas, maps, tiles))
    return hit[1]


def _around(box: Box, hole: Box) -> list[Box]:
    """``box`` less ``hole``: the bands above and below the hole and the parts left and right of it (empty ones
    dropped); ``box`` itself when the hole covers less than a quarter of it (the cut's extra calls would cost
    more than the pixels it spares)."""
    r0, r1, c0, c1 = box
    hr0, hr1, hc0, hc1 = max(r0, hole[0]), min(r1, hole[1]), max(c0, hole[2]), min(c1, hole[3])
    if hr1 <= hr0 or hc1 <= hc0 or 4 * (hr1 - hr0) * (hc1 - hc0) < (r1 - r0) * (c1 - c0):
        return [box]
    parts = ((r0, hr0, c0, c1), (hr1, r1, c0, c1), (hr0, hr1, c0, hc0), (hr0, hr1, hc1, c1))
    return [b for b in parts if b[1] > b[0] and b[3] > b[2]]


def sample_tile(tile: F32, mx: F32, my: F32, fold: bool = True) -> F32:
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


def absdiff(a: F32, value: float) -> F32:
    """|a − value| elementwise: one cv2 pass, or numpy for an array OpenCV would take for a Scalar (≤ 4
    elements beside a scalar come back 4×1)."""
    if a.size <= 4:
        return np.asarray(np.abs(a - np.float32(value)), np.float32)
    return np.asarray(cv2.absdiff(a, cast(Any, value)), np.float32)


def affine(gn: F32, ge: F32, a0: float, a1: float, shift: float) -> F32:
    """a0·gn + a1·ge + shift, elementwise (one cv2.addWeighted: a single pass, a fresh array)."""
    return np.asarray(cv2.addWeighted(gn, a0, ge, a1, shift), np.float32)


def affine_range(a0: float, a1: float, shift: float, ext: tuple[float, float, float, float]) -> tuple[float, float]:
    """The range of a0·n + a1·e + shift over the box n ∈ [ext0, ext1], e ∈ [ext2, ext3]."""
    n_lo, n_hi, e_lo, e_hi = ext
    u, v = a0 * n_lo, a0 * n_hi
    p, r = a1 * e_lo, a1 * e_hi
    return min(u, v) + min(p, r) + shift, max(u, v) + max(p, r) + shift


def _octave_matrix(angle_rad: float, texel_m: float) -> npt.NDArray[np.float64]:
    """Ground (north, east; m) → tile texels: a rotation by ``angle_rad`` and a scale of 1/texel."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, s], [-s, c]]) / texel_m


def _octave_beta(texel_m: float) -> float:
    """An octave's weight offset: its weight is clip(beta + q), q = −log2(footprint) / (hi − lo)."""
    return (math.log2(texel_m) - FADE_LO) / (FADE_HI - FADE_LO)


def band_limited_tile(rng: np.random.Generator) -> F32:
    """A periodic 256² tile of zero-mean, unit-σ noise with wavelengths between 4 and 16 texels."""
    n = TILE_TEXELS
    white = rng.standard_normal((n, n))
    # The real FFT's half spectrum (the noise is real): the same tile as the full complex transform (to the last
    # float32 bit on the default seed's seven tiles; tests/render/test_render_shortcuts.py), in a third of the time.
    fr = np.hypot(np.fft.fftfreq(n)[:, None], np.fft.rfftfreq(n)[None, :])
    # A smooth band in log frequency: 1/16 … 1/4 cycles per texel, raised-cosine shoulders of half an octave.
    lf = np.log2(np.maximum(fr, 1e-9))
    lo, hi, shoulder = math.log2(1 / 16), math.log2(1 / 4), 0.5
    win = np.clip(np.minimum(lf - (lo - shoulder), (hi + shoulder) - lf) / shoulder, 0.0, 1.0)
    win = 0.5 - 0.5 * np.cos(np.pi * win)
    tile = np.fft.irfft2(np.fft.rfft2(white) * win, s=(n, n))
    tile -= tile.mean()
    tile /= tile.std()
    # Two periods each way plus one wrapped row and column: bilinear sampling anywhere in [0, 512)² stays
    # inside the array (see sample_tile).
    return np.asarray(cv2.copyMakeBorder(tile.astype(np.float32), 0, n + 1, 0, n + 1, cv2.BORDER_WRAP), np.float32)
