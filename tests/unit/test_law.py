"""The law's terms, signs and switches, its obstacle integral, and its lost-measurement behaviour."""

from __future__ import annotations

import math

import pytest

from offboard.law import LandingLaw, LawGains, LawMode, LostTarget
from offboard.measurements import Measurements, ObstacleMeasurement


def law(**kw):
    return LandingLaw(LawGains(**kw))


def test_that_at_rest_the_law_accelerates_along_the_bearing_with_anisotropic_gain():
    b = (0.6, 0.0, 0.8)
    out = law(k_m_s=2.0, lambda_xy_1_s=3.0, lambda_z_1_s=1.0).step(Measurements(0.0, b, (0.0, 0.0, 0.0)))
    assert out.accel_ned_m_s2 == pytest.approx((2 * 3 * 0.6, 0.0, 2 * 1 * 0.8))
    assert out.mode is LawMode.TRACK


def test_that_the_paper_law_is_minus_k_times_v_over_h_plus_xi_over_norm():
    # ξ = (3, 0, −4) (camera 3 m north of and 4 m above the target), v = (1, 2, 0.5), h = 4.
    xi, v, h = (3.0, 0.0, -4.0), (1.0, 2.0, 0.5), 4.0
    n = math.sqrt(sum(x * x for x in xi))
    b = tuple(-x / n for x in xi)
    out = law(k_m_s=1.0).step(Measurements(0.0, b, tuple(x / h for x in v)))
    expected = tuple(-(v[i] / h + xi[i] / n) for i in range(3))
    assert out.accel_ned_m_s2 == pytest.approx(expected)


def test_that_damping_pushes_away_from_an_approached_obstacle():
    p = (1.0, 0.0, 0.0)
    m = Measurements(0.0, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (ObstacleMeasurement(7, p, -0.5),))
    out = law(k_d_m_s=2.0, use_repulsion=False).step(m)
    assert out.damping_ned_m_s2 == pytest.approx((-1.0, 0.0, 0.0))
    assert out.repulsion_ned_m_s2 == (0.0, 0.0, 0.0)


def test_that_gamma_integrates_the_divergence_from_first_sight_to_the_log_distance_ratio():
    # d(t) = d0 − c t: ḋ/d = −c/(d0 − c t); ∫ = ln(d(t)/d0).
    d0, c = 5.0, 1.0
    lw = law(k_r_m_s2=0.1, use_damping=False)
    out = None
    for i in range(301):
        t = i * 0.01
        m = Measurements(t, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0),
                         (ObstacleMeasurement(1, (1.0, 0.0, 0.0), -c / (d0 - c * t)),))
        out = lw.step(m)
    assert lw.gamma(1) == pytest.approx(math.log((d0 - 3.0) / d0), rel=1e-3)
    assert out.repulsion_ned_m_s2[0] == pytest.approx(0.1 * lw.gamma(1))


def test_that_gamma_is_zero_while_the_obstacle_recedes():
    lw = law()
    for i in range(10):
        lw.step(Measurements(i * 0.1, None, (0.0, 0.0, 0.0), (ObstacleMeasurement(1, (1.0, 0.0, 0.0), 0.3),)))
    assert lw.gamma(1) == 0.0


def test_that_switched_off_terms_contribute_nothing():
    m = Measurements(0.0, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (ObstacleMeasurement(1, (1.0, 0.0, 0.0), -1.0),))
    out = law(use_damping=False, use_repulsion=False).step(m)
    assert out.accel_ned_m_s2 == out.landing_ned_m_s2


def test_that_a_lost_target_holds_on_the_flow_by_default():
    out = law(k_m_s=2.0).step(Measurements(0.0, None, (0.1, 0.0, -0.2)))
    assert out.mode is LawMode.HOLD
    assert out.accel_ned_m_s2 == pytest.approx((-0.2, 0.0, 0.4))


def test_that_a_lost_target_can_descend_cautiously():
    out = law(lost_target=LostTarget.DESCEND, lost_descent_fraction=0.25).step(
        Measurements(0.0, None, (0.0, 0.0, 0.0)))
    assert out.mode is LawMode.DESCEND
    assert out.accel_ned_m_s2 == pytest.approx((0.0, 0.0, 0.25))


@pytest.mark.parametrize("w", [None, (math.nan, 0.0, 0.0)])
def test_that_without_valid_flow_the_law_commands_nothing_and_says_blind(w):
    out = law().step(Measurements(0.0, (0.0, 0.0, 1.0), w))
    assert out.mode is LawMode.BLIND
    assert out.accel_ned_m_s2 == (0.0, 0.0, 0.0)


def test_that_non_finite_obstacle_measurements_are_ignored():
    m = Measurements(0.0, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (ObstacleMeasurement(1, (math.nan, 0, 0), -1.0),))
    assert all(math.isfinite(x) for x in law().step(m).accel_ned_m_s2)


@pytest.mark.parametrize("field", ["k_m_s", "lambda_xy_1_s", "lambda_z_1_s"])
def test_that_non_positive_gains_are_refused(field):
    with pytest.raises(ValueError, match=field):
        LawGains(**{field: 0.0}).validate()


def test_that_an_unseen_target_is_looked_for_by_climbing_on_the_flow_for_a_bounded_time():
    from offboard.law import UnseenTarget

    lw = law(k_m_s=2.0, unseen_target=UnseenTarget.CLIMB, acquire_climb_1_s=0.1, acquire_climb_s=5.0)
    out = lw.step(Measurements(0.0, None, (0.0, 0.0, 0.0)))
    assert out.mode is LawMode.ACQUIRE and out.accel_ned_m_s2 == pytest.approx((0.0, 0.0, -0.2))
    # Climbing at w_z = −0.1 (h grows 10 %/s) is the equilibrium: no more acceleration.
    assert lw.step(Measurements(1.0, None, (0.0, 0.0, -0.1))).accel_ned_m_s2 == pytest.approx((0.0, 0.0, 0.0))
    assert lw.step(Measurements(6.0, None, (0.0, 0.0, -0.1))).mode is LawMode.HOLD  # climb window over


def test_that_once_the_target_was_seen_losing_it_holds_instead_of_climbing():
    from offboard.law import UnseenTarget

    lw = law(unseen_target=UnseenTarget.CLIMB)
    assert lw.step(Measurements(0.0, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0))).mode is LawMode.TRACK
    assert lw.step(Measurements(0.1, None, (0.0, 0.0, 0.0))).mode is LawMode.HOLD
