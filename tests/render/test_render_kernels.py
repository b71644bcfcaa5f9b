"""The renderer's compiled path (sitl_mock/render_kernels.py, numba) against its numpy/OpenCV reference: the same
frames but for rounding — |Δ| ≤ 1 DN on ≥ 99.9 % of the pixels and ≤ 3 DN anywhere — over descents onto the
pads (pinhole and fisheye; far, near and on the pad; spheres in view; ground only; the lens's sky)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sitl_mock import render_kernels
from sitl_mock.camera_model import load_camera
from sitl_mock.pad_layout import load_pad_layout
from sitl_mock.render import Renderer, RenderSettings, Scene, ScenePad
from sitl_mock.world import Sphere
from tests.render.helpers import state_at

pytestmark = pytest.mark.skipif(not render_kernels.ENABLED, reason="the compiled kernels are off (OFLOW_JIT=0 or "
                                                                   "no numba)")

SPHERES = (Sphere((3.0, 1.5, -3.0), 0.8), Sphere((-2.5, -2.0, -2.0), 0.6), Sphere((1.0, -3.5, -5.0), 1.2),
           Sphere((1.5, 0.5, -1.0), 0.5))


def descent(n: int, target=(0.0, 0.0)) -> list:
    """A descent from 20 m to 0.15 m drifting onto the target with the attitude swinging (as tools/bench_render)."""
    out = []
    for i in range(n):
        f = i / (n - 1)
        h = 20.0 * (0.15 / 20.0) ** f
        k = 0.4 * h
        out.append(state_at((target[0] - k, target[1] + 0.5 * k, -h), 20.0 * math.sin(7.0 * f),
                            15.0 * math.cos(5.0 * f), 90.0 * f, time_s=i / 30.0))
    return out


def compare(r: Renderer, states, monkeypatch) -> tuple[int, float]:
    """Each state rendered both ways: the worst |Δ| and the largest fraction of a frame's pixels off by > 1 DN."""
    worst, frac = 0, 0.0
    for s in states:
        compiled = r.render(s).astype(int)
        with monkeypatch.context() as m:
            m.setattr(render_kernels, "ENABLED", False)
            reference = r.render(s).astype(int)
        d = np.abs(compiled - reference)
        worst = max(worst, int(d.max()))
        frac = max(frac, float((d > 1).mean()))
    return worst, frac


@pytest.mark.parametrize("camera", ["fisheye-320", "pinhole-320"])
@pytest.mark.parametrize("layout", ["cross-4m", "board-4m", None])
def test_that_compiled_frames_match_the_reference_over_a_descent_onto_the_pad(camera, layout, monkeypatch):
    pads = () if layout is None else (ScenePad((0.0, 0.0, 0.0), load_pad_layout(layout)),)
    r = Renderer(load_camera(camera), Scene((0.0, 0.0, 0.0), SPHERES, pads), RenderSettings(marker_size_m=0.5))
    worst, frac = compare(r, descent(16), monkeypatch)
    assert worst <= 3
    assert frac <= 1e-3


@pytest.mark.parametrize("camera", ["fisheye-320", "pinhole-320"])
def test_that_compiled_frames_match_on_ground_only_grazing_and_beside_a_sphere(camera, monkeypatch):
    """No pad in view (ground, spheres), a grazing view with the horizon, a sphere filling much of the view."""
    r = Renderer(load_camera(camera), Scene((400.0, 400.0, 0.0), SPHERES), RenderSettings())
    states = [state_at((0.0, 0.0, -h), 5.0, -4.0, 30.0) for h in (0.2, 1.0, 4.0, 12.0, 30.0)]
    states += [state_at((-6.0, 2.0, -2.0), 70.0, 10.0, 45.0), state_at((1.5, 0.5, -2.2), 0.0, 0.0, 0.0),
               state_at((0.0, 0.0, 0.5), 0.0, 0.0, 0.0)]  # the last below the ground plane: sky only
    worst, frac = compare(r, states, monkeypatch)
    assert worst <= 3
    assert frac <= 1e-3


def test_that_compiled_frames_match_with_the_sensor_effects_and_a_second_pad(monkeypatch):
    pads = (ScenePad((0.0, 0.0, 0.0), load_pad_layout("board-4m")),
            ScenePad((6.0, -2.0, 0.0), load_pad_layout("single-4m")))
    settings = RenderSettings(noise_sigma_dn=2.0, blur_sigma_px=0.7, exposure_gain=1.1, exposure_flicker=0.05)
    r = Renderer(load_camera("fisheye-320"), Scene((0.0, 0.0, 0.0), SPHERES, pads), settings)
    worst, frac = compare(r, descent(8, (3.0, -1.0)), monkeypatch)
    assert worst <= 3
    assert frac <= 1e-3


def test_that_without_numba_or_with_oflow_jit_0_the_reference_renders():
    """OFLOW_JIT=0: no kernel is compiled and the renderer draws with numpy/OpenCV (the plain-Python kernels would
    take seconds a frame)."""
    code = ("from sitl_mock import render_kernels as k; from sitl_mock.camera_model import load_camera; "
            "from sitl_mock.render import Renderer, Scene; from tests.render.helpers import state_at; "
            "assert not k.ENABLED; "
            "f = Renderer(load_camera('fisheye-320'), Scene((0.0, 0.0, 0.0))).render(state_at((0.1, 0.0, -2.0))); "
            "assert f.shape == (240, 320) and f.std() > 5")
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "OFLOW_JIT": "0", "PYTHONPATH": str(root)}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=root, timeout=120)


@pytest.mark.parametrize("camera", ["fisheye-320", "pinhole-320"])
def test_that_skipping_what_a_later_opaque_marker_covers_changes_no_pixel(camera, monkeypatch):
    """The compiled layers leave out the pixels a nested marker's opaque square covers: the same frames."""
    from sitl_mock import render as render_module

    r = Renderer(load_camera(camera), Scene((0.0, 0.0, 0.0), SPHERES, (ScenePad((0.0, 0.0, 0.0),
                                                                                load_pad_layout("cross-4m")),)))
    states = descent(12)
    skipping = [r.render(s) for s in states]
    monkeypatch.setattr(render_module, "_SKIP_HIDDEN", False)
    for s, frame in zip(states, skipping, strict=True):
        np.testing.assert_array_equal(frame, r.render(s))
