"""The renderer's sphere obstacles: a texture fixed to each sphere — a sum of 3-D cosines of the hit point
relative to the centre, in four wavelength bands from r/24 to r/1.5 with six evenly spread directions each (no
stripes), each faded by the footprint like the ground octaves — on a Lambert-shaded base with a fixed sun (the
shading moves with the sphere, not the camera). The nearest surface along each ray wins."""

from __future__ import annotations

import math
from typing import NamedTuple

import cv2
import numpy as np
import numpy.typing as npt

from sitl_mock.camera_model import rotation_matrix
from sitl_mock.geometry import Vec3
from sitl_mock.render_ground import F32, FADE_HI, FADE_LO
from sitl_mock.world import Sphere

CULL_BLOCK = 16  # px: the blocks a sphere's disc is first tested against (see Spheres.draw)
SPHERE_BANDS = 4  # sphere texture: wavelength bands of six waves each
_SUN_NED = (0.3, 0.2, -0.93)  # towards the sun (up is −z), normalized below


class Spheres:
    """The scene's spheres, with what is pose-independent precomputed: their waves (drawn from ``rng``, after
    the ground's draws), the camera's cull blocks (from its body-frame rays, H×W×3) and pixel angles (flat)."""

    def __init__(self, obstacles: tuple[Sphere, ...], rng: np.random.Generator, cull: CullBlocks,
                 pixel_angle_rad: F32, contrast_dn: float) -> None:
        self._shape = cull.image_shape
        self._pa = pixel_angle_rad
        self._contrast_dn = contrast_dn
        sun = np.array(_SUN_NED)
        self._sun32 = (sun / np.linalg.norm(sun)).astype(np.float32)
        self._centres = np.array([o.center_ned_m for o in obstacles], np.float64).reshape(-1, 3)
        self._radii = np.array([o.radius_m for o in obstacles], np.float64)
        # Per sphere its waves' vectors, phases and weight offsets: weight = clip((log2 λ − log2 fp − 2 − lo) /
        # (hi − lo), 0, 1), i.e. a wave needs ≥ ~4 px per period to count fully.
        self._waves = [
            (k, ph, ((lw - np.float32(2.0 + FADE_LO)) * np.float32(1.0 / (FADE_HI - FADE_LO))).astype(np.float32))
            for k, ph, lw in (sphere_waves(rng, o.radius_m) for o in obstacles)
        ]
        self.cull_rays, self.cull_radius, self._cull_grid = cull.rays, cull.radius, cull.grid

    def draw(
        self, img: F32, d: F32, dz_c: F32, ground: npt.NDArray[np.bool_], o: Vec3, r_nb: F32
    ) -> None:
        """Paints the spheres into ``img`` (flat) where they are nearer than the ground (range h/dz there, ∞ off
        it). Each sphere's rays are searched only in the image box of the cull blocks its disc can reach."""
        h_img, w_img = self._shape
        height = -o[2]
        oc = np.array(o, np.float64)[None, :] - self._centres  # camera − centre (m)
        dist2 = (oc * oc).sum(axis=1)
        dist = np.sqrt(dist2)
        cc_all = dist2 - self._radii**2
        # A pixel sees a sphere only if its ray is within the disc's angular radius asin(r / dist) of the centre's
        # direction; a cull block can hold one only if its mean ray is within that plus the block's own radius.
        u_body = (-oc / dist[:, None]) @ r_nb.astype(np.float64)  # unit vectors to the centres, body frame
        reach = np.arcsin(np.minimum(self._radii / dist, 1.0)) + self.cull_radius
        near_all = np.arccos(np.clip(u_body @ self.cull_rays.T, -1.0, 1.0)) < reach[:, None]  # spheres × blocks
        d_img = d.reshape(3, h_img, w_img)
        hits: list[tuple[int, npt.NDArray[np.intp], F32, F32, F32]] = []
        for j in map(int, np.flatnonzero(near_all.any(axis=1) & (cc_all > 0.0))):  # cc ≤ 0: inside it (a crash)
            cc = float(cc_all[j])
            bx, by, bw, bh = cv2.boundingRect(near_all[j].reshape(self._cull_grid).view(np.uint8))
            b = CULL_BLOCK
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
            self._paint(img, d, j, cand[sel], ts[sel], b_hit[sel], o)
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
                self._paint(img, d, j, cand[sel], ts[sel], b_hit[sel], o)

    def _paint(self, img: F32, d: F32, j: int, idx: npt.NDArray[np.intp], t: F32, b: F32, o: Vec3) -> None:
        """Shades sphere j at the pixels ``idx`` (flat), whose rays hit it at range ``t`` (m); ``b`` is their ray
        · (camera − centre) (m)."""
        if idx.size == 0:
            return
        inv_r = np.float32(1.0 / self._radii[j])
        rel = d[:, idx].T * t[:, None]  # hit − centre (m), n×3
        rel += (np.array(o, np.float64) - self._centres[j]).astype(np.float32)
        # cos(incidence) = |normal · ray| = |b + t|/r (|ray| = 1), floored so a grazing hit keeps a finite footprint.
        cos_inc = np.abs(b + t)
        cos_inc *= inv_r
        np.maximum(cos_inc, np.float32(0.05), out=cos_inc)
        # The footprint's log2 over the ramp width: each wave's weight is clip(its offset − that, 0, 1).
        lfp = np.log2(t * self._pa[idx] / cos_inc)
        lfp *= np.float32(1.0 / (FADE_HI - FADE_LO))
        k_vec, phase, wave_offset = self._waves[j]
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
            tex *= np.float32(0.35 * self._contrast_dn)
            shade += tex
        img[idx] = shade


class CullBlocks(NamedTuple):
    """The image in blocks of CULL_BLOCK² px (see cull_blocks)."""

    rays: npt.NDArray[np.float64]
    radius: float
    grid: tuple[int, int]
    image_shape: tuple[int, int]


def cull_blocks(rays: npt.NDArray[np.float64]) -> CullBlocks:
    """The image (H×W×3 unit rays, body frame) in blocks of CULL_BLOCK² px: each block's mean ray (blocks × 3,
    unit; row-major over the block grid), the largest angle between a block's mean ray and its pixels' rays plus
    a margin for float32 rays (rad), the block grid's shape and the image's."""
    h, w, _ = rays.shape
    b = CULL_BLOCK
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
    return CullBlocks(mean.reshape(-1, 3), radius + 1e-3, grid, (h, w))


def sphere_waves(rng: np.random.Generator, radius_m: float) -> tuple[F32, F32, F32]:
    """Wave vectors (3×n, rad/m), phases (n) and log2 wavelengths (n) of a sphere's texture.

    ``SPHERE_BANDS`` wavelength bands from r/24 to r/1.5, each with the six directions of an icosahedron's
    vertex pairs (evenly spread, so no band is striped one way and tracked features are not aperture-limited),
    randomly rotated per band; wavelengths jittered within the band.
    """
    phi = (1.0 + math.sqrt(5.0)) / 2.0
    ico = np.array([[0, 1, phi], [0, 1, -phi], [1, phi, 0], [1, -phi, 0], [phi, 0, 1], [-phi, 0, 1]], float).T
    ico /= np.linalg.norm(ico, axis=0, keepdims=True)
    centres = radius_m * np.geomspace(1.0 / 24.0, 1.0 / 1.5, SPHERE_BANDS)
    step = (1.0 / 1.5 * 24.0) ** (1.0 / max(SPHERE_BANDS - 1, 1))
    dirs, wl = [], []
    for c in centres:
        q = rng.standard_normal(4)
        dirs.append(rotation_matrix(tuple(q / np.linalg.norm(q))) @ ico)
        wl.append(c * step ** rng.uniform(-0.5, 0.5, ico.shape[1]))
    dirs_a, wl_a = np.hstack(dirs), np.concatenate(wl)
    k_vec = dirs_a * (2.0 * math.pi / wl_a)[None, :]
    phase = rng.uniform(0.0, 2.0 * math.pi, wl_a.size)
    return k_vec.astype(np.float32), phase.astype(np.float32), np.log2(wl_a).astype(np.float32)
