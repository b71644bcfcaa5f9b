"""The ground-flow fit on synthetic bearings (pure geometry, no pixels): exact model, robustness, validity."""

from __future__ import annotations

import numpy as np
import pytest

from offboard.vision.ground import GroundFitConfig, depth_scale, fit_ground_flow


def _ground_bearings(h: float, displacement: np.ndarray, n: int, seed: int = 0, max_off_nadir_deg: float = 70.0):
    """Bearings (NED) of n random ground points from a camera h above the ground, before and after it moves
    by ``displacement`` (NED m)."""
    rng = np.random.default_rng(seed)
    r = h * np.tan(np.radians(max_off_nadir_deg)) * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    pts = np.column_stack([r * np.cos(a), r * np.sin(a), np.full(n, h)])  # camera → point, NED
    p1 = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    q = pts - displacement
    p2 = q / np.linalg.norm(q, axis=1, keepdims=True)
    return p1, p2


@pytest.mark.parametrize("h", [0.3, 2.0, 20.0])
def test_that_the_fit_recovers_w_exactly_even_for_large_motion(h):
    dt = 1 / 30
    v = np.array([0.8, -0.5, 0.6]) * h  # |w| ≈ 1.1 /s: several degrees of flow per frame
    p1, p2 = _ground_bearings(h, v * dt, 80)
    fit = fit_ground_flow(p1, p2, dt)
    assert fit.valid and fit.n_inliers == 80
    h2 = h - v[2] * dt
    assert np.allclose(fit.w_ned_1_s, v / h2, rtol=1e-6, atol=1e-9)  # w at the second frame


def test_that_the_fit_is_the_papers_flow_model_to_first_order():
    # φ = −(p·η) π_p w with η = e3: synthesize bearings moved by that flow over a tiny dt.
    w = np.array([0.3, -0.2, 0.4])
    dt = 1e-5
    p1, _ = _ground_bearings(1.0, np.zeros(3), 50)
    phi = -(p1[:, 2:3]) * (w - np.sum(p1 * w, axis=1, keepdims=True) * p1)
    p2 = p1 + phi * dt
    p2 /= np.linalg.norm(p2, axis=1, keepdims=True)
    fit = fit_ground_flow(p1, p2, dt)
    assert fit.valid and np.allclose(fit.w_ned_1_s, w, rtol=1e-3)


def test_that_a_third_of_wild_tracks_does_not_move_the_fit():
    h, dt = 5.0, 1 / 30
    v = np.array([1.0, 0.5, 0.5])
    p1, p2 = _ground_bearings(h, v * dt, 90, seed=3)
    rng = np.random.default_rng(4)
    bad = rng.choice(90, 30, replace=False)
    p2[bad] += rng.normal(0, 0.02, (30, 3))
    p2 /= np.linalg.norm(p2, axis=1, keepdims=True)
    fit = fit_ground_flow(p1, p2, dt)
    assert fit.valid
    assert np.linalg.norm(fit.w_ned_1_s - v / (h - v[2] * dt)) < 0.01 * np.linalg.norm(v / h)
    assert not fit.inliers[bad].any()


def test_that_too_few_tracks_or_no_time_make_the_fit_invalid():
    p1, p2 = _ground_bearings(2.0, np.array([0.01, 0, 0]), 10)
    fit = fit_ground_flow(p1, p2, 1 / 30, GroundFitConfig(min_inliers=15))
    assert not fit.valid and fit.w_ned_1_s is None and "ground tracks" in fit.reason
    p1, p2 = _ground_bearings(2.0, np.array([0.01, 0, 0]), 40)
    assert not fit_ground_flow(p1, p2, 0.0).valid


def test_that_points_above_the_horizon_are_not_used_as_ground():
    p1, p2 = _ground_bearings(2.0, np.array([0.02, 0, 0]), 40)
    up = np.array([[1.0, 0.0, -0.3]]) / np.linalg.norm([1.0, 0.0, -0.3])
    fit = fit_ground_flow(np.vstack([p1, up]), np.vstack([p2, up]), 1 / 30)
    assert fit.valid and not fit.used[-1]


def test_that_depth_scale_is_one_on_the_ground_and_below_one_for_closer_points():
    h, dt = 4.0, 1 / 30
    d = np.array([1.0, 0.0, 0.3]) * dt
    p1, p2 = _ground_bearings(h, d, 20)
    u = d / h
    assert np.allclose(depth_scale(p1, p2, u), 1.0, atol=1e-6)
    # A point at half the ground's range along the same bearing.
    q1 = p1[0] * (h / p1[0, 2]) * 0.5
    q2 = (q1 - d) / np.linalg.norm(q1 - d)
    assert abs(depth_scale(p1[:1], q2[None, :], u)[0] - 0.5) < 1e-6
