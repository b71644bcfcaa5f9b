"""The shared control path: law → touchdown detector → setpoint (offboard/pipeline.py)."""

from __future__ import annotations

import math

import pytest

from offboard.config import load_law
from offboard.measurements import Measurements
from offboard.pipeline import Phase, Pipeline, PipelineConfig, TouchdownConfig
from offboard.setpoint import acceleration_to_setpoint

LEVEL_Q = (1.0, 0.0, 0.0, 0.0)
G = 9.80665
DOWN = (0.0, 0.0, 1.0)


def _pipeline(**touchdown: float) -> Pipeline:
    return Pipeline(PipelineConfig(load_law("product"), 0.5, 30.0, touchdown=TouchdownConfig(**touchdown)))


def _on_ground(p: Pipeline, t0: float, seconds: float, rate_hz: float = 50.0) -> list[Phase]:
    """Feed measurements of a vehicle standing on the pad: bearing straight down, no flow, IMU at rest."""
    phases = []
    for k in range(round(seconds * rate_hz)):
        t = t0 + k / rate_hz
        p.add_imu(t, (0.0, 0.0, -G), LEVEL_Q)
        phases.append(p.control(Measurements(t, DOWN, (0.0, 0.0, 0.0))).phase)
    return phases


def test_that_the_pipeline_gives_the_laws_setpoint_while_flying():
    p = _pipeline()
    m = Measurements(0.0, (0.6, 0.0, 0.8), (0.1, 0.0, 0.2))
    tick = p.control(m)
    assert tick.phase is Phase.FLY and tick.law is not None
    expected = acceleration_to_setpoint(tick.law.accel_ned_m_s2, 30.0, load_law("product").limits(0.5))
    assert tick.setpoint == expected
    assert tick.hover_thrust == 0.5


def test_that_contact_on_the_pad_cuts_the_thrust_to_zero_level():
    p = _pipeline()
    phases = _on_ground(p, 0.0, 1.5)
    assert phases[0] is Phase.FLY
    assert Phase.CUT in phases and phases[-1] is Phase.LANDED
    # contact after 0.3 s of evidence, then a 0.5 s ramp
    assert 0.28 <= phases.index(Phase.CUT) / 50.0 <= 0.36
    sp = p.last_setpoint
    assert sp is not None and sp.thrust == 0.0 and sp.roll_deg == 0.0 and sp.pitch_deg == 0.0
    assert sp.yaw_deg == pytest.approx(30.0)


def test_that_a_vehicle_that_follows_the_downward_command_is_not_on_the_ground():
    # Hovering above the pad at rest, the law commands a descent; a free vehicle accelerates down at once.
    p = _pipeline()
    for k in range(100):
        t = k / 50.0
        tick = p.control(Measurements(t, DOWN, (0.0, 0.0, 0.0)))
        assert tick.law is not None
        a_down = tick.law.accel_ned_m_s2[2]
        p.add_imu(t + 0.01, (0.0, 0.0, -(G - a_down)), LEVEL_Q)  # specific force of that acceleration
        assert tick.phase is Phase.FLY


def test_that_no_contact_is_declared_without_the_imu_or_with_the_pad_off_to_the_side():
    p = _pipeline()
    for k in range(100):
        assert p.control(Measurements(k / 50.0, DOWN, (0.0, 0.0, 0.0))).phase is Phase.FLY
    q = _pipeline()
    side = (math.sin(math.radians(40)), 0.0, math.cos(math.radians(40)))
    for k in range(45):  # the quick contact needs the pad below; the slow one (1 s) would come later
        t = k / 50.0
        q.add_imu(t, (0.0, 0.0, -G), LEVEL_Q)
        assert q.control(Measurements(t, side, (0.0, 0.0, 0.0))).phase is Phase.FLY


def test_that_a_cut_in_the_air_goes_back_to_the_law_when_the_imu_sees_a_fall():
    p = _pipeline()
    _on_ground(p, 0.0, 0.4)
    assert p.phase is Phase.CUT
    t = 0.4
    for k in range(10):
        p.add_imu(t + k * 0.01, (0.0, 0.0, -2.0), LEVEL_Q)  # 7.8 m/s² downward: falling
    tick = p.control(Measurements(t + 0.1, DOWN, (0.0, 0.0, 0.0)))
    assert tick.phase is Phase.FLY and tick.law is not None and tick.setpoint.thrust > 0.1


def test_that_non_finite_inputs_are_refused_or_ignored():
    p = _pipeline()
    p.add_imu(0.0, (math.nan, 0.0, -G), LEVEL_Q)  # ignored
    p.add_attitude(0.0, (math.nan, 0.0, 0.0, 0.0))  # ignored
    assert p.history.at(0.0) is None
    tick = p.control(Measurements(0.0, DOWN, (math.inf, 0.0, 0.0)))  # w not finite: the law flies blind
    assert tick.law is not None and tick.law.mode.value == "blind"
    assert tick.setpoint.thrust == pytest.approx(0.5) and tick.setpoint.roll_deg == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ValueError, match="contact_time_s"):
        _pipeline(contact_time_s=-1.0)


def test_that_a_vehicle_climbing_against_a_downward_command_is_not_on_the_ground():
    # A vehicle lighter than believed climbs while the law asks it down: no flow downward, but the IMU sees
    # it accelerate up — not the ground's stillness.
    p = _pipeline()
    for k in range(100):
        t = k / 50.0
        p.add_imu(t, (0.0, 0.0, -(G + 1.0)), LEVEL_Q)  # 1 m/s² upward
        assert p.control(Measurements(t, DOWN, (0.0, 0.0, -0.05))).phase is Phase.FLY


def test_that_contact_with_the_bearing_off_to_the_side_needs_a_longer_stillness():
    # Near the ground the bearing may be dead-reckoned, tens of degrees off (measured 53° on PX4 SITL), or
    # rightly measured beside a vehicle that touched down next to the centre: the stillness must last 1 s.
    from types import SimpleNamespace

    from offboard.vision.target import TargetSource

    p = _pipeline()
    side = (math.sin(math.radians(53)), 0.0, math.cos(math.radians(53)))
    diag = SimpleNamespace(target_source=TargetSource.PROPAGATED)
    phases = []
    for k in range(100):
        t = k / 50.0
        p.add_imu(t, (0.0, 0.0, -G), LEVEL_Q)
        phases.append(p.control(Measurements(t, side, (0.0, 0.0, 0.0)), diag).phase)
    assert Phase.CUT in phases
    assert 0.98 <= phases.index(Phase.CUT) / 50.0 <= 1.06
    # measured off to the side: the quick (0.3 s) contact needs the pad below; the slow one does not
    q = _pipeline()
    detected = SimpleNamespace(target_source=TargetSource.DETECTED)
    phases = []
    for k in range(100):
        t = k / 50.0
        q.add_imu(t, (0.0, 0.0, -G), LEVEL_Q)
        phases.append(q.control(Measurements(t, side, (0.0, 0.0, 0.0)), detected).phase)
    assert 0.98 <= phases.index(Phase.CUT) / 50.0 <= 1.06
