"""The compiled renderer's fused kernels (sitl_mock/render_kernels.py) against the simpler code they replace, to the
bit: all octaves in one call against the former one-octave kernel (``octave_box`` below, compiled here) called per
octave, the boxes against numpy's reductions, the pads' blend against render_pad.blend_pad, the sky and rounding
against cv2.copyTo and render_effects.finish. Random inputs, with hidden runs, spans at the image's edges and a
print texture's box (its own origin)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sitl_mock import render_kernels as k
from sitl_mock.jit import jit
from sitl_mock.render_effects import finish
from sitl_mock.render_pad import blend_pad
from sitl_mock.render_settings import RenderSettings

pytestmark = pytest.mark.skipif(not k.ENABLED, reason="the compiled kernels are off (OFLOW_JIT=0 or no numba)")

H, W = 48, 64


def octave_box(acc, gn, ge, q, q_seen, r0, r1, c0, c1, a00, a01, a10, a11, sx, sy, beta, tile):
    """One octave on one box, as the compiled renderer added each octave before the fused kernel: acc +=
    clip(beta + q, 0, 1) · tile(A·g + s), bilinear in the periodic tile, coordinates folded per pixel, the pixels
    whose weight from q_seen is 0 skipped."""
    b = np.float32(beta)
    m00, m01, m10, m11 = np.float32(a00), np.float32(a01), np.float32(a10), np.float32(a11)
    s_x, s_y = np.float32(sx), np.float32(sy)
    period = np.float32(k.TILE_PERIOD)
    inv_period = np.float32(1.0 / k.TILE_PERIOD)
    for r in range(r0, r1):
        for c in range(c0, c1):
            if q_seen[r, c] + b <= 0.0:
                continue
            w = q[r, c] + b
            if w <= 0.0:
                continue
            w = min(w, np.float32(1.0))
            x = m00 * gn[r, c] + m01 * ge[r, c] + s_x
            y = m10 * gn[r, c] + m11 * ge[r, c] + s_y
            x -= period * np.floor(x * inv_period)
            y -= period * np.floor(y * inv_period)
            ix = int(x)
            iy = int(y)
            fx = x - np.float32(ix)
            fy = y - np.float32(iy)
            p00, p01 = tile[iy, ix], tile[iy, ix + 1]
            p10, p11 = tile[iy + 1, ix], tile[iy + 1, ix + 1]
            top = p00 + fx * (p01 - p00)
            bot = p10 + fx * (p11 - p10)
            acc[r, c] += w * (top + fy * (bot - top))


OCTAVE_BOX, _ = jit(octave_box, numpy_errors=True)


def scene(seed: int):
    """Ground points (m), q with a peak off-centre, a hidden blob with a run per row, tiles and octave maps."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    gn = ((yy - 20.0) * 0.03 + rng.normal(0.0, 1e-3, (H, W))).astype(np.float32)
    ge = ((xx - 30.0) * 0.03 + rng.normal(0.0, 1e-3, (H, W))).astype(np.float32)
    q = (1.6 - 0.002 * ((yy - 20.0) ** 2 + (xx - 30.0) ** 2)).astype(np.float32)
    hidden = np.zeros((H, W), np.uint8)
    hidden[((yy - 24.0) ** 2 + (xx - 40.0) ** 2) < 60.0] = 1
    hidden[5, 60:] = 1  # a second run in one row, at the edge
    betas = np.array([-0.9, -0.4, 0.1, 0.6, 2.0])
    tiles = [rng.standard_normal((2 * k.TILE_PERIOD + 1, 2 * k.TILE_PERIOD + 1)).astype(np.float32) for _ in betas]
    angles = rng.uniform(0.0, 2.0 * np.pi, len(betas))
    maps = np.array([(np.cos(a) * s, np.sin(a) * s, -np.sin(a) * s, np.cos(a) * s, rng.uniform(0, 256),
                      rng.uniform(0, 256), b) for a, s, b in zip(angles, (900.0, 250.0, 60.0, 15.0, 4.0), betas,
                                                                strict=True)])
    return gn, ge, q, hidden, maps, tiles


def per_octave(acc, gn, ge, q, q_seen, boxes, maps, tiles, origin):
    """The octaves one octave_box call each (what the fused kernel replaces), on views at the acc's origin."""
    r_acc, c_acc = origin
    for i, (r0, r1, c0, c1) in enumerate(boxes.tolist()):
        if r1 > r0:
            a00, a01, a10, a11, sx, sy, beta = maps[i]
            OCTAVE_BOX(acc, gn[r_acc:, c_acc:], ge[r_acc:, c_acc:], q[r_acc:, c_acc:], q_seen[r_acc:, c_acc:],
                       r0 - r_acc, r1 - r_acc, c0 - c_acc, c1 - c_acc, a00, a01, a10, a11, sx, sy, beta, tiles[i])


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("region", [(0, H, 0, W), (7, 40, 3, 29), (10, 30, 50, 64)])
def test_that_all_octaves_in_one_call_add_what_one_call_per_octave_adds(seed, region):
    gn, ge, q, hidden, maps, tiles = scene(seed)
    r0, r1, c0, c1 = region
    use_hidden = region == (0, H, 0, W)  # the ground leaves the opaque marker's pixels out; a print texture not
    mask = hidden if use_hidden else np.zeros_like(hidden)
    boxes = np.empty((len(maps), 4), np.int64)
    k.K_octave_boxes(q, mask, r0, r1, c0, c1, (-maps[:, 6]).astype(np.float32), boxes)
    stacked = np.ascontiguousarray(np.stack([t[:k.OCTAVE_TILE_SIDE, :k.OCTAVE_TILE_SIDE] for t in tiles]))
    fused = np.full((r1 - r0, c1 - c0), 100.0, np.float32)
    k.K_octaves(fused, r0, c0, gn, ge, q, mask, boxes, maps, stacked)
    q_seen = np.where(mask != 0, np.float32(-np.inf), q).astype(np.float32)
    one_by_one = np.full((r1 - r0, c1 - c0), 100.0, np.float32)
    per_octave(one_by_one, gn, ge, q, q_seen, boxes, maps, tiles, (r0, c0))
    np.testing.assert_array_equal(fused, one_by_one)
    assert np.abs(fused - 100.0).max() > 1.0  # the octaves added something


@pytest.mark.parametrize("seed", [0, 1])
def test_that_the_octave_boxes_are_numpys_reductions_of_q_seen(seed):
    _, _, q, hidden, maps, _ = scene(seed)
    neg_betas = (-maps[:, 6]).astype(np.float32)
    boxes = np.empty((len(maps), 4), np.int64)
    k.K_octave_boxes(q, hidden, 0, H, 0, W, neg_betas, boxes)
    q_seen = np.where(hidden != 0, np.float32(-np.inf), q).astype(np.float32)
    for i, t in enumerate(neg_betas):
        rows = np.flatnonzero(q_seen.max(axis=1) > t)
        cols = np.flatnonzero(q_seen.max(axis=0) > t)
        want = (rows[0], rows[-1] + 1, cols[0], cols[-1] + 1) if rows.size else (0, 0, 0, 0)
        assert tuple(boxes[i]) == want


def test_that_the_pads_blend_in_one_pass_as_blend_pad_blends_them():
    rng = np.random.default_rng(3)
    img = rng.uniform(0.0, 255.0, (H, W)).astype(np.float32)
    pads = [((slice(2, 30), slice(5, 40)), [(slice(2, 30), slice(5, 40)), (slice(10, 20), slice(12, 30)),
                                            (slice(11, 15), slice(14, 18))], True),
            ((slice(20, 48), slice(30, 64)), [(slice(20, 48), slice(30, 64))], False)]
    layers, boxes, offsets, pad_layers, pad_boxes, tex_offsets, textures = [], [], [], [0], [], [], []
    lum_parts, keep_parts, tex_parts = [], [], []
    pos = tex_pos = 0
    expected = img.copy()
    for box, layer_boxes, textured in pads:
        pad = []
        for b in layer_boxes:
            shape = (b[0].stop - b[0].start, b[1].stop - b[1].start)
            lum = rng.uniform(0.0, 200.0, shape).astype(np.float32)
            keep = rng.choice(np.array([0.0, 1.0, 0.3, 0.75], np.float32), shape)
            pad.append((b, lum, keep))
            boxes.append((b[0].start, b[0].stop, b[1].start, b[1].stop))
            offsets.append(pos)
            lum_parts.append(lum.reshape(-1))
            keep_parts.append(keep.reshape(-1))
            pos += lum.size
        tex = rng.uniform(-20.0, 20.0, (box[0].stop - box[0].start, box[1].stop - box[1].start)).astype(np.float32)
        blend_pad(expected, pad, box, tex if textured else None)
        layers += pad
        pad_layers.append(len(layers))
        pad_boxes.append((box[0].start, box[0].stop, box[1].start, box[1].stop))
        tex_offsets.append(tex_pos if textured else -1)
        if textured:
            tex_parts.append(tex.reshape(-1))
            tex_pos += tex.size
        textures.append(tex)
    k.K_blend_layers(img, np.array(boxes, np.int64), np.array(offsets, np.int64), np.concatenate(lum_parts),
                     np.concatenate(keep_parts), np.array(pad_layers, np.int64), np.array(pad_boxes, np.int64),
                     np.array(tex_offsets, np.int64), np.concatenate(tex_parts), np.empty(W, np.float32))
    np.testing.assert_array_equal(img, expected)


@pytest.mark.parametrize("gain", [1.0, 1.37])
def test_that_the_sky_and_rounding_in_one_pass_are_copyto_and_finish(gain):
    rng = np.random.default_rng(4)
    img = rng.uniform(-30.0, 290.0, (H, W)).astype(np.float32)
    img[0, :4] = (0.5, 254.5, 255.49, -0.51)  # rounding and clipping edges
    ground = rng.random((H, W)) > 0.2
    settings = RenderSettings(exposure_gain=gain)
    expected = img.copy()
    cv2.copyTo(np.full((H, W), np.float32(settings.sky_dn), np.float32), np.logical_not(ground).view(np.uint8),
               expected)
    expected_u8 = finish(expected, 0.0, settings)
    out = np.empty((H, W), np.uint8)
    k.K_sky_to_u8(img, ground, settings.sky_dn, gain, out)
    np.testing.assert_array_equal(out, expected_u8)
    sky_only = img.copy()
    k.K_sky(sky_only, ground, settings.sky_dn)
    np.testing.assert_array_equal(sky_only[~ground], np.float32(settings.sky_dn))
    np.testing.assert_array_equal(sky_only[ground], img[ground])


def test_that_the_geometry_without_the_rays_is_the_geometry_with_them():
    rng = np.random.default_rng(5)
    n = H * W
    rays = rng.standard_normal((3, n)).astype(np.float32)
    rays /= np.linalg.norm(rays, axis=0)
    rays.setflags(write=False)
    pa = rng.uniform(0.001, 0.01, n).astype(np.float32)
    pa.setflags(write=False)
    r_nb = np.eye(3, dtype=np.float32)
    outs = []
    for write in (True, False):
        d = np.zeros((3, n if write else 0), np.float32)
        arrays = [np.zeros(n, np.float32), np.zeros(n, np.bool_), np.zeros(n, np.float32), np.zeros(n, np.float32),
                  np.zeros(n, np.float32)]
        hits = k.K_frame_geometry(rays, r_nb, pa, 3.0, 1e-4, d, *arrays, write)
        assert hits == int(arrays[1].sum())
        outs.append(arrays)
        if write:
            np.testing.assert_array_equal(d, r_nb @ rays)
    for a, b in zip(*outs, strict=True):
        np.testing.assert_array_equal(a, b)


def test_that_renders_at_once_in_threads_draw_what_renders_one_by_one_draw():
    # The compiled path reuses working arrays between calls (Renderer's pool); calls at once must each get their
    # own (the kernels release the GIL), and a returned frame must not be overwritten by later calls.
    import threading

    from sitl_mock.camera_model import load_camera
    from sitl_mock.pad_layout import load_pad_layout
    from sitl_mock.render import Renderer, Scene, ScenePad
    from sitl_mock.world import Sphere

    from .helpers import state_at

    scene = Scene((0.0, 0.0, 0.0), (Sphere((2.0, 1.0, -2.0), 0.7),),
                  (ScenePad((0.0, 0.0, 0.0), load_pad_layout("board-4m")),))
    renderer = Renderer(load_camera("fisheye-320"), scene)
    states = [state_at((0.3 * i - 3.0, 0.1 * i, -0.5 - 0.4 * i), roll_deg=3.0 * i, yaw_deg=10.0 * i, time_s=0.1 * i)
              for i in range(24)]
    one_by_one = [renderer.render(s) for s in states]
    kept = [f.copy() for f in one_by_one]
    results: dict[int, np.ndarray] = {}

    def work(offset: int) -> None:
        for i in range(offset, len(states), 3):
            results[i] = renderer.render(states[i])

    threads = [threading.Thread(target=work, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60.0)
    assert not any(t.is_alive() for t in threads)
    assert sorted(results) == list(range(len(states)))
    for i, frame in enumerate(one_by_one):
        np.testing.assert_array_equal(frame, kept[i])  # not overwritten by the later calls
        np.testing.assert_array_equal(results[i], frame)
