"""The acquisition climb is bounded by the height it gains, measured by the flow (acquire_climb_max_ratio)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from offboard.config import load_law
from offboard.law import LandingLaw, LawMode
from offboard.measurements import Measurements


def _climb_time_s(ratio: float, climb_rate_1_s: float = 0.1, limit_s: float = 60.0) -> float:
    gains = replace(load_law("product").gains, acquire_climb_max_ratio=ratio, acquire_climb_s=limit_s)
    law = LandingLaw(gains)
    t = 0.0
    while t < limit_s + 1.0:
        # Climbing at the commanded rate: w_z = −c (h grows by c per second), no target in view.
        out = law.step(Measurements(t, None, (0.0, 0.0, -climb_rate_1_s)))
        if out.mode is not LawMode.ACQUIRE:
            return t
        t += 0.02
    return math.inf


def test_the_climb_ends_when_the_flow_says_the_height_has_tripled():
    assert _climb_time_s(3.0) == pytest.approx(math.log(3.0) / 0.1, abs=0.05)


def test_without_a_real_bound_the_time_limit_ends_it():
    assert _climb_time_s(1e9, limit_s=30.0) == pytest.approx(30.0, abs=0.05)


def test_a_ratio_below_one_is_refused():
    with pytest.raises(ValueError, match="acquire_climb_max_ratio"):
        LandingLaw(replace(load_law("product").gains, acquire_climb_max_ratio=0.5))
