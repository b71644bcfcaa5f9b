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


def _closer_patch(h: float, displacement: np.ndarray, n: int, depth: float, half_angle_deg: float, seed: int = 5):
    """Bearings of n points around the nadir (within half_angle_deg) at ``depth`` times the ground's range
    along each bearing — a sphere's cap under the camera, as far as the flow can tell — before and after the
    camera moves by ``displacement``."""
    rng = np.random.default_rng(seed)
    r = h * np.tan(np.radians(half_angle_deg)) * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    pts = depth * np.column_stack([r * np.cos(a), r * np.sin(a), np.full(n, h)])
    p1 = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    q = pts - displacement
    return p1, q / np.linalg.norm(q, axis=1, keepdims=True)


def test_that_a_closer_patch_under_the_camera_does_not_pull_the_cold_fit():
    # A fifth of the tracks at half the ground's range under the camera (flow twice the ground's), coherent
    # and noise-free like the ground: an M-estimator started from least squares settles between the two.
    h, dt = 6.0, 1 / 30
    v = np.array([0.6, 0.3, 0.6])
    g1, g2 = _ground_bearings(h, v * dt, 80, seed=7)
    rng = np.random.default_rng(8)
    g2 += rng.normal(0, 3e-4, g2.shape)  # tracking noise, ≈ 0.05 px
    g2 /= np.linalg.norm(g2, axis=1, keepdims=True)
    o1, o2 = _closer_patch(h, v * dt, 20, 0.5, 15.0)
    fit = fit_ground_flow(np.vstack([g1, o1]), np.vstack([g2, o2]), dt)
    alone = fit_ground_flow(g1, g2, dt)  # what the ground's own noise allows
    assert fit.valid and alone.valid
    assert np.linalg.norm(fit.w_ned_1_s - alone.w_ned_1_s) < 0.005 * np.linalg.norm(alone.w_ned_1_s)
    assert not fit.inliers[80:].any()


def test_that_tracks_known_not_to_be_ground_get_no_weight_and_are_never_inliers():
    h, dt = 5.0, 1 / 30
    v = np.array([1.0, 0.5, 0.5])
    p1, p2 = _ground_bearings(h, v * dt, 90, seed=3)
    o1, o2 = _closer_patch(h, v * dt, 30, 0.4, 25.0)
    a1, a2 = np.vstack([p1, o1]), np.vstack([p2, o2])
    not_ground = np.zeros(120, bool)
    not_ground[85:] = True  # the patch and five ground tracks
    fit = fit_ground_flow(a1, a2, dt, not_ground=not_ground)
    alone = fit_ground_flow(p1[:85], p2[:85], dt)
    assert fit.valid and np.allclose(fit.w_ned_1_s, alone.w_ned_1_s, rtol=1e-9)
    assert not fit.inliers[not_ground].any() and fit.n_inliers == 85
    assert np.all(fit.residual_rad[85:90] < 1e-6)  # still measured: ground, so they fit
    assert np.all(fit.residual_rad[90:] > 1e-3)
    # Too few tracks left to fit: the marks are ignored rather than the fit given up.
    few = np.ones(120, bool)
    few[:10] = False
    assert fit_ground_flow(a1, a2, dt, GroundFitConfig(min_inliers=15), not_ground=few).n_inliers > 10
