"""Theorem 1 of Rosa et al. 2014 on the ideal model (eq. 2, perfect attitude, noise-free measurements).

From 200 seeded random starts (h0 0.5–20 m, up to 20 m out, up to 3 m/s in any direction) for the paper's law
(k = 1, λ = 1) and for the product's anisotropic law (configs/law/product.yaml; plus a reference
anisotropic set should the product ever be isotropic):
- item 1: h > 0 at every step (the point never reaches the ground);
- items 2–4: h falls below 1 % of h0 and further, until w = v/h has settled on Λb (|w − Λb| ≤ 0.1 λ_min)
  and h fell 3 times lower still; there v and ḣ are O(h) (so they converge with h), |ξ| falls with h, at the
  rate (A.14) gives, and the product law's |ξ| is down by two orders of magnitude;
- item 5: the command stays bounded: it is largest early and vanishes as h → 0;
- the storage function L = k|ξ| + ½ vᵀΛ⁻¹v (the paper's (A.8) for Λ = I) never increases beyond integration
  error, and its change matches ∫ −(k/h) vᵀΛ⁻¹v dt.
The flights are computed once per law (cached) and the properties checked in separate tests.

Why L_Λ = k|ξ| + ½ vᵀΛ⁻¹v for a = −k v/h − kΛ ξ/|ξ|: d/dt k|ξ| = k vᵀξ/|ξ| and vᵀΛ⁻¹a = −(k/h) vᵀΛ⁻¹v −
k vᵀξ/|ξ|, so L̇ = −(k/h) vᵀΛ⁻¹v ≤ 0. No storage k φ(ξ) + ½|v|² exists when λ_xy ≠ λ_z: it would need
∇φ = Λξ/|ξ|, whose Jacobian Λ/|ξ| − Λξξᵀ/|ξ|³ is not symmetric. With L_Λ the proof of the appendix carries
over (|ξ|, |v| bounded; (A.6)–(A.11) with λ_z α in place of α; Lemma 5 gives ξ̇/h + Λξ/|ξ| → 0).
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import replace

import pytest

from offboard.config import load_law
from offboard.law import LawGains
from offboard.sim.pointmass import simulate
from tests.core._theory import (
    CFG,
    SETTLED_DROP,
    Converged,
    fly_to_convergence,
    lambdas,
    off_manifold,
    random_starts,
    storage,
    storage_change_predicted,
)

N_STARTS = 200
SEED = 2014
# The anisotropic reference of the issue (k = 4, λ_xy = 3, λ_z = 1), used only if the product is isotropic.
ANISOTROPIC_REFERENCE = LawGains(k_m_s=4.0, lambda_xy_1_s=3.0, lambda_z_1_s=1.0)


def _laws() -> dict[str, LawGains]:
    laws = {"paper": load_law("paper").gains, "product": load_law("product").gains}
    if laws["product"].lambda_xy_1_s == laws["product"].lambda_z_1_s:
        laws["anisotropic-reference"] = ANISOTROPIC_REFERENCE
    return laws


LAWS = _laws()
STARTS = random_starts(N_STARTS, SEED)


@functools.cache
def flights(law: str) -> tuple[Converged, ...]:
    g = LAWS[law]
    return tuple(fly_to_convergence(g, p, v) for p, v in STARTS)


@pytest.fixture(params=sorted(LAWS))
def law(request: pytest.FixtureRequest) -> str:
    return str(request.param)


def test_that_the_paper_law_is_isotropic_and_the_product_law_is_not():
    assert LAWS["paper"].lambda_xy_1_s == LAWS["paper"].lambda_z_1_s == 1.0
    assert any(g.lambda_xy_1_s != g.lambda_z_1_s for g in LAWS.values())


def test_that_h_stays_positive_and_every_flight_reaches_its_stop_height(law):
    for (p0, _), f in zip(STARTS, flights(law), strict=True):
        assert f.ok, f"start {p0}: did not reach its stop height in time"
        assert min(-s.position_ned_m[2] for s in f.samples) > 0.0
        h_end = -f.samples[-1].position_ned_m[2]
        assert h_end <= 1e-2 * -p0[2]


def test_that_h_hdot_v_and_xi_converge_to_zero(law):
    g = LAWS[law]
    lam_max, lam_min = max(lambdas(g)), min(lambdas(g))
    for (p0, v0), f in zip(STARTS, flights(law), strict=True):
        end = f.samples[-1]
        settled = f.samples[f.settle_index]
        h_end, h_settle = -end.position_ned_m[2], -settled.position_ned_m[2]
        # w settled on Λb (|w − Λb| ≤ 0.1 λ_min) while h fell by SETTLED_DROP at least.
        assert h_end <= h_settle / SETTLED_DROP, f"start {p0}, {v0}"
        assert max(off_manifold(g, s) for s in f.samples[f.settle_index:]) <= 0.1 * lam_min
        # So v and ḣ are O(h): they go to zero with h (|v| ≤ 1.1 λ_max h).
        assert math.hypot(*end.velocity_ned_m_s) <= 1.1 * lam_max * h_end
        assert abs(end.velocity_ned_m_s[2]) <= 1.1 * lam_max * h_end
        # and |ξ| falls with h: while h fell by 3 it fell by (nearly) as much.
        ratio = math.hypot(*end.position_ned_m) / math.hypot(*settled.position_ned_m)
        assert ratio <= 1.2 / SETTLED_DROP, f"start {p0}, {v0}"
        # ... at the rate (A.14) gives: d|ξ|/dt = ξ·v/|ξ| ≤ −0.9 λ_min h once w has settled.
        for s in f.samples[f.settle_index:]:
            xi, v = s.position_ned_m, s.velocity_ned_m_s
            radial = sum(xi[i] * v[i] for i in range(3)) / math.hypot(*xi)
            assert radial <= -0.9 * lam_min * -xi[2]


def test_that_xi_is_reduced_by_orders_of_magnitude_for_the_product_law():
    # The anisotropic law's path turns vertical (w → Λb with λ_xy > λ_z), so the approach is steep and |ξ|
    # converges like h. The paper's isotropic law approaches along a straight line whose slope can be
    # shallow (after a fast initial descent): |ξ| still falls like h (previous test), from a larger |ξ|.
    for law in LAWS:
        g = LAWS[law]
        if g.lambda_xy_1_s <= g.lambda_z_1_s:
            continue
        for (p0, _), f in zip(STARTS, flights(law), strict=True):
            assert math.hypot(*f.samples[-1].position_ned_m) <= 0.02 * math.hypot(*p0)


def test_that_the_command_stays_bounded_and_vanishes_as_h_goes_to_zero(law):
    g = LAWS[law]
    lam_max = max(lambdas(g))
    for (p0, v0), f in zip(STARTS, flights(law), strict=True):
        accel = [math.hypot(*s.accel_ned_m_s2) for s in f.samples]
        assert all(math.isfinite(a) for a in accel)
        w0 = math.hypot(*v0) / -p0[2]
        # Item 5's bound, with what the proof bounds (|v|/h): |a| ≤ k (sup|w| + λ_max), sup|w| finite …
        w_sup = max(math.hypot(*s.velocity_ned_m_s) / -s.position_ned_m[2] for s in f.samples)
        assert max(accel) <= g.k_m_s * (w_sup + lam_max) * (1.0 + 1e-12)
        assert w_sup <= 20.0 * (w0 + lam_max), f"start {p0}, {v0}: |w| grew to {w_sup:.1f} 1/s"
        # … and no blow-up as h → 0: after w settled the command is small and shrinks.
        late = accel[f.settle_index:]
        assert max(late) <= 0.2 * g.k_m_s * lam_max
        assert late[-1] <= late[0] + 1e-9


def test_that_the_storage_function_never_increases(law):
    g = LAWS[law]
    for (p0, v0), f in zip(STARTS, flights(law), strict=True):
        values = [storage(g, s) for s in f.samples]
        tol = 1e-9 * values[0]
        worst = max(b - a for a, b in itertools.pairwise(values))
        assert worst <= tol, f"start {p0}, {v0}: L rose by {worst:.3g}"


def test_that_the_storage_function_decreases_at_the_rate_minus_k_v2_over_h(law):
    # ΔL against ∫ −(k/h) vᵀΛ⁻¹v dt (Hermite rule on the recorded states): in total, and step by step within
    # the integration error of these coarse steps (k·dt/h up to 2).
    g = LAWS[law]
    for (p0, v0), f in zip(STARTS, flights(law), strict=True):
        s = f.samples
        values = [storage(g, x) for x in s]
        predicted = [storage_change_predicted(g, s[i], s[i + 1]) for i in range(len(s) - 1)]
        assert values[-1] - values[0] == pytest.approx(sum(predicted), rel=1e-3), f"start {p0}, {v0}"
        worst = max(abs(values[i + 1] - values[i] - pred) for i, pred in enumerate(predicted))
        assert worst <= 2e-4 * values[0], f"start {p0}, {v0}"


def test_that_the_storage_rate_matches_step_by_step_with_a_fine_step(law):
    g = LAWS[law]
    fine = replace(CFG, step_fraction=0.25, motion_fraction=0.05, max_step_s=0.05)
    for p0, v0 in STARTS[:10]:
        s = simulate(g, p0, v0, config=replace(fine, stop_height_m=0.05 * -p0[2])).trajectory
        l0 = storage(g, s[0])
        for i in range(len(s) - 1):
            pred = storage_change_predicted(g, s[i], s[i + 1])
            if abs(pred) > 1e-6 * l0:
                assert storage(g, s[i + 1]) - storage(g, s[i]) == pytest.approx(pred, rel=1e-3, abs=1e-9 * l0)
