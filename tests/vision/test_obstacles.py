"""The obstacle sphere fit and clustering on synthetic bearings (pure geometry, no pixels)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.vision.obstacles import ObstacleConfig, SphereFit, _clusters, fit_sphere_flow


def _sphere_tracks(centre: np.ndarray, radius: float, displacement: np.ndarray, n: int, seed: int = 0
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Bearings (camera at the origin, then moved by ``displacement``) of n points on the visible cap of a
    sphere, in units where h1 = 1."""
    rng = np.random.default_rng(seed)
    dist = float(np.linalg.norm(centre))
    axis = centre / dist
    beta = math.asin(radius / dist)
    t1 = np.cross(axis, [1.0, 0.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(axis, t1)
    ang = beta * 0.9 * np.sqrt(rng.uniform(0, 1, n))
    phi = rng.uniform(0, 2 * math.pi, n)
    rays = (np.cos(ang)[:, None] * axis + np.sin(ang)[:, None] * (np.cos(phi)[:, None] * t1
                                                                  + np.sin(phi)[:, None] * t2))
    pc = rays @ centre
    rng_ = pc - np.sqrt(pc * pc - dist * dist + radius * radius)
    pts = rays * rng_[:, None]
    q = pts - displacement
    return rays, q / np.linalg.norm(q, axis=1, keepdims=True)


@pytest.mark.parametrize("off_axis_deg", [0.0, 30.0])
def test_that_the_sphere_fit_recovers_ddot_over_d_from_exact_bearings(off_axis_deg):
    a = math.radians(off_axis_deg)
    centre = 0.5 * np.array([0.0, math.sin(a), math.cos(a)])  # half the height below/beside the camera
    radius, dt = 0.1, 1 / 30
    v = np.array([0.02, -0.01, 0.3])  # h1 = 1: u = v dt
    u = v * dt
    p1, p2 = _sphere_tracks(centre, radius, u, 30)
    fit = fit_sphere_flow(p1, p2, u, dt, ObstacleConfig())
    assert fit is not None
    moved = centre - u
    c2 = float(np.linalg.norm(moved))
    truth = (c2 - float(np.linalg.norm(centre))) / (dt * (c2 - radius))
    assert abs(fit.rate_1_s / truth - 1.0) < 0.02, (fit.rate_1_s, truth)
    assert math.degrees(math.acos(min(1.0, float(fit.bearing @ (moved / c2))))) < 2.0
    assert fit.rms_rad < 5e-4  # β comes from the tracks' spread (here 0.9 of the cap), not fitted


def test_that_the_misfit_is_the_angle_between_the_track_and_the_sphere_model():
    rng = np.random.default_rng(3)
    p1 = rng.normal(size=(20, 3)) + np.array([0.0, 0.0, 3.0])
    p1 /= np.linalg.norm(p1, axis=1, keepdims=True)
    p2 = p1 + rng.normal(0, 0.01, (20, 3))
    p2 /= np.linalg.norm(p2, axis=1, keepdims=True)
    u = np.array([0.01, 0.0, 0.02])
    fit = SphereFit(np.array([0.05, 0.0, 0.6]), 0.2, np.array([0.0, 0.0, 1.0]), 0.0, 0.3, 0.0)
    # Direct form: |p2 × normalize(X − u)|, X the first hit of each ray on the sphere.
    pc = p1 @ fit.centre
    r = pc - np.sqrt(np.maximum(pc * pc - fit.centre @ fit.centre + fit.radius ** 2, 0.0))
    x = r[:, None] * p1 - u
    direct = np.linalg.norm(np.cross(p2, x / np.linalg.norm(x, axis=1, keepdims=True)), axis=1)
    assert np.allclose(fit.misfit(p1, p2, u), direct, atol=1e-12)


def test_that_clusters_are_single_linkage_groups_in_order_of_their_first_member():
    def unit(deg_x: float, deg_y: float) -> np.ndarray:
        v = np.array([math.tan(math.radians(deg_x)), math.tan(math.radians(deg_y)), 1.0])
        out: np.ndarray = v / float(np.linalg.norm(v))
        return out

    # A chain 0-2-4 (links of 8°, ends 16° apart), a separate pair 1-3 at 40°, and a loner 5.
    p = np.array([unit(0, 0), unit(40, 0), unit(8, 0), unit(40, 5), unit(16, 0), unit(-40, -40)])
    groups = _clusters(p, math.cos(math.radians(12.0)))
    assert [g.tolist() for g in groups] == [[0, 2, 4], [1, 3], [5]]
    assert _clusters(np.zeros((0, 3)), 0.9) == []
