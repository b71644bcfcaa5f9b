"""Theorem 2 of Rosa et al. 2014 on the ideal model: obstacles, u = u_L + u_D + u_R.

- The fig. 2 scenarios (configs/scenarios/fig2) and the cluttered ones (configs/ideal/cluttered) land
  without touching a sphere, with the paper's gains and with the product's; along the paper's flights the
  storage function L_o = k|ξ| + |v|²/2 + Σφ_i (A.16) never increases, and the divergence integral γ̄_i
  equals ln(d_i(t)/d_i(0)) (eq. 7).
- An undesired equilibrium (ξ*, 0) ∈ E_u behind a single sphere, found by Newton's method on the closed loop
  (the law's own code) with d(0) held fixed: it lies on the line through the target and the sphere's centre
  with γ = −k/k_R (A.18, A.20); the paper's B (A.21) has the eigenvalues (A.23); the closed loop's numerical
  position Jacobian has them too — with the distance to the sphere's *centre*, d + r, in the two tangential
  ones (the bearing to a sphere turns with 1/(d + r); the paper's d is exact for a point obstacle, checked
  with r → 0) — and the full 6×6 linearization has an eigenvalue with positive real part: E_u is unstable.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from offboard.config import config_dir, load_law
from offboard.law import LawGains, acceleration
from offboard.sim.pointmass import PointMassConfig, PointMassEnd, fly_scenario, ideal_measurements
from sitl_mock.scenario import load_scenario
from sitl_mock.world import Sphere

FIG2 = sorted((config_dir() / "scenarios" / "fig2").glob("*.yaml"))
CLUTTERED = sorted((config_dir() / "ideal" / "cluttered").glob("*.yaml"))
PAPER = load_law("paper")
PRODUCT = load_law("product")


def _config(path: Path) -> PointMassConfig:
    sc = load_scenario(path)
    return PointMassConfig(gear_height_m=sc.vehicle.gear_height_m, vehicle_radius_m=sc.vehicle.radius_m,
                           time_limit_s=sc.time_limit_s, record_every_s=0.0)


def test_that_there_are_fig2_scenarios():
    assert len(FIG2) >= 5


@pytest.mark.parametrize("law", [PAPER, PRODUCT], ids=lambda law: law.name)
@pytest.mark.parametrize("path", FIG2 + CLUTTERED, ids=lambda p: p.stem)
def test_that_the_fig2_scenarios_land_without_collision(path, law):
    f = fly_scenario(load_scenario(path), law, _config(path))
    assert f.end is PointMassEnd.TOUCHDOWN, f.end
    assert f.min_clearance_m is not None and f.min_clearance_m > 0.0  # vehicle sphere never touched one
    assert f.touchdown_vertical_speed_m_s is not None and f.touchdown_vertical_speed_m_s < 0.5


def _storage_with_obstacles(g: LawGains, sample, spheres, d0) -> float:
    xi, v = sample.position_ned_m, sample.velocity_ned_m_s
    total = g.k_m_s * math.hypot(*xi) + 0.5 * sum(x * x for x in v)
    for s, d_start in zip(spheres, d0, strict=True):
        d = math.dist(xi, s.center_ned_m) - s.radius_m
        if d < d_start:  # φ_i (11): k_R (d (γ − 1) + d(0)), γ = ln(d/d(0))
            total += g.k_r_m_s2 * (d * (math.log(d / d_start) - 1.0) + d_start)
    return total


@pytest.mark.parametrize("path", FIG2, ids=lambda p: p.stem)
def test_that_the_obstacle_storage_function_never_increases_and_gamma_is_the_log_distance_ratio(path):
    sc = load_scenario(path)
    f = fly_scenario(sc, PAPER, _config(path))
    d0 = [math.dist(sc.start.position_ned_m, s.center_ned_m) - s.radius_m for s in sc.obstacles]
    values = [_storage_with_obstacles(PAPER.gains, s, sc.obstacles, d0) for s in f.trajectory]
    assert max(b - a for a, b in itertools.pairwise(values)) <= 1e-9 * values[0]
    assert values[-1] < values[0]
    for s in f.trajectory[:: max(1, len(f.trajectory) // 50)]:
        for i, o in enumerate(sc.obstacles):
            d = math.dist(s.position_ned_m, o.center_ned_m) - o.radius_m
            assert s.gamma_bar[i] == pytest.approx(math.log(d / d0[i]), abs=1e-7)


# --- the undesired equilibrium --------------------------------------------------------------------------


def _closed_loop(g: LawGains, xi: np.ndarray, v: np.ndarray, sphere: Sphere, d0: float) -> np.ndarray:
    """ξ̈ of the closed loop (law's code, ideal measurements), γ̄ = ln(d(ξ)/d(0)) with d(0) held fixed."""
    m = ideal_measurements(0.0, (xi[0], xi[1], xi[2]), (v[0], v[1], v[2]), [sphere])
    d = float(np.linalg.norm(np.array(sphere.center_ned_m) - xi)) - sphere.radius_m
    return np.array(acceleration(g, m, {0: math.log(d / d0)}).accel_ned_m_s2)


def _jacobian(fun, x: np.ndarray, eps: float) -> np.ndarray:
    cols = []
    for j in range(len(x)):
        e = np.zeros_like(x)
        e[j] = eps
        cols.append((fun(x + e) - fun(x - e)) / (2.0 * eps))
    return np.array(cols).T


def _newton(g: LawGains, guess: np.ndarray, sphere: Sphere, d0: float) -> np.ndarray:
    """Damped Newton on F(ξ) = ξ̈(ξ, v = 0) = 0, keeping ξ outside the sphere."""
    zero = np.zeros(3)

    def residual(x: np.ndarray) -> np.ndarray:
        return _closed_loop(g, x, zero, sphere, d0)

    x = guess
    for _ in range(100):
        f = residual(x)
        if np.linalg.norm(f) < 1e-12:
            return x
        step = np.linalg.solve(_jacobian(residual, x, 1e-7), -f)
        t = 1.0
        while t > 1e-6:
            y = x + t * step
            outside = np.linalg.norm(np.array(sphere.center_ned_m) - y) > sphere.radius_m
            if outside and np.linalg.norm(residual(y)) < np.linalg.norm(f):
                break
            t *= 0.5
        x = y
    raise AssertionError(f"Newton did not converge: |F| = {np.linalg.norm(residual(x)):.3g}")


SPHERE_CENTRE = (-4.0, 1.0, -3.0)


def _equilibrium_case(k_r: float, d_star: float, radius: float):
    """Gains, sphere, d(0) for which an equilibrium exists d_star from the sphere, and Newton's solution."""
    g = LawGains(k_r_m_s2=k_r)  # the paper's k = 1, λ = 1, k_D = 1
    sphere = Sphere(SPHERE_CENTRE, radius)
    # γ = ln(d/d0) must reach −k/k_R: with k_R ≪ k that is d(0) ≫ d — the vehicle came from far away.
    d0 = d_star * math.exp(g.k_m_s / k_r)
    c = np.array(SPHERE_CENTRE)
    u = c / np.linalg.norm(c)
    off_line = np.cross(u, [0.0, 0.0, 1.0])
    guess = c + u * (radius + 1.6 * d_star) + 0.2 * d_star * off_line / np.linalg.norm(off_line)
    return g, sphere, d0, _newton(g, guess, sphere, d0)


CASES = [(0.1, 0.5, 1.0), (0.5, 0.6, 1.0), (0.1, 0.5, 1e-4)]  # (k_R, d at the equilibrium, radius)


@pytest.mark.parametrize(("k_r", "d_star", "radius"), CASES)
def test_that_the_equilibrium_lies_behind_the_sphere_with_gamma_minus_k_over_kr(k_r, d_star, radius):
    g, sphere, d0, xi = _equilibrium_case(k_r, d_star, radius)
    c = np.array(sphere.center_ned_m)
    p = (c - xi) / np.linalg.norm(c - xi)
    assert np.allclose(xi / np.linalg.norm(xi), -p, atol=1e-9)  # ξ*/|ξ*| = ∓p: target, sphere, vehicle aligned
    assert np.linalg.norm(xi) > np.linalg.norm(c)  # the sphere is between the vehicle and the target
    d = np.linalg.norm(c - xi) - radius
    assert d == pytest.approx(d_star, rel=1e-9)
    assert math.log(d / d0) == pytest.approx(-g.k_m_s / g.k_r_m_s2, rel=1e-9)  # γ = −k/k_R


def _a23(g: LawGains, xi_norm: float, d: float) -> list[float]:
    lam = -g.k_m_s * (1.0 / xi_norm - 1.0 / d)
    return sorted([lam, lam, -g.k_r_m_s2 / d])


@pytest.mark.parametrize(("k_r", "d_star", "radius"), CASES)
def test_that_the_papers_b_matrix_has_the_eigenvalues_of_a23(k_r, d_star, radius):
    g, sphere, _, xi = _equilibrium_case(k_r, d_star, radius)
    c = np.array(sphere.center_ned_m)
    n = np.linalg.norm(xi)
    d = np.linalg.norm(c - xi) - radius
    p = (c - xi) / np.linalg.norm(c - xi)
    gamma = -g.k_m_s / g.k_r_m_s2
    pi_xi = np.eye(3) - np.outer(xi, xi) / n**2
    pi_p = np.eye(3) - np.outer(p, p)
    b = -g.k_m_s * pi_xi / n - g.k_r_m_s2 * (pi_p * gamma / d + np.outer(p, p) / d)  # (A.21)
    assert np.sort(np.linalg.eigvals(b).real) == pytest.approx(_a23(g, n, d), rel=1e-9)


@pytest.mark.parametrize(("k_r", "d_star", "radius"), CASES)
def test_that_the_closed_loop_position_block_has_the_eigenvalues_of_a23(k_r, d_star, radius):
    g, sphere, d0, xi = _equilibrium_case(k_r, d_star, radius)
    c = np.array(sphere.center_ned_m)
    n = np.linalg.norm(xi)
    d = np.linalg.norm(c - xi) - radius
    block = _jacobian(lambda x: _closed_loop(g, x, np.zeros(3), sphere, d0), xi, 1e-6 * d)
    eig = np.sort(np.linalg.eigvals(block).real)
    # (A.23) with the centre distance d + r in the tangential pair (exact for a sphere of radius r)
    tangential = -g.k_m_s * (1.0 / n - 1.0 / (d + radius))
    assert eig == pytest.approx(sorted([tangential, tangential, -g.k_r_m_s2 / d]), rel=1e-5)
    assert tangential > 0.0  # two unstable directions across the line
    if radius < 1e-3:  # a point obstacle: (A.23) as printed
        assert eig == pytest.approx(_a23(g, n, d), rel=1e-3)


@pytest.mark.parametrize(("k_r", "d_star", "radius"), CASES)
def test_that_the_full_linearization_is_unstable(k_r, d_star, radius):
    g, sphere, d0, xi = _equilibrium_case(k_r, d_star, radius)
    c = np.array(sphere.center_ned_m)
    n, h = np.linalg.norm(xi), -xi[2]
    d = np.linalg.norm(c - xi) - radius

    def f(state: np.ndarray) -> np.ndarray:
        return np.concatenate([state[3:], _closed_loop(g, state[:3], state[3:], sphere, d0)])

    a = _jacobian(f, np.concatenate([xi, np.zeros(3)]), 1e-6 * d)
    eig = np.linalg.eigvals(a)
    assert max(eig.real) > 0.0
    # Across the line the loop is ẍ = β x − (k/h) ẋ with β the tangential eigenvalue: s = (−k/h + √(k²/h² + 4β))/2.
    beta = -g.k_m_s * (1.0 / n - 1.0 / (d + radius))
    expected = 0.5 * (-g.k_m_s / h + math.sqrt((g.k_m_s / h) ** 2 + 4.0 * beta))
    assert max(eig.real) == pytest.approx(expected, rel=1e-5)
