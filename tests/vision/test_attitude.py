"""Attitude at a frame's time from telemetry samples: slerp between them, the gyro past the newest."""

from __future__ import annotations

import math

import numpy as np

from offboard.vision.attitude import AttitudeHistory, integrate, slerp
from sitl_mock.geometry import quat_from_euler


def _angle_between(a, b) -> float:
    d = abs(sum(x * y for x, y in zip(a, b, strict=True)))
    return 2.0 * math.acos(min(1.0, d))


def test_that_the_attitude_between_samples_is_slerped_by_time():
    h = AttitudeHistory()
    h.add(1.0, quat_from_euler(0.0, 0.0, 0.0))
    h.add(1.1, quat_from_euler(0.0, 0.0, 0.4))
    q = h.at(1.025)
    assert q is not None and _angle_between(q, quat_from_euler(0.0, 0.0, 0.1)) < 1e-9


def test_that_past_the_newest_sample_the_gyro_carries_the_attitude_briefly():
    h = AttitudeHistory(max_extrapolation_s=0.05)
    h.add(0.0, quat_from_euler(0.0, 0.0, 0.0), (0.0, 0.0, 2.0))
    q = h.at(0.03)
    assert q is not None and _angle_between(q, quat_from_euler(0.0, 0.0, 0.06)) < 1e-9
    assert h.at(0.2) is None  # too far past the telemetry: no attitude, not a guess
    assert h.at(-1.0) is None  # before the history


def test_that_bad_or_repeated_samples_are_ignored():
    h = AttitudeHistory()
    h.add(1.0, (1.0, 0.0, 0.0, 0.0))
    h.add(1.0, quat_from_euler(1.0, 0.0, 0.0))  # same time again
    h.add(0.5, quat_from_euler(1.0, 0.0, 0.0))  # out of order
    h.add(2.0, (math.nan, 0.0, 0.0, 0.0))
    assert h.at(1.0) == (1.0, 0.0, 0.0, 0.0)


def test_that_slerp_takes_the_short_way_and_integrate_is_exact_for_constant_rate():
    a = quat_from_euler(0.0, 0.0, 0.1)
    b = tuple(-x for x in quat_from_euler(0.0, 0.0, 0.3))  # same rotation, other sign
    m = slerp(a, b, 0.5)
    assert _angle_between(m, quat_from_euler(0.0, 0.0, 0.2)) < 1e-9
    q = integrate((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.5)
    assert np.allclose(q, quat_from_euler(0.0, 0.5, 0.0))
