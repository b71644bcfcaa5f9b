"""The renderer's shortcuts against the exact computations they stand for: each is switched off (its bound
made uninformative) and the picture must not change beyond 8-bit rounding of float differences.

The shortcuts both of the renderer's paths take (sitl_mock/render.py: the numpy/OpenCV reference and the compiled
kernels) are checked on each (``render_path``); those only the reference has (the clamp instead of the fold, the
atlas, the octaves cut around a hole) on the reference (``reference_path``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_mock import render as render_module
from sitl_mock import render_ground, render_kernels
from sitl_mock.camera_model import load_camera
from sitl_mock.pad_layout import load_pad_layout
from sitl_mock.render import Renderer, RenderSettings, Scene, ScenePad
from sitl_mock.world import Sphere
from tests.render.helpers import state_at

# (camera, marker side m, position NED m, roll, pitch, yaw deg): the marker near the centre, at an edge, tilted.
MARKER_VIEWS = [
    ("fisheye-320", 3.0, (0.3, -0.2, -0.4), 4.0, -3.0, 20.0),
    ("fisheye-320", 3.0, (-0.8, 0.5, -1.2), 15.0, 5.0, 60.0),
    ("fisheye-320", 3.0, (2.5, -1.0, -3.0), -10.0, 12.0, 130.0),
    ("fisheye-320", 3.0, (-6.0, 3.0, -10.0), 20.0, -15.0, 250.0),
    ("fisheye-320", 3.0, (4.0, 4.0, -19.0), 0.0, 0.0, 0.0),
    ("pinhole-320", 0.5, (0.1, 0.05, -1.0), 3.0, 2.0, 10.0),
    ("pinhole-320", 0.5, (0.6, -0.4, -4.0), -8.0, 6.0, 200.0),
]


@pytest.fixture(params=["reference", "compiled"])
def render_path(request, monkeypatch):
    """Each test using it runs on both of the renderer's paths (renderers built inside the test)."""
    if request.param == "compiled" and not render_kernels.ENABLED:
        pytest.skip("the compiled kernels are off (OFLOW_JIT=0 or no numba)")
    monkeypatch.setattr(render_kernels, "ENABLED", request.param == "compiled")
    return request.param


@pytest.fixture
def reference_path(monkeypatch):
    monkeypatch.setattr(render_kernels, "ENABLED", False)


def record_layers(monkeypatch, r):
    """Every layer the first marker's layer function returns (the path's own: both give image boxes here, where
    the marker is printed on the ground and computed on the whole image)."""
    layers = []
    name = "layer_compiled" if render_kernels.ENABLED else "layer"
    original = getattr(r.patches[0], name)

    def recording(*args):
        layers.append(original(*args))
        return layers[-1]

    monkeypatch.setattr(r.patches[0], name, recording)
    return layers


@pytest.mark.parametrize(("camera", "marker_size_m", "position", "roll", "pitch", "yaw"), MARKER_VIEWS)
def test_that_the_marker_reach_bound_leaves_out_no_pixel_the_exact_test_keeps(
    camera, marker_size_m, position, roll, pitch, yaw, monkeypatch, render_path
):
    r = Renderer(load_camera(camera), Scene((0.0, 0.0, 0.0)), RenderSettings(marker_size_m=marker_size_m))
    state = state_at(position, roll, pitch, yaw)
    patch = r.patches[0]
    reach_max = patch.patch_half_m + 0.5 * patch.max_footprint_m
    assert patch.reach(-position[2], math.hypot(position[0], position[1])) < 0.1 * reach_max  # a real bound
    fast_layers = record_layers(monkeypatch, r)
    fast = r.render(state).astype(int)
    monkeypatch.setattr(patch, "reach", lambda height, r_target: reach_max)  # the exact test decides alone
    exact_layers = record_layers(monkeypatch, r)
    exact = r.render(state).astype(int)
    (fast_box, _, _), (exact_box, _, exact_keep) = fast_layers[-1], exact_layers[-1]
    # Every pixel the marker covers at all (1 − α < 1) lies in the box the bound gave.
    rows, cols = np.nonzero(exact_keep < 1.0)
    rows, cols = rows + exact_box[0].start, cols + exact_box[1].start
    assert rows.size > 0
    assert fast_box[0].start <= rows.min() and rows.max() < fast_box[0].stop
    assert fast_box[1].start <= cols.min() and cols.max() < fast_box[1].stop
    diff = np.abs(fast - exact)
    assert diff.max() <= 1 and (diff > 0).mean() < 1e-3


@pytest.mark.parametrize("height_m", [0.3, 1.0, 2.0, 4.0, 15.0])
def test_that_clamping_texel_coordinates_instead_of_folding_them_changes_nothing(height_m, monkeypatch,
                                                                                 reference_path):
    """The fisheye, whose footprints grow towards the edge: the boxes of the fine octaves reach far ground."""
    r = Renderer(load_camera("fisheye-320"), Scene((0.4, -0.3, 0.0)), RenderSettings(marker_size_m=3.0))
    state = state_at((0.0, 0.0, -height_m), 8.0, -5.0, 35.0)
    folds = []
    sample = render_ground.sample_tile

    def recording(tile, mx, my, fold=True):
        folds.append(fold)
        return sample(tile, mx, my, fold)

    monkeypatch.setattr(render_ground, "sample_tile", recording)
    clamped = r.render(state).astype(int)
    n_clamped = sum(folds)
    folds.clear()
    monkeypatch.setattr(r.ground_texture, "weighted_radius", lambda height, beta: math.inf)  # no bound: fold
    folded = r.render(state).astype(int)
    assert sum(folds) > n_clamped  # the clamp replaced some folds here ...
    diff = np.abs(clamped - folded)  # ... and changes no pixel beyond rounding
    assert diff.max() <= 1 and (diff > 0).mean() < 1e-3


@pytest.mark.parametrize("camera", ["fisheye-320", "pinhole-320"])
def test_that_culling_spheres_by_block_misses_no_hit(camera, monkeypatch, render_path):
    spheres = (Sphere((2.0, 1.0, -3.0), 0.8), Sphere((-1.5, -2.5, -1.0), 0.5), Sphere((0.5, 0.2, -6.0), 1.5),
               Sphere((9.0, -7.0, -2.0), 2.0))
    r = Renderer(load_camera(camera), Scene((500.0, 500.0, 0.0), spheres))
    states = [state_at((0.0, 0.0, -8.0), 0.0, 0.0, 0.0), state_at((1.0, -0.5, -4.0), 25.0, -10.0, 70.0),
              state_at((-2.0, 2.0, -2.5), -15.0, 20.0, 200.0)]
    culled = [r.render(s) for s in states]
    monkeypatch.setattr(r.spheres, "cull_radius", math.pi)  # every block may hold every sphere
    for s, frame in zip(states, culled, strict=True):
        np.testing.assert_array_equal(frame, r.render(s))


def test_that_the_atlas_reads_each_level_as_clamping_to_its_border_would(reference_path):
    # A 4×4 marker of 0.375 m: 6 cells of 64 texels, so a texel is 2^−10 m and ground ↔ texel scaling is exact.
    r = Renderer(load_camera("pinhole-320"), Scene((0.0, 0.0, 0.0)), RenderSettings(marker_size_m=0.375))
    patch = r.patches[0]
    assert patch.texel_m == 2.0**-10
    levels = patch.levels
    size0, n = levels[0].shape[0], len(levels)
    rng = np.random.default_rng(3)
    shape = (60, 80)
    # Level-0 coordinates on a 1/64 grid (exact in float32 at every level's scale and offset, so both ways give
    # the same bilinear weights) from far outside the patch to far beyond it; levels over the whole pyramid.
    col = (np.round(rng.uniform(-2.0 * size0, 3.0 * size0, shape) * 64.0) / 64.0).astype(np.float32)
    row = (np.round(rng.uniform(-2.0 * size0, 3.0 * size0, shape) * 64.0) / 64.0).astype(np.float32)
    level = rng.uniform(0.0, n - 1.0, shape).astype(np.float32)
    level[0, :4] = (0.0, 1.0, n - 2.0, n - 1.0)
    texel = patch.texel_m
    ge, gn = col * np.float32(texel), -row * np.float32(texel)  # col = ge/texel + 0, row = −gn/texel + 0
    got = patch.sample_atlas(level, ge, gn, 0.0, 0.0)
    # The reference: levels ⌊level⌋ (at most n − 2) and the next, each read with its own white border.
    lv = np.minimum(np.floor(level), n - 2).astype(int)
    frac = level - lv
    want = np.empty(shape, np.float32)
    for k in range(n - 1):
        sel = lv == k
        lower = patch.sample_level(k, ge, gn, 0.0, 0.0)
        upper = patch.sample_level(k + 1, ge, gn, 0.0, 0.0)
        want[sel] = (lower + frac * (upper - lower))[sel]
    np.testing.assert_allclose(got, want, atol=1e-3)
    assert np.ptp(want) > 100.0  # the samples span ink and paper, not just the white outside


@pytest.mark.parametrize("camera", ["fisheye-320", "pinhole-320"])
def test_that_drawing_nested_markers_only_within_their_outer_markers_box_changes_nothing(camera, monkeypatch,
                                                                                          render_path):
    pad = ScenePad((0.3, -0.2, 0.0), load_pad_layout("board-4m"))
    r = Renderer(load_camera(camera), Scene((0.3, -0.2, 0.0), (), (pad,)), RenderSettings())
    assert [p.parent for p in r.patches] == [None, 0, 1, 0, 0, 0, 0]
    states = [state_at((0.3, -0.2, -h), 3.0, -2.0, 25.0) for h in (0.16, 0.4, 1.5, 6.0, 18.0)]
    states.append(state_at((-4.0, 3.0, -5.0), 10.0, 5.0, 100.0))
    fast = [r.render(s) for s in states]
    for p in r.patches:
        monkeypatch.setattr(p, "parent", None)  # every marker searched for on the whole image
    for s, frame in zip(states, fast, strict=True):
        np.testing.assert_array_equal(frame, r.render(s))


@pytest.mark.parametrize(("camera", "height_m"), [("fisheye-320", 0.16), ("fisheye-320", 0.4), ("fisheye-320", 1.5),
                                                  ("fisheye-320", 4.0), ("pinhole-320", 3.5), ("pinhole-320", 5.0)])
def test_that_leaving_out_the_ground_under_an_opaque_marker_changes_nothing(camera, height_m, monkeypatch,
                                                                            reference_path):
    pad = ScenePad((0.3, -0.2, 0.0), load_pad_layout("board-4m"))
    r = Renderer(load_camera(camera), Scene((0.3, -0.2, 0.0), (), (pad,)), RenderSettings())
    state = state_at((0.1, -0.1, -height_m), 3.0, -2.0, 25.0)
    holes = []
    original = render_module._opaque_box

    def recording(box, opaque):
        holes.append(original(box, opaque))
        return holes[-1]

    monkeypatch.setattr(render_module, "_opaque_box", recording)
    cut = r.render(state).astype(int)
    assert any(h is not None for h in holes)  # the octaves were cut around a hole here ...
    monkeypatch.setattr(render_module, "_opaque_box", lambda box, opaque: None)
    whole = r.render(state).astype(int)
    diff = np.abs(cut - whole)  # ... and that changes no pixel beyond rounding
    assert diff.max() <= 1 and (diff > 0).mean() < 1e-3


def test_that_testing_sibling_markers_together_first_changes_no_pixel(monkeypatch, render_path):
    """A pad of several top-level markers (each with nested ones) and the board: each marker's box found within
    the one test of its siblings' common rectangle gives the same frames as each marker tested alone."""
    from sitl_mock.pad_layout import PadLayout, PadMarker

    grid = PadLayout("grid", "DICT_4X4_250", (
        PadMarker(45, 1.2, (0.8, -0.8)), PadMarker(16, 1.2, (0.8, 0.8)), PadMarker(59, 1.2, (-0.8, -0.8)),
        PadMarker(130, 0.12, (0.8, -0.8)), PadMarker(7, 0.3, (0.0, 0.0)), PadMarker(8, 0.12, (-0.8, 0.8))))
    scene = Scene((0.0, 0.0, 0.0), (), (ScenePad((0.3, -0.2, 0.0), load_pad_layout("board-4m")),
                                       ScenePad((6.0, 2.0, 0.0), grid)))
    r = Renderer(load_camera("fisheye-320"), scene, RenderSettings())
    assert r._siblings  # there are groups to test together
    states = [state_at((n, e, -h), 4.0, -3.0, 30.0)
              for n, e, h in ((0.3, -0.2, 0.2), (0.2, 0.0, 1.0), (3.0, 1.0, 3.0), (6.5, 1.5, 0.6), (6.0, 2.0, 2.0),
                              (-3.0, -2.0, 7.0), (2.0, 1.0, 16.0))]
    grouped = [r.render(s) for s in states]
    monkeypatch.setattr(r, "_siblings", {})
    for s, frame in zip(states, grouped, strict=True):
        np.testing.assert_array_equal(frame, r.render(s))


@pytest.mark.parametrize("seed", [0, 1, 7, 12345])
def test_that_the_tiles_from_the_real_fft_are_those_of_the_complex_one(seed):
    n = render_ground.TILE_TEXELS
    tile = render_ground.band_limited_tile(np.random.default_rng(seed))
    white = np.random.default_rng(seed).standard_normal((n, n))
    f = np.fft.fftfreq(n)
    lf = np.log2(np.maximum(np.hypot(f[:, None], f[None, :]), 1e-9))
    lo, hi, shoulder = math.log2(1 / 16), math.log2(1 / 4), 0.5
    win = np.clip(np.minimum(lf - (lo - shoulder), (hi + shoulder) - lf) / shoulder, 0.0, 1.0)
    exact = np.real(np.fft.ifft2(np.fft.fft2(white) * (0.5 - 0.5 * np.cos(np.pi * win))))
    exact = ((exact - exact.mean()) / exact.std()).astype(np.float32)
    assert tile.shape == (2 * n + 1, 2 * n + 1)
    # Bit for bit on the machine this was written on; float rounding elsewhere may differ in the last bit.
    np.testing.assert_allclose(tile[:n, :n], exact, rtol=0.0, atol=1e-6)
