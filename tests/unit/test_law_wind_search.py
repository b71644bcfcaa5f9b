"""The law's wind integral and its search (offboard/law.py): signs, bounds, freezes, the pattern, the give-up."""

from __future__ import annotations

import math

import pytest

from offboard.config import load_law
from offboard.law import (
    INTEGRAL_LEARNS_IN,
    LandingLaw,
    LawGains,
    LawMode,
    Search,
    UnseenTarget,
    acceleration,
    search_leg_length_h,
)
from offboard.measurements import Measurements, ObstacleMeasurement

DOWN = (0.0, 0.0, 1.0)
STILL = (0.0, 0.0, 0.0)


def wind_law(**kw: float) -> LandingLaw:
    base: dict = {"k_m_s": 2.0, "k_i_m_s2": 0.5, "integral_max_m_s2": 3.0, "integral_error_max_1_s": 0.5,
                  "integral_settle_s": 1.0}
    base.update(kw)
    return LandingLaw(LawGains(**base))


def hold_for(lw: LandingLaw, t0: float, seconds: float, w: tuple[float, float, float], rate_hz: float = 50.0,
             **kw: object) -> float:
    n = round(seconds * rate_hz)
    for i in range(n):
        lw.step(Measurements(t0 + i / rate_hz, None, w, **kw))  # type: ignore[arg-type]
    return t0 + n / rate_hz


def test_that_holding_against_a_downwind_drift_the_integral_pushes_upwind_at_k_i_times_the_error():
    lw = wind_law()
    drift = (0.2, 0.0, 0.0)  # drifting north at 0.2 heights per second
    t = hold_for(lw, 0.0, 1.0, drift)  # the settle time after the first mode: nothing learned yet
    assert lw.integral_ned_m_s2 == (0.0, 0.0, 0.0)
    hold_for(lw, t, 2.0, drift)
    # a_I = −k_I ∫ e dt with e = w − 0 = 0.2 /s over ≈ 2 s: −0.2 m/s² (southwards), and it is commanded.
    assert lw.integral_ned_m_s2[0] == pytest.approx(-0.5 * 0.2 * 2.0, rel=0.03)
    assert lw.integral_ned_m_s2[1] == 0.0 and lw.integral_ned_m_s2[2] == 0.0
    before = lw.integral_ned_m_s2
    out = lw.step(Measurements(t + 2.0, None, drift))
    assert out.mode is LawMode.HOLD
    assert out.integral_ned_m_s2 == before  # the command uses the value so far, then the integral advances
    assert out.accel_ned_m_s2[0] == pytest.approx(-2.0 * 0.2 + before[0])


def test_that_the_integral_is_bounded_and_its_integrand_clamped():
    lw = wind_law(integral_max_m_s2=0.8, integral_error_max_1_s=0.3)
    t = hold_for(lw, 0.0, 1.0, (5.0, 0.0, 0.0))
    hold_for(lw, t, 1.0, (5.0, 0.0, 0.0))
    assert lw.integral_ned_m_s2[0] == pytest.approx(-0.5 * 0.3 * 1.0, rel=0.05)  # clamped at 0.3 /s, not 5
    hold_for(lw, t + 1.0, 60.0, (3.0, 4.0, 0.0))
    ix, iy, _ = lw.integral_ned_m_s2
    assert math.hypot(ix, iy) == pytest.approx(0.8)


def test_that_the_same_measurement_twice_integrates_nothing():
    lw = wind_law(integral_settle_s=0.0)
    lw.step(Measurements(0.0, None, (0.2, 0.0, 0.0)))
    lw.step(Measurements(0.1, None, (0.2, 0.0, 0.0)))
    once = lw.integral_ned_m_s2
    lw.step(Measurements(0.1, None, (0.2, 0.0, 0.0)))
    assert lw.integral_ned_m_s2 == once


def test_that_tracking_holds_the_learned_value_and_applies_it():
    lw = wind_law(unseen_target=UnseenTarget.CLIMB, acquire_climb_s=100.0)
    t = hold_for(lw, 0.0, 5.0, (0.2, 0.0, -0.1))  # climbing while drifting: learns
    assert LawMode.ACQUIRE in INTEGRAL_LEARNS_IN
    learned = lw.integral_ned_m_s2
    assert learned[0] < -0.1
    b = (0.3, 0.0, math.sqrt(1 - 0.09))
    for i in range(200):
        out = lw.step(Measurements(t + i * 0.02, b, (0.5, 0.0, 0.5)))
        assert out.mode is LawMode.TRACK
    assert lw.integral_ned_m_s2 == learned
    expected = acceleration(lw.gains, Measurements(0.0, b, (0.5, 0.0, 0.5)), {}).accel_ned_m_s2
    assert out.accel_ned_m_s2 == pytest.approx((expected[0] + learned[0], expected[1], expected[2]))


def test_that_the_integral_holds_after_a_mode_change_without_flow_and_when_told():
    lw = wind_law()
    t = hold_for(lw, 0.0, 2.0, (0.2, 0.0, 0.0))
    v0 = lw.integral_ned_m_s2
    # Blind (no flow): held, and still applied.
    t = hold_for(lw, t, 1.0, None)  # type: ignore[arg-type]
    assert lw.integral_ned_m_s2 == v0
    out = lw.step(Measurements(t, None, None))
    assert out.mode is LawMode.BLIND and out.accel_ned_m_s2 == pytest.approx(v0)
    # Back to hold: a new mode, held for the settle time.
    t = hold_for(lw, t, 0.9, (0.2, 0.0, 0.0))
    assert lw.integral_ned_m_s2 == v0
    # Frozen by the caller (suspected contact, a limited setpoint).
    for i in range(50):
        lw.step(Measurements(t + i * 0.02, None, (0.2, 0.0, 0.0)), freeze_integral=True)
    assert lw.integral_ned_m_s2 == v0


def test_that_the_integral_never_pushes_towards_an_obstacle_in_view():
    gains = LawGains(k_i_m_s2=0.5)
    push = (-1.0, 0.5, 0.0)
    towards_south = (ObstacleMeasurement(1, (-1.0, 0.0, 0.0), 0.0),)
    out = acceleration(gains, Measurements(0.0, DOWN, STILL, towards_south), {}, integral_ned_m_s2=push)
    assert out.integral_ned_m_s2 == pytest.approx((0.0, 0.5, 0.0))
    away = (ObstacleMeasurement(1, (1.0, 0.0, 0.0), 0.0),)
    assert acceleration(gains, Measurements(0.0, DOWN, STILL, away), {},
                        integral_ned_m_s2=push).integral_ned_m_s2 == push


def test_that_reset_forgets_the_integral_and_the_search():
    lw = wind_law(search=Search.EXPANDING_SQUARE, search_s=10.0, unseen_target=UnseenTarget.CLIMB,
                  acquire_climb_s=3.0)
    hold_for(lw, 0.0, 5.0, (0.2, 0.0, 0.0))  # climbs (learning), then searches
    assert lw.integral_ned_m_s2 != STILL and lw.search_time_s > 0.0
    lw.reset()
    assert lw.integral_ned_m_s2 == STILL and lw.search_time_s == 0.0


def test_that_the_paper_preset_has_neither_integral_nor_search_and_the_pure_law_is_unchanged():
    g = load_law("paper").gains
    assert g.k_i_m_s2 == 0.0 and g.search is Search.NONE
    lw = LandingLaw(g)
    for i in range(300):
        m = Measurements(i * 0.02, None, (0.2, 0.1, 0.0))
        assert lw.step(m) == acceleration(g, m, {})
    assert lw.integral_ned_m_s2 == STILL


def test_that_the_product_preset_searches_and_integrates():
    g = load_law("product").gains
    assert g.k_i_m_s2 > 0.0 and g.search is Search.EXPANDING_SQUARE


# -- the search ---------------------------------------------------------------------------------------------


def search_law(**kw: object) -> LandingLaw:
    base: dict = {"k_m_s": 2.0, "search": Search.EXPANDING_SQUARE, "search_speed_1_s": 0.5, "search_leg_h": 1.0,
                  "search_s": 100.0}
    base.update(kw)
    return LandingLaw(LawGains(**base))


def fly_search(lw: LandingLaw, t0: float, seconds: float, rate_hz: float = 50.0) -> list[tuple[float, float]]:
    """Fly the law's search reference exactly (the vehicle's w is the reference u d of the last step): the
    leg directions d, in the order flown."""
    dirs: list[tuple[float, float]] = []
    w = STILL
    k, u = lw.gains.k_m_s, lw.gains.search_speed_1_s
    for i in range(round(seconds * rate_hz)):
        out = lw.step(Measurements(t0 + i / rate_hz, None, w))
        assert out.mode is LawMode.SEARCH
        # a_xy = −k (w − u d), so u d = w + a/k.
        ref = (w[0] + out.landing_ned_m_s2[0] / k, w[1] + out.landing_ned_m_s2[1] / k)
        d = (round(ref[0] / u, 6), round(ref[1] / u, 6))
        if not dirs or dirs[-1] != d:
            dirs.append(d)
        w = (ref[0], ref[1], 0.0)
    return dirs


def test_that_a_pad_never_seen_is_searched_for_in_an_expanding_square_on_the_flow():
    lw = search_law()
    dirs = fly_search(lw, 0.0, 20.0)
    # North, east, south, west, … with legs of 1, 1, 2, 2, 3 heights at 0.5 heights per second: 2, 2, 4, 4, 6 s.
    assert dirs[:5] == [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0), (1.0, 0.0)]
    assert [search_leg_length_h(lw.gains, n) for n in range(5)] == [1.0, 1.0, 2.0, 2.0, 3.0]


def test_that_a_leg_is_measured_by_the_flow_and_a_leg_that_cannot_progress_ends_in_twice_its_time():
    lw = search_law()
    # Flying the reference: the first leg (1 height at 0.5 /s) ends after 2 s.
    for i in range(99):
        out = lw.step(Measurements(i * 0.02, None, (0.5, 0.0, 0.0)))
    assert out.mode is LawMode.SEARCH and out.landing_ned_m_s2[0] == pytest.approx(0.0, abs=1e-9)
    out = lw.step(Measurements(2.02, None, (0.5, 0.0, 0.0)))
    assert out.landing_ned_m_s2[1] > 0.0  # turned east
    # Held still (a headwind, an obstacle): the east leg ends after 2 × 2 s all the same.
    for i in range(1, 199):
        out = lw.step(Measurements(2.02 + i * 0.02, None, STILL))
    assert out.landing_ned_m_s2[1] > 0.0
    out = lw.step(Measurements(2.02 + 4.02, None, STILL))
    assert out.landing_ned_m_s2[0] < 0.0  # south


def test_that_the_search_holds_height_and_keeps_the_obstacle_terms():
    lw = search_law()
    ob = (ObstacleMeasurement(1, (1.0, 0.0, 0.0), -0.5),)
    out = lw.step(Measurements(0.0, None, (0.0, 0.0, 0.2), ob))
    assert out.mode is LawMode.SEARCH
    assert out.landing_ned_m_s2[2] == pytest.approx(-2.0 * 0.2)  # a_z = −k w_z: height held
    assert out.damping_ned_m_s2[0] < 0.0  # damped away from the closing obstacle
    assert out.accel_ned_m_s2[0] == pytest.approx(out.landing_ned_m_s2[0] + out.damping_ned_m_s2[0]
                                                  + out.repulsion_ned_m_s2[0])


def test_that_a_lost_pad_is_searched_for_towards_its_last_bearing_and_a_sight_ends_the_search():
    lw = search_law()
    b = (0.0, -0.6, 0.8)  # last seen to the west
    assert lw.step(Measurements(0.0, b, STILL)).mode is LawMode.TRACK
    out = lw.step(Measurements(0.02, None, STILL))
    assert out.mode is LawMode.SEARCH
    assert out.landing_ned_m_s2[1] < 0.0 and out.landing_ned_m_s2[0] == pytest.approx(0.0, abs=1e-9)
    assert lw.step(Measurements(0.04, b, STILL)).mode is LawMode.TRACK


def test_that_after_the_climb_the_search_runs_its_budget_then_the_law_gives_up_to_hold():
    lw = search_law(unseen_target=UnseenTarget.CLIMB, acquire_climb_s=5.0, search_s=10.0)
    modes = [lw.step(Measurements(i * 0.1, None, STILL)).mode for i in range(200)]
    assert modes[:50] == [LawMode.ACQUIRE] * 50
    assert set(modes[50:149]) == {LawMode.SEARCH}
    assert modes[152:] == [LawMode.HOLD] * len(modes[152:])
    assert lw.search_time_s == pytest.approx(10.0, abs=0.11)


def test_that_the_search_budget_is_spent_over_the_whole_flight():
    lw = search_law(search_s=3.0)
    lw.step(Measurements(0.0, DOWN, STILL))
    for i in range(1, 21):  # lost for 2 s
        assert lw.step(Measurements(i * 0.1, None, STILL)).mode is LawMode.SEARCH
    lw.step(Measurements(2.1, DOWN, STILL))  # found, then lost again: 1 s of search left
    modes = [lw.step(Measurements(2.2 + i * 0.1, None, STILL)).mode for i in range(20)]
    assert modes.count(LawMode.SEARCH) in (10, 11) and modes[-1] is LawMode.HOLD


@pytest.mark.parametrize("field", ["search_speed_1_s", "search_leg_h", "integral_error_max_1_s"])
def test_that_non_positive_search_and_integral_scales_are_refused(field):
    with pytest.raises(ValueError, match=field):
        LawGains(**{field: 0.0}).validate()


@pytest.mark.parametrize("field", ["k_i_m_s2", "integral_max_m_s2", "integral_settle_s", "search_s"])
def test_that_negative_or_non_finite_wind_and_search_gains_are_refused(field):
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match=field):
            LawGains(**{field: bad}).validate()


# -- the client's give-up while the law searches (offboard/landing.py) ----------------------------------------


def _tick(t: float, mode: LawMode, bearing: tuple[float, float, float] | None = None):
    from offboard.law import LawOutput
    from offboard.pipeline import Phase, Tick, level_setpoint

    out = LawOutput(STILL, STILL, STILL, STILL, mode)
    return Tick(t, Phase.FLY, Measurements(t, bearing, STILL), out, level_setpoint(0.0, 0.5), 0.5)


def test_that_the_client_gives_up_on_a_pad_never_seen_only_once_the_law_stopped_climbing_and_searching():
    from offboard.landing import Outcome, _State, _StopError, _watch_target

    st = _State()
    for i in range(1000):  # 100 s of climb and search, far past acquire_s = 45 s
        _watch_target(st, _tick(i * 0.1, LawMode.ACQUIRE if i < 300 else LawMode.SEARCH), 45.0, 30.0)
    with pytest.raises(_StopError) as stop:
        _watch_target(st, _tick(100.0, LawMode.HOLD), 45.0, 30.0)  # the law's give-up: the client's too
    assert stop.value.outcome is Outcome.GAVE_UP and "never seen in 100 s" in stop.value.detail


def test_that_the_client_gives_up_on_a_lost_pad_after_lost_s_when_the_law_holds_and_not_while_it_searches():
    from offboard.landing import Outcome, _State, _StopError, _watch_target

    st = _State()
    _watch_target(st, _tick(0.0, LawMode.TRACK, DOWN), 45.0, 30.0)
    for i in range(1, 600):
        _watch_target(st, _tick(i * 0.1, LawMode.SEARCH), 45.0, 30.0)
    with pytest.raises(_StopError) as stop:
        _watch_target(st, _tick(60.0, LawMode.HOLD), 45.0, 30.0)
    assert stop.value.outcome is Outcome.GAVE_UP and "lost for" in stop.value.detail
    # Without a search (the paper's preset holds at once) the timeout alone counts, as before.
    st = _State()
    _watch_target(st, _tick(0.0, LawMode.TRACK, DOWN), 45.0, 30.0)
    _watch_target(st, _tick(1.0, LawMode.HOLD), 45.0, 30.0)
    _watch_target(st, _tick(30.9, LawMode.HOLD), 45.0, 30.0)
    with pytest.raises(_StopError):
        _watch_target(st, _tick(31.1, LawMode.HOLD), 45.0, 30.0)
