"""pad_centre_bearing_level: the closed-form normal equations against the SVD least squares they replace."""

from __future__ import annotations

import math

import numpy as np

from offboard.vision.target import _lstsq_level, pad_centre_bearing_level


def _rays(camera_ned_m: np.ndarray, corners_ne_m: np.ndarray) -> np.ndarray:
    p = np.column_stack([corners_ne_m, np.zeros(len(corners_ne_m))]) - camera_ned_m
    out: np.ndarray = p / np.linalg.norm(p, axis=1, keepdims=True)
    return out


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b)))


def test_that_the_level_solution_is_exact_on_synthetic_corners() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        cam = np.array([rng.uniform(-10, 10), rng.uniform(-10, 10), -rng.uniform(0.2, 30.0)])
        corners = rng.uniform(-3.0, 3.0, (4 * int(rng.integers(1, 6)), 2))
        b = pad_centre_bearing_level(_rays(cam, corners), corners)
        assert b is not None
        expected = -cam / np.linalg.norm(cam)
        assert _angle_deg(b, expected) < 1e-6


def test_that_it_agrees_with_the_svd_least_squares_on_noisy_corners() -> None:
    rng = np.random.default_rng(4)
    for _ in range(500):
        cam = np.array([rng.uniform(-10, 10), rng.uniform(-10, 10), -rng.uniform(0.2, 30.0)])
        corners = rng.uniform(-7.0, 7.0, (4 * int(rng.integers(1, 6)), 2)) * rng.choice([0.01, 0.1, 1.0])
        rays = _rays(cam, corners) + rng.normal(0.0, 1e-4, (len(corners), 3))
        b = pad_centre_bearing_level(rays, corners)
        sol = _lstsq_level(rays, corners)
        if not sol[2] > 0.0:
            assert b is None
            continue
        ref = -np.array([sol[0], sol[1], -sol[2]]) / np.linalg.norm(sol)
        assert b is not None
        assert _angle_deg(b, ref) < 1e-4


def test_that_rays_not_pointing_down_or_too_few_give_none() -> None:
    corners = np.array([[1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0]])
    rays = _rays(np.array([0.0, 0.0, -5.0]), corners)
    assert pad_centre_bearing_level(rays[:1], corners[:1]) is None
    up = rays.copy()
    up[0, 2] = -0.5
    assert pad_centre_bearing_level(up, corners) is None
