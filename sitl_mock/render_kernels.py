"""The renderer's compiled per-pixel kernels (numba, through sitl_mock/jit.py): each fuses what the reference
renderer does in many numpy/OpenCV passes over a box into one loop over its pixels, without temporaries.

Used only when every kernel compiled (``ENABLED``): with ``OFLOW_JIT=0`` or without numba the renderer runs its
numpy/OpenCV reference code instead, because these loops as plain Python would take seconds a frame. The
kernels compute the same quantities as the reference, but not to the bit: their bilinear samples are their own
(float32 lerps where OpenCV's ``remap`` has its own arithmetic), the texel coordinates are each one float32
expression (the reference: ``cv2.addWeighted``, then a fold or a clamp), the marker's pyramid is read level by
level (the reference: through its atlas), the footprint is h·pa/dz² (the reference: 2^(−ramp·q)) and the ray
rotation is one float32 expression per pixel (the reference: a BLAS matrix product).
tests/render/test_render_kernels.py holds the compiled frames to the reference's (within 1 DN on ≥ 99.9 % of the
pixels, 3 DN anywhere). Compiled once per machine into numba's cache (jit.py), loaded in ~0.05 s by later
processes. They release the GIL (``nogil``): a threaded streamer renders while the mock's event loop runs.

They are written so that LLVM vectorizes their pixel loops (8 float32 lanes here): compiled with numba's noalias
flag (jit.py: the arrays never overlap where one is written), no early exit from a loop but data-dependent
branches LLVM turns into masks, texel indices formed as whole float32 numbers and gathered by as 32-bit unsigned
integers (_texel_index), reductions over integers (a float min/max reduction stays scalar), and the row spans
padded to whole vectors where the extra pixels are skipped per pixel anyway. The arithmetic per pixel is the same
as a scalar loop's, in the same order, so vectorizing changes no bit of a frame.

Conventions shared by every kernel: images are C-contiguous float32 H×W arrays addressed by absolute image
coordinates, boxes are rows r0:r1, columns c0:c1; a kernel returning a rectangle returns (r0, r1, c0, c1) with
r1 == r0 when no pixel qualified.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from sitl_mock.jit import jit

F32 = npt.NDArray[np.float32]
Rect = tuple[int, int, int, int]

TILE_PERIOD = 256  # the ground tiles' period (texels); the stored tile holds 2×2 periods plus a wrapped row/column
OCTAVE_TILE_SIDE = TILE_PERIOD + 2  # what a folded coordinate (in [0, 256]) reads of a tile, for octaves()


def frame_geometry(rays_body: F32, r_nb: F32, pixel_angle: F32, height: float, min_dz: float, d: F32, dz_c: F32,
                   ground: npt.NDArray[np.bool_], gn: F32, ge: F32, inv_fp: F32, write_rays: bool) -> int:
    """Each pixel's NED ray d = R_nb · ray_body (3×N; only if ``write_rays``: the spheres need it), its downward
    component floored at ``min_dz`` (dz_c), whether it hits the ground (dz > min_dz and the camera above the
    plane), its ground point − camera (gn, ge = d_n, d_e · h/dz_c with h floored at 0) and 1/footprint =
    dz_c²/(h·pa) (h floored at 1e-9 m); every output flat (N) but d. Returns how many rays hit the ground."""
    n = rays_body.shape[1]
    above = height > 0.0
    r00, r01, r02 = np.float32(r_nb[0, 0]), np.float32(r_nb[0, 1]), np.float32(r_nb[0, 2])
    r10, r11, r12 = np.float32(r_nb[1, 0]), np.float32(r_nb[1, 1]), np.float32(r_nb[1, 2])
    r20, r21, r22 = np.float32(r_nb[2, 0]), np.float32(r_nb[2, 1]), np.float32(r_nb[2, 2])
    lo = np.float32(min_dz)
    hp = np.float32(max(height, 0.0))
    inv_h = np.float32(1.0 / max(height, 1e-9))
    pa_min = np.float32(1e-9)
    hits = 0
    for i in range(n):
        bx, by, bz = rays_body[0, i], rays_body[1, i], rays_body[2, i]
        dn = r00 * bx + r01 * by + r02 * bz
        de = r10 * bx + r11 * by + r12 * bz
        dz = r20 * bx + r21 * by + r22 * bz
        if write_rays:  # loop-invariant: LLVM unswitches it (two loops)
            d[0, i] = dn
            d[1, i] = de
            d[2, i] = dz
        hit = above and dz > lo
        ground[i] = hit
        hits += hit
        dzc = max(dz, lo)
        dz_c[i] = dzc
        t = hp / dzc
        gn[i] = dn * t
        ge[i] = de * t
        inv_fp[i] = dzc * dzc * inv_h / max(pixel_angle[i], pa_min)
    return hits


def _texel_index(i: np.float32) -> np.uint32:
    """A flat array index held as a float32 (a whole number, 0 ≤ i < 2^24, exact), as the kind of index LLVM
    gathers by: an unsigned 32-bit integer whose sign bit is known clear (the mask), so that a vectorized loop
    reads 8 or 16 texels per instruction with 32-bit offsets, and unsigned, so that numba adds no wrap-around
    test for negative indices."""
    return np.uint32(i) & np.uint32(0x7FFFFFFF)


def octave_boxes(q: F32, hidden: npt.NDArray[np.uint8], r0: int, r1: int, c0: int, c1: int, neg_betas: F32,
                 boxes: npt.NDArray[np.int64]) -> None:
    """Each octave's box within the box r0:r1, c0:c1 (``boxes``, k × 4, rows and columns in image coordinates;
    r1 == r0 when empty): the first and last row and column whose maximum of q over the pixels not ``hidden`` is
    above −beta_k (``neg_betas``, float32, as add_octaves compares)."""
    n = neg_betas.shape[0]
    row_max = np.empty(r1 - r0, np.int32)  # as order keys (_order_key)
    col_max = np.full(c1 - c0, -np.inf, np.float32)
    width = c1 - c0
    for r in range(r0, r1):
        q_r, h_r = q[r, c0:c1], hidden[r, c0:c1]
        _column_max(col_max, q_r, h_r)
        row_max[r - r0] = _row_max_key(q_r, h_r)
    keys = neg_betas.view(np.int32)
    for k in range(n):
        t = neg_betas[k]
        t_key = _order_key(keys[k]) if t != 0.0 else np.int32(0)  # ±0: as +0, so that −0 > t is false
        lo_r, hi_r, lo_c, hi_c = r1, r0, c1, c0
        for i in range(r1 - r0):
            if row_max[i] > t_key:
                lo_r = min(lo_r, r0 + i)
                hi_r = r0 + i + 1
        for j in range(width):
            if col_max[j] > t:
                lo_c = min(lo_c, c0 + j)
                hi_c = c0 + j + 1
        if hi_r <= lo_r or hi_c <= lo_c:
            lo_r, hi_r, lo_c, hi_c = r0, r0, c0, c0
        boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3] = lo_r, hi_r, lo_c, hi_c


def _column_max(col_max: F32, q_r: F32, h_r: npt.NDArray[np.uint8]) -> None:
    """col_max = max(col_max, q) where not hidden (−∞ where hidden), elementwise."""
    for j in range(col_max.shape[0]):
        v = np.float32(-np.inf) if h_r[j] != 0 else q_r[j]
        col_max[j] = max(col_max[j], v)


def _order_key(bits: np.int32) -> np.int32:
    """A float32's bits (as int32) mapped to an int32 that orders as the floats do (NaN aside; −0 just below +0):
    the magnitude bits of negative numbers flipped."""
    return bits ^ ((bits >> np.int32(31)) & np.int32(0x7FFFFFFF))


def _row_max_key(q_r: F32, h_r: npt.NDArray[np.uint8]) -> np.int32:
    """The order key (_order_key) of the maximum of q over the row's pixels not hidden (−∞'s below any where
    every pixel is hidden): an integer maximum, which LLVM vectorizes where it leaves a float one scalar (the
    order of a float reduction matters to it where NaNs could occur; q has none)."""
    bits = q_r.view(np.int32)
    m = np.int32(-(2**31))
    for j in range(bits.shape[0]):
        key = np.int32(-(2**31)) if h_r[j] != 0 else _order_key(bits[j])
        m = max(m, key)
    return m


def octaves(acc: F32, ar0: int, ac0: int, gn: F32, ge: F32, q: F32, hidden: npt.NDArray[np.uint8],
            boxes: npt.NDArray[np.int64], maps: npt.NDArray[np.float64], tiles: F32) -> None:
    """Every octave k with a non-empty box (``boxes``, from octave_boxes) added, in order (per pixel as one pass
    per octave would add them): acc[r − ar0, c − ac0] += clip(beta_k + q, 0, 1) · tile_k(A_k·g + s_k) over its box
    (_octave_span), skipping the ``hidden`` pixels (under an opaque marker) and those of weight 0. ``maps``: per
    octave a00, a01, a10, a11, sx, sy, beta; ``tiles``: the octaves' tiles, each cut to the period and one more
    row and column plus one (k × 258 × 258, what a folded coordinate reads). One call for all octaves, and in each
    row the one run of hidden pixels (an opaque marker's) and the pixels of weight 0 at either end of an octave's
    span are not visited at all."""
    n = boxes.shape[0]
    big_r0, big_r1, big_c0, big_c1 = 1 << 30, -1, 1 << 30, -1
    for k in range(n):
        if boxes[k, 1] > boxes[k, 0]:
            big_r0, big_r1 = min(big_r0, boxes[k, 0]), max(big_r1, boxes[k, 1])
            big_c0, big_c1 = min(big_c0, boxes[k, 2]), max(big_c1, boxes[k, 3])
    flat = tiles.reshape(-1)
    side = tiles.shape[1]
    ac1 = ac0 + acc.shape[1]
    for r in range(big_r0, big_r1):
        gn_r, ge_r, q_r, h_r, acc_r = gn[r], ge[r], q[r], hidden[r], acc[r - ar0]
        # The row's first run of hidden pixels, [h0, h1): every octave's span is cut around it.
        h0 = big_c0 + _first_where(h_r[big_c0:big_c1], True)
        h1 = h0 + _first_where(h_r[h0:big_c1], False)
        for k in range(n):
            if not boxes[k, 0] <= r < boxes[k, 1]:
                continue
            b = np.float32(maps[k, 6])
            for part in range(2):
                s = boxes[k, 2] if part == 0 else max(boxes[k, 2], h1)
                e = min(boxes[k, 3], h0) if part == 0 else boxes[k, 3]
                if e > s:
                    s, e = _weighted_extent(q_r, b, s, e)
                if e > s:
                    # Widened to a multiple of _SPAN_STEP pixels, so that the vectorized loop has no scalar
                    # remainder: within the acc's columns and this part's side of the hidden run (the two parts
                    # overlap only in it), so the pixels added are of weight 0 or hidden (skipped per pixel).
                    lo = ac0 if part == 0 else h0
                    hi = (h1 if h1 > h0 else ac1) if part == 0 else ac1
                    want = e - s + (s - e) % _SPAN_STEP
                    e = min(s + want, hi)
                    s = max(e - want, lo)
                    _octave_span(acc_r[s - ac0 : e - ac0], gn_r[s:e], ge_r[s:e], q_r[s:e], h_r[s:e], maps[k], flat,
                                 k * side * side, side)


_SPAN_STEP = 8  # octaves() widens its spans to multiples of this: whole 8-lane vector iterations


def _first_where(v: npt.NDArray[np.uint8], nonzero: bool) -> int:
    """The index of the first element of ``v`` that is ≠ 0 (``nonzero``) or == 0 (else), len(v) if none: an
    integer min reduction, which LLVM vectorizes (a scan that stops at the first hit is not)."""
    n = v.shape[0]
    first = n
    for j in range(n):
        hit = (v[j] != 0) == nonzero
        first = min(first, j if hit else n)
    return int(first)


def _weighted_extent(q_r: F32, b: np.float32, s: int, e: int) -> tuple[int, int]:
    """The first and one past the last pixel of the row's columns s:e with q + b > 0 (an octave's weight above 0),
    (s, s) if none: integer min/max reductions (vectorized)."""
    v = q_r[s:e]
    n = v.shape[0]
    first, last = n, -1
    for j in range(n):
        hit = v[j] + b > 0.0
        first = min(first, j if hit else n)
        last = max(last, j if hit else -1)
    return (s + first, s + last + 1) if last >= 0 else (s, s)


def _octave_span(acc_r: F32, gn_r: F32, ge_r: F32, q_r: F32, h_r: npt.NDArray[np.uint8],
                 m: npt.NDArray[np.float64], flat: F32, base: int, side: int) -> None:
    """One octave on one row's span (views): acc += clip(beta + q, 0, 1) · tile(A·g + s), bilinear in the periodic
    tile (float32 texel coordinates, as the reference's, folded into the period per pixel), the tile at
    ``flat[base:]`` with rows of ``side`` texels; hidden pixels and those of weight 0 are skipped."""
    m00, m01, m10, m11 = np.float32(m[0]), np.float32(m[1]), np.float32(m[2]), np.float32(m[3])
    s_x, s_y, b = np.float32(m[4]), np.float32(m[5]), np.float32(m[6])
    period = np.float32(TILE_PERIOD)
    inv_period = np.float32(1.0 / TILE_PERIOD)
    stride = np.float32(side)
    row = np.uint32(side)
    base32 = np.float32(base)  # < 2^24: exact
    for j in range(acc_r.shape[0]):
        if h_r[j] != 0:
            continue
        w = q_r[j] + b
        if w <= 0.0:
            continue
        w = min(w, np.float32(1.0))
        x = m00 * gn_r[j] + m01 * ge_r[j] + s_x
        y = m10 * gn_r[j] + m11 * ge_r[j] + s_y
        x -= period * np.floor(x * inv_period)
        y -= period * np.floor(y * inv_period)
        x0 = np.floor(x)
        y0 = np.floor(y)
        fx = x - x0
        fy = y - y0
        top = _texel_index(base32 + y0 * stride + x0)
        bottom = top + row  # the same index as base + (y0 + 1)·stride + x0 formed in float32 (exact integers)
        p00, p01 = flat[top], flat[top + 1]
        p10, p11 = flat[bottom], flat[bottom + 1]
        upper = p00 + fx * (p01 - p00)
        lower = p10 + fx * (p11 - p10)
        acc_r[j] += w * (upper + fy * (lower - upper))


def blend_layers(img: F32, boxes: npt.NDArray[np.int64], offsets: npt.NDArray[np.int64], lum_alpha: F32,
                 keep: F32, pad_layers: npt.NDArray[np.int64], pad_boxes: npt.NDArray[np.int64],
                 tex_offsets: npt.NDArray[np.int64], tex: F32, keep_row: F32) -> None:
    """render_pad.blend_pad for every pad in one pass, in place on ``img``: pad p's layers (pad_layers[p] to
    pad_layers[p + 1] − 1, in drawing order; layer k on box boxes[k], its α·luminance and 1 − α row-major from
    offsets[k] in ``lum_alpha`` and ``keep``) blended as v = v·(1 − α) + α·lum, then, where tex_offsets[p] ≥ 0,
    the pad's print texture (row-major on pad_boxes[p] from that offset in ``tex``) added with weight
    1 − Π(1 − α). The same float32 operations, per pixel in the same order, as blend_pad. ``keep_row``: scratch of
    at least the widest pad box's width."""
    for p in range(pad_boxes.shape[0]):
        l0, l1 = pad_layers[p], pad_layers[p + 1]
        pr0, pr1, pc0, pc1 = pad_boxes[p, 0], pad_boxes[p, 1], pad_boxes[p, 2], pad_boxes[p, 3]
        pw = pc1 - pc0
        t_off = tex_offsets[p]
        for r in range(pr0, pr1):
            img_r = img[r]
            for k in range(l0, l1):
                if boxes[k, 0] <= r < boxes[k, 1]:
                    c0, c1 = boxes[k, 2], boxes[k, 3]
                    o = offsets[k] + (r - boxes[k, 0]) * (c1 - c0)
                    _blend_row(img_r[c0:c1], lum_alpha[o : o + c1 - c0], keep[o : o + c1 - c0])
            if t_off >= 0:
                kr = keep_row[:pw]
                kr[:] = np.float32(1.0)
                for k in range(l0, l1):
                    if boxes[k, 0] <= r < boxes[k, 1]:
                        c0, c1 = boxes[k, 2], boxes[k, 3]
                        o = offsets[k] + (r - boxes[k, 0]) * (c1 - c0)
                        _scale_row(kr[c0 - pc0 : c1 - pc0], keep[o : o + c1 - c0])
                o = t_off + (r - pr0) * pw
                _texture_row(img_r[pc0:pc1], kr, tex[o : o + pw])


def _blend_row(v: F32, lum_alpha: F32, keep: F32) -> None:
    for j in range(v.shape[0]):
        t = v[j] * keep[j]
        v[j] = t + lum_alpha[j]


def _scale_row(v: F32, keep: F32) -> None:
    for j in range(v.shape[0]):
        v[j] *= keep[j]


def _texture_row(v: F32, keep: F32, tex: F32) -> None:
    for j in range(v.shape[0]):
        v[j] += (np.float32(1.0) - keep[j]) * tex[j]


def sky(img: F32, ground: npt.NDArray[np.bool_], sky_dn: float) -> None:
    """img = sky_dn (float32) where the ray misses the ground (cv2.copyTo of the sky under not ground)."""
    s = np.float32(sky_dn)
    flat, g = img.reshape(-1), ground.reshape(-1)
    for i in range(flat.shape[0]):
        flat[i] = flat[i] if g[i] else s


def sky_to_u8(img: F32, ground: npt.NDArray[np.bool_], sky_dn: float, gain: float, out: npt.NDArray[np.uint8]
              ) -> None:
    """The sky (as ``sky``), the exposure gain, +0.5, clipped to 0..255 and truncated to uint8 into ``out``:
    render_effects.finish without blur or noise, in one pass."""
    s = np.float32(sky_dn)
    gain32 = np.float32(gain)
    flat, g, o = img.reshape(-1), ground.reshape(-1), out.reshape(-1)
    for i in range(flat.shape[0]):
        v = flat[i] if g[i] else s
        v = v * gain32 + np.float32(0.5)
        v = min(max(v, np.float32(0.0)), np.float32(255.0))
        o[i] = np.uint8(v)


def near_rect(gn: F32, ge: F32, r0: int, r1: int, c0: int, c1: int, dn: float, de: float, rho: float) -> Rect:
    """The bounding rectangle, within the box, of the pixels with max(|gn + dn|, |ge + de|) < rho."""
    lo_r, hi_r, lo_c, hi_c = r1, r0, c1, c0
    dn32, de32, rho32 = np.float32(dn), np.float32(de), np.float32(rho)
    width = c1 - c0
    for r in range(r0, r1):
        gn_r, ge_r = gn[r, c0:c1], ge[r, c0:c1]
        # The row's first and last hit as integer min/max reductions (vectorized), no scan.
        first, last = width, -1
        for j in range(width):
            hit = max(abs(gn_r[j] + dn32), abs(ge_r[j] + de32)) < rho32
            first = min(first, j if hit else width)
            last = max(last, j if hit else -1)
        if last >= 0:
            lo_r = min(lo_r, r)
            hi_r = r + 1
            lo_c = min(lo_c, c0 + first)
            hi_c = max(hi_c, c0 + last + 1)
    if hi_r <= lo_r:
        return r0, r0, c0, c0
    return lo_r, hi_r, lo_c, hi_c


def range_rect(gn: F32, ge: F32, r0: int, r1: int, c0: int, c1: int, n_lo: float, n_hi: float, e_lo: float,
               e_hi: float) -> Rect:
    """The bounding rectangle, within the box, of the pixels with n_lo ≤ gn ≤ n_hi and e_lo ≤ ge ≤ e_hi."""
    lo_r, hi_r, lo_c, hi_c = r1, r0, c1, c0
    a, b, u, v = np.float32(n_lo), np.float32(n_hi), np.float32(e_lo), np.float32(e_hi)
    width = c1 - c0
    for r in range(r0, r1):
        gn_r, ge_r = gn[r, c0:c1], ge[r, c0:c1]
        first, last = width, -1
        for j in range(width):
            hit = (a <= gn_r[j]) & (gn_r[j] <= b) & (u <= ge_r[j]) & (ge_r[j] <= v)
            first = min(first, j if hit else width)
            last = max(last, j if hit else -1)
        if last >= 0:
            lo_r = min(lo_r, r)
            hi_r = r + 1
            lo_c = min(lo_c, c0 + first)
            hi_c = max(hi_c, c0 + last + 1)
    if hi_r <= lo_r:
        return r0, r0, c0, c0
    return lo_r, hi_r, lo_c, hi_c


def exact_rect(gn: F32, ge: F32, inv_fp: F32, ground: npt.NDArray[np.bool_], r0: int, r1: int, c0: int, c1: int,
               dn: float, de: float, half: float, max_fp: float) -> Rect:
    """The bounding rectangle, within the box, of the pixels whose footprint box (side fp = 1/inv_fp) overlaps the
    marker's patch (half-side ``half``) on both axes, that see the ground and whose footprint is below ``max_fp``
    (MarkerPatch.layer's exact test)."""
    lo_r, hi_r, lo_c, hi_c = r1, r0, c1, c0
    dn32, de32, h32 = np.float32(dn), np.float32(de), np.float32(half)
    min_ifp = np.float32(1.0 / max_fp)
    width = c1 - c0
    for r in range(r0, r1):
        gn_r, ge_r, f_r, g_r = gn[r, c0:c1], ge[r, c0:c1], inv_fp[r, c0:c1], ground[r, c0:c1]
        first, last = width, -1
        for j in range(width):
            reach = h32 + np.float32(0.5) / f_r[j]
            hit = g_r[j] & (f_r[j] > min_ifp) & (abs(gn_r[j] + dn32) < reach) & (abs(ge_r[j] + de32) < reach)
            first = min(first, j if hit else width)
            last = max(last, j if hit else -1)
        if last >= 0:
            lo_r = min(lo_r, r)
            hi_r = r + 1
            lo_c = min(lo_c, c0 + first)
            hi_c = max(hi_c, c0 + last + 1)
    if hi_r <= lo_r:
        return r0, r0, c0, c0
    return lo_r, hi_r, lo_c, hi_c


def _level_sample(flat: F32, offset: np.float32, rows: np.float32, cols: np.float32, x: np.float32, y: np.float32
                  ) -> np.float32:
    """Bilinear sample of one pyramid level at its texel coordinates (x, y), white outside it: the level is stored
    padded (pack_levels: ``rows``×``cols`` texels, one white texel before and two after on each axis, row-major
    at ``flat[offset:]``), so clamping the coordinates to [−1, size] reads white wherever a border would. The
    level's offset and size come as float32 (exact: < 2^24), so that the texel index is formed in float32 and
    converted once (_texel_index)."""
    px = min(max(x, np.float32(-1.0)), cols) + np.float32(1.0)  # ≥ 0: floor is the integer part
    py = min(max(y, np.float32(-1.0)), rows) + np.float32(1.0)
    x0 = np.floor(px)
    y0 = np.floor(py)
    fx = px - x0
    fy = py - y0
    stride = cols + np.float32(3.0)
    top = _texel_index(offset + y0 * stride + x0)
    bottom = _texel_index(offset + y0 * stride + stride + x0)
    p00, p01 = flat[top], flat[top + 1]
    p10, p11 = flat[bottom], flat[bottom + 1]
    upper = p00 + fx * (p01 - p00)
    lower = p10 + fx * (p11 - p10)
    return upper + fy * (lower - upper)  # type: ignore[no-any-return]


def marker_layer(gn: F32, ge: F32, q: F32, inv_fp: F32, r0: int, r1: int, c0: int, c1: int, dn: float, de: float,
                 col_shift: float, row_shift: float, params: npt.NDArray[np.float64], flat: F32, levels: F32,
                 hidden: npt.NDArray[np.uint8], lum_alpha: F32, keep: F32) -> None:
    """A marker's layer on the box (MarkerPatch.layer's arithmetic, one pass): α·luminance into ``lum_alpha``
    and 1 − α into ``keep`` (both (r1 − r0)×(c1 − c0)). α is the exact box coverage of the patch by the
    footprint (``inv_fp``: 1/footprint, 1/m); the luminance is the pyramid sampled trilinearly by footprint (levels
    packed by pack_levels in ``flat``; ``levels``: its table, per level k its offset, rows, columns and scale
    2^−k). ``col_shift``, ``row_shift``: the level-0 texel coordinates' offsets; ``params``: half, ramp, 1/texel,
    log2(texel), 2·half/max_footprint (see MarkerPatch.layer_compiled). Pixels where ``hidden`` (the image's) is
    set get α = 0 (an opaque marker drawn later covers them: whatever is drawn there is multiplied by 0); where
    this layer is opaque (α = 1) it is set.
    Written without early exits, each level's constants read from the table, so that LLVM vectorizes the loop."""
    half = np.float32(params[0])
    neg_ramp = np.float32(-params[1])
    inv_texel = np.float32(params[2])
    log2_texel = np.float32(params[3])
    col_shift32, row_shift32 = np.float32(col_shift), np.float32(row_shift)
    lim_floor = np.float32(params[4])
    dn32, de32 = np.float32(dn), np.float32(de)
    n_levels = levels.shape[1] - 1  # the table's last column repeats the last level (the upper one of a 1-level print)
    top_level = np.float32(n_levels - 1)
    last_lower = np.float32(max(n_levels - 2, 0))
    two_half = np.float32(2.0) * half
    t_off, t_rows, t_cols, t_scale = levels[0], levels[1], levels[2], levels[3]
    width = c1 - c0
    for r in range(r0, r1):
        gn_r, ge_r, q_r, f_r = gn[r, c0:c1], ge[r, c0:c1], q[r, c0:c1], inv_fp[r, c0:c1]
        la_r, k_r, hid_r = lum_alpha[r - r0], keep[r - r0], hidden[r, c0:c1]
        for j in range(width):
            hid = hid_r[j]
            ifp = f_r[j]
            lim = ifp * two_half
            lim = min(lim, np.float32(1.0)) if lim > lim_floor else np.float32(0.0)
            g_n, g_e = gn_r[j], ge_r[j]
            # (half + fp/2 − |x|)/fp: the footprint's overlap with the patch on an axis, over its width.
            cn = (half - abs(g_n + dn32)) * ifp + np.float32(0.5)
            ce = (half - abs(g_e + de32)) * ifp + np.float32(0.5)
            cn = max(min(cn, lim), np.float32(0.0))
            ce = max(min(ce, lim), np.float32(0.0))
            alpha = np.float32(0.0) if hid != 0 else cn * ce
            k_r[j] = np.float32(1.0) - alpha
            hid_r[j] = 1 if alpha == np.float32(1.0) else hid
            lum = np.float32(0.0)
            if alpha != np.float32(0.0):
                level = q_r[j] * neg_ramp - log2_texel
                level = min(max(level, np.float32(0.0)), top_level)
                lower = min(np.floor(level), last_lower)
                frac = level - lower
                col = g_e * inv_texel + col_shift32  # level-0 texel coordinates
                row = row_shift32 - g_n * inv_texel
                lv = _texel_index(lower)
                sc = t_scale[lv]
                lum = _level_sample(flat, t_off[lv], t_rows[lv], t_cols[lv], col * sc, row * sc)
                # frac = 0 (an exact level, or the top one) adds 0·(upper − lum): lum unchanged.
                sc = t_scale[lv + 1]
                upper = _level_sample(flat, t_off[lv + 1], t_rows[lv + 1], t_cols[lv + 1], col * sc, row * sc)
                lum = lum + frac * (upper - lum)
            la_r[j] = lum * alpha


def pack_levels(levels: list[F32], white_dn: float) -> tuple[F32, F32]:
    """A pyramid's levels packed for marker_layer: one flat array of the levels each padded with white (one texel
    before, two after, on each axis), and its table (4 × (n + 1), float32): per level its offset in the flat
    array, its unpadded rows and columns and its scale 2^−k, the last column a copy of the last level's."""
    n = len(levels)
    table = np.zeros((4, n + 1), np.float32)
    parts = []
    pos = 0
    for k, lv in enumerate(levels):
        padded = np.full((lv.shape[0] + 3, lv.shape[1] + 3), np.float32(white_dn), np.float32)
        padded[1 : 1 + lv.shape[0], 1 : 1 + lv.shape[1]] = lv
        table[:, k] = (pos, lv.shape[0], lv.shape[1], 0.5**k)
        parts.append(padded.reshape(-1))
        pos += padded.size
    table[:, n] = table[:, n - 1]
    if pos >= 2**24:
        raise ValueError(f"a marker pyramid of {pos} texels is too large for float32 texel indices (< 2^24)")
    flat = np.concatenate(parts).astype(np.float32)
    for a in (flat, table):
        a.setflags(write=False)
    return flat, table


# --- compile at import, each checked against its Python self on a tiny example (sitl_mock/jit.py) ------------

def _same_outputs(outputs: list[npt.NDArray[Any]]) -> Any:
    """A ``same`` for jit() of a kernel writing into ``outputs``: runs each version on fresh copies of their
    contents and compares what they wrote (and returned) to within float32 rounding."""
    def same(compiled_call: Any, python_call: Any) -> bool:
        start = [o.copy() for o in outputs]
        ret_c = compiled_call()
        got_c = [o.copy() for o in outputs]
        for o, s in zip(outputs, start, strict=True):
            o[...] = s
        ret_p = python_call()
        got_p = [o.copy() for o in outputs]
        return ret_c == ret_p and all(np.allclose(a, b, rtol=1e-5, atol=1e-3) for a, b in zip(got_c, got_p,
                                                                                               strict=True))
    return same


_INLINED = ("_octave_span", "_weighted_extent", "_column_max", "_row_max_key", "_order_key", "_first_where")
"""The helpers inlined into the kernels by numba (see _compile)."""


def _compile() -> tuple[dict[str, Any], bool]:
    rng = np.random.default_rng(0)
    h, w = 3, 4
    gn, ge, q, acc = (rng.uniform(-1.0, 1.0, (h, w)).astype(np.float32) for _ in range(4))
    tile = rng.standard_normal((2 * TILE_PERIOD + 1, 2 * TILE_PERIOD + 1)).astype(np.float32)
    ground = np.ones((h, w), np.bool_)
    n = h * w
    rays = rng.standard_normal((3, n)).astype(np.float32)
    r_nb = np.eye(3, dtype=np.float32)
    # The renderer's tables are read-only arrays (numba compiles those separately): so are the examples'.
    for a in (tile, rays):
        a.setflags(write=False)
    d, dz_c, ifp_f, gn_f, ge_f = (np.zeros((3, n), np.float32), np.zeros(n, np.float32), np.zeros(n, np.float32),
                                  np.zeros(n, np.float32), np.zeros(n, np.float32))
    ground_f = np.zeros(n, np.bool_)
    pa = rng.uniform(0.001, 0.01, n).astype(np.float32)
    pa.setflags(write=False)
    levels = [rng.uniform(30.0, 230.0, (8, 8)).astype(np.float32), rng.uniform(30.0, 230.0, (4, 4)).astype(np.float32)]
    flat, table = pack_levels(levels, 230.0)
    params = np.array([0.3, 2.0, 10.0, math.log2(0.1), 0.01])
    params.setflags(write=False)
    inv_fp = rng.uniform(0.5, 30.0, (h, w)).astype(np.float32)
    lum_alpha, keep = np.zeros((h, w), np.float32), np.zeros((h, w), np.float32)
    hidden = np.zeros((h, w), np.uint8)
    hidden[0, 0] = 1
    hidden_ex = np.zeros((h, w), np.uint8)
    hidden_ex[1, 1:3] = 1
    neg_betas = np.array([-0.5, 0.2, 2.0], np.float32)
    boxes = np.zeros((3, 4), np.int64)
    boxes_ex = np.array([[0, h, 0, w], [1, 2, 1, 3], [0, 0, 0, 0]], np.int64)
    maps = np.array([[3.0, 1.0, -1.0, 3.0, 5.0, 7.0, 0.5], [-2.0, 5.0, -5.0, -2.0, 250.0, 3.0, 0.1],
                     [1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.3]])
    tiles = np.ascontiguousarray(np.stack([tile[:OCTAVE_TILE_SIDE, :OCTAVE_TILE_SIDE]] * 3))
    img = rng.uniform(0.0, 300.0, (h, w)).astype(np.float32)
    layer_boxes = np.array([[0, 2, 0, 3], [1, 3, 1, 4], [0, 3, 0, 2]], np.int64)
    layer_offsets = np.array([0, 6, 12], np.int64)
    lum_all = rng.uniform(0.0, 200.0, 18).astype(np.float32)
    keep_all = rng.uniform(0.0, 1.0, 18).astype(np.float32)
    pad_layers = np.array([0, 2, 3], np.int64)
    pad_boxes = np.array([[0, 3, 0, 4], [0, 3, 0, 2]], np.int64)
    tex_offsets = np.array([0, -1], np.int64)
    tex = rng.uniform(-20.0, 20.0, 12).astype(np.float32)
    keep_row = np.zeros(w, np.float32)
    ground_mix = np.ones((h, w), np.bool_)
    ground_mix[0, :2] = False
    out_u8 = np.zeros((h, w), np.uint8)
    for a in (neg_betas, tiles):  # read-only as the renderer's (OctaveTables); boxes, maps are per frame
        a.setflags(write=False)
    specs: list[tuple[Any, tuple[Any, ...], list[npt.NDArray[Any]]]] = [
        (frame_geometry, (rays, r_nb, pa, 2.0, 1e-4, d, dz_c, ground_f, gn_f, ge_f, ifp_f, True),
         [d, dz_c, ground_f, gn_f, ge_f, ifp_f]),
        (octave_boxes, (q, hidden_ex, 0, h, 0, w, neg_betas, boxes), [boxes]),
        (octaves, (acc, 0, 0, gn, ge, q, hidden_ex, boxes_ex, maps, tiles), [acc]),
        (blend_layers, (img, layer_boxes, layer_offsets, lum_all, keep_all, pad_layers, pad_boxes, tex_offsets, tex,
                        keep_row), [img]),
        (sky, (img, ground_mix, 37.0), [img]),
        (sky_to_u8, (img, ground_mix, 37.0, 1.1, out_u8), [out_u8]),
        (near_rect, (gn, ge, 0, h, 0, w, 0.1, -0.1, 0.5), []),
        (range_rect, (gn, ge, 0, h, 0, w, -0.5, 0.5, -0.2, 0.8), []),
        (exact_rect, (gn, ge, inv_fp, ground, 0, h, 0, w, 0.1, -0.1, 0.3, 5.0), []),
        (marker_layer, (gn, ge, q, inv_fp, 0, h, 0, w, 0.1, -0.1, 4.0, 4.0, params, flat, table, hidden, lum_alpha,
                        keep),
         [hidden, lum_alpha, keep]),
    ]
    out: dict[str, Any] = {}
    ok = True
    # The kernels call the compiled helpers (numba resolves globals when it compiles them). Those called once per
    # row or span (_INLINED) are inlined into the kernel at numba's level: compiled on their own they are calls
    # into another LLVM module, which LLVM inlines only where they are small (not _octave_span's vectorized loop),
    # each array view passed costing a reference count up and down; inlined, the views' counts are pruned. The
    # same arithmetic in the same order, so the same bits (measured on the fig. 1 landings' frames: ≈ 0.09 ms a
    # frame less, most of it in octaves). Not inlined so: _level_sample and _texel_index (LLVM inlines them into
    # marker_layer's pixel loop, which numba's inlining leaves scalar) and the blend rows (they vectorize less).
    for name in ("_texel_index", "_level_sample", "_octave_span", "_blend_row", "_scale_row", "_texture_row",
                 "_column_max", "_order_key", "_row_max_key", "_first_where", "_weighted_extent"):
        helper, helper_ok = jit(globals()[name], numpy_errors=True, nogil=True, noalias=True,
                                inline=name in _INLINED)
        ok &= helper_ok
        globals()[name] = helper
    # Each kernel as its entry point for the example's types (jit's ``direct``): a frame makes ~20 kernel calls,
    # and the dispatcher's typing of their up to 18 arguments cost ~1 µs a call more. The renderer passes exactly
    # those types: C-contiguous arrays of the example's dtypes and dimensions (a float where the example has an
    # int would be truncated, a strided view read as if contiguous; dtypes and dimensions are checked).
    for fn, example, outputs in specs:
        compiled, done = jit(fn, *example, same=_same_outputs(outputs), numpy_errors=True, nogil=True,
                             noalias=True, direct=True)
        out[fn.__name__] = compiled
        ok &= done
    return out, ok


_KERNELS, ENABLED = _compile()
"""Whether the renderer uses these kernels: numba present, OFLOW_JIT not 0, and every kernel compiled and agreed
with its Python self on the example."""

K_frame_geometry = _KERNELS["frame_geometry"]
K_octave_boxes = _KERNELS["octave_boxes"]
K_octaves = _KERNELS["octaves"]
K_blend_layers = _KERNELS["blend_layers"]
K_sky = _KERNELS["sky"]
K_sky_to_u8 = _KERNELS["sky_to_u8"]
K_near_rect = _KERNELS["near_rect"]
K_range_rect = _KERNELS["range_rect"]
K_exact_rect = _KERNELS["exact_rect"]
K_marker_layer = _KERNELS["marker_layer"]
