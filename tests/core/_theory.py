"""Shared helpers of the theorem tests: random starts and the storage function of the (anisotropic) law."""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, replace

from offboard.law import LawGains
from offboard.sim.pointmass import PointMassConfig, PointMassEnd, PointMassSample, simulate

Vec3 = tuple[float, float, float]

# RK4 on the point mass: c = 2 keeps k·dt/h ≤ 2, inside RK4's stability interval (2.78), m = 0.2 lets h change
# by at most ~20 % per step;
# test_pointmass checks that it agrees with a fine step (c = 0.05, m = 0.02).
CFG = PointMassConfig(step_fraction=2.0, motion_fraction=0.2, max_step_s=0.25, time_limit_s=3000.0,
                      record_every_s=0.0)


def random_starts(n: int, seed: int) -> list[tuple[Vec3, Vec3]]:
    """n starts: h0 uniform in 0.5–20 m, horizontal offset uniform over a 20 m disc, speed up to 3 m/s in a
    uniformly random direction (NED)."""
    rng = random.Random(seed)
    out = []
    for _ in range(n):
        h0 = rng.uniform(0.5, 20.0)
        r, th = 20.0 * math.sqrt(rng.random()), rng.uniform(0.0, 2.0 * math.pi)
        speed = 3.0 * rng.random() ** (1.0 / 3.0)
        u = (rng.gauss(0, 1), rng.gauss(0, 1), rng.gauss(0, 1))
        n_u = math.sqrt(sum(x * x for x in u))
        out.append(((r * math.cos(th), r * math.sin(th), -h0), (speed * u[0] / n_u, speed * u[1] / n_u,
                                                                speed * u[2] / n_u)))
    return out


def lambdas(g: LawGains) -> Vec3:
    return (g.lambda_xy_1_s, g.lambda_xy_1_s, g.lambda_z_1_s)


def storage(g: LawGains, s: PointMassSample) -> float:
    """L = k|ξ| + ½ vᵀΛ⁻¹v — the paper's (A.8) when Λ = I; for Λ = diag(λ_xy, λ_xy, λ_z) the weighting Λ⁻¹
    is what makes the bearing term's power cancel: d/dt k|ξ| = k vᵀξ/|ξ| = −vᵀΛ⁻¹(−kΛξ/|ξ|)."""
    lam = lambdas(g)
    v = s.velocity_ned_m_s
    return g.k_m_s * math.hypot(*s.position_ned_m) + 0.5 * sum(v[i] * v[i] / lam[i] for i in range(3))


def storage_rate(g: LawGains, s: PointMassSample) -> float:
    """dL/dt along the closed loop without obstacles: −(k/h) vᵀΛ⁻¹v (the paper's (A.9) when Λ = I)."""
    lam = lambdas(g)
    v = s.velocity_ned_m_s
    return -g.k_m_s / -s.position_ned_m[2] * sum(v[i] * v[i] / lam[i] for i in range(3))


def storage_rate_derivative(g: LawGains, s: PointMassSample) -> float:
    """d/dt of storage_rate: with q = vᵀΛ⁻¹v, f = −k q/h, f' = −k (q'/h − q h'/h²), q' = 2 vᵀΛ⁻¹a, h' = −v_z."""
    lam = lambdas(g)
    v, a, h = s.velocity_ned_m_s, s.accel_ned_m_s2, -s.position_ned_m[2]
    q = sum(v[i] * v[i] / lam[i] for i in range(3))
    dq = 2.0 * sum(v[i] * a[i] / lam[i] for i in range(3))
    return -g.k_m_s * (dq / h - q * -v[2] / (h * h))


def storage_change_predicted(g: LawGains, s0: PointMassSample, s1: PointMassSample) -> float:
    """∫ dL/dt over one step by the cubic Hermite rule (rate and its derivative at both ends; error O(dt⁵))."""
    dt = s1.time_s - s0.time_s
    f0, f1 = storage_rate(g, s0), storage_rate(g, s1)
    d0, d1 = storage_rate_derivative(g, s0), storage_rate_derivative(g, s1)
    return 0.5 * dt * (f0 + f1) + dt * dt / 12.0 * (d0 - d1)


def off_manifold(g: LawGains, s: PointMassSample) -> float:
    """|w − Λb|: how far the flow w = v/h is from its limit Λb (where the law's command vanishes)."""
    p, v = s.position_ned_m, s.velocity_ned_m_s
    h, r, lam = -p[2], math.hypot(*p), lambdas(g)
    return math.sqrt(sum((v[i] / h + lam[i] * p[i] / r) ** 2 for i in range(3)))


@dataclass(frozen=True)
class Converged:
    """A flight continued until w settled on Λb and h then fell by a further factor (SETTLED_DROP)."""

    samples: tuple[PointMassSample, ...]
    ok: bool  # every leg ended by reaching its stop height (not the time limit, not the ground)
    settle_index: int  # first sample from which w stays settled
    steps: int


SETTLED_DROP = 3.0  # how much further h must fall once w has settled (each factor costs ~k/(c·α·h) steps)


def fly_to_convergence(g: LawGains, p0: Vec3, v0: Vec3, settle_tol: float = 0.1,
                       decade: float = SETTLED_DROP) -> Converged:
    """Fly to h ≤ 1 % of h0, then on in legs until |w − Λb| ≤ settle_tol·λ_min held while h fell by the factor
    ``decade``.

    Obstacle-free, so restarting a leg from the previous leg's final state is exact (the law has no state).
    """
    tol = settle_tol * min(lambdas(g))
    samples: list[PointMassSample] = []
    p, v, t0, steps = p0, v0, 0.0, 0
    stop = 1e-2 * -p0[2]
    ok = True
    settle = 0
    for _ in range(30):
        f = simulate(g, p, v, config=replace(CFG, stop_height_m=stop))
        steps += f.steps
        leg = [replace(s, time_s=s.time_s + t0) for s in f.trajectory]
        samples.extend(leg if not samples else leg[1:])
        if f.end is not PointMassEnd.STOPPED:
            ok = False
            break
        # first index from which every sample is settled (scan back from the end: only the new leg can change it)
        i = len(samples)
        while i > settle and off_manifold(g, samples[i - 1]) <= tol:
            i -= 1
        settle = i
        h_settle = -samples[min(settle, len(samples) - 1)].position_ned_m[2]
        h_end = -samples[-1].position_ned_m[2]
        if settle < len(samples) and h_end <= h_settle / decade:
            break
        stop = min(0.3 * h_end, h_settle / decade)
        p, v, t0 = f.final.position_ned_m, f.final.velocity_ned_m_s, samples[-1].time_s
    else:
        ok = False
    return Converged(tuple(samples), ok, settle, steps)
