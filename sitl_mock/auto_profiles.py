"""PX4's auto-mode vertical profiles, for the mock at ``Fidelity.PX4``: the takeoff (spool-up, thrust ramp,
jerk-limited climb) and the landing descent with its crawl near the ground. Pure: values in, values out.

What PX4 does (read from mc_pos_control's TakeoffHandling, flight_mode_manager's FlightTaskAuto and its
velocity smoothing; re-implemented, not copied):
- after arming the motors spool up for COM_SPOOLUP_TIME at idle; then a takeoff ramp raises the upward
  velocity limit of the position controller from −g / MPC_Z_VEL_P_ACC (which asks for zero thrust) to the
  takeoff speed over MPC_TKO_RAMP_T, so the thrust grows smoothly and the vehicle lifts off part-way
  through the ramp;
- the setpoint then follows a jerk-limited trajectory (speed MPC_TKO_SPEED, acceleration MPC_ACC_UP_MAX /
  MPC_ACC_DOWN_MAX, jerk MPC_JERK_AUTO) that starts braking early enough to stop at the target, which is
  why PX4's climb to 5 m takes about 6 s and the vehicle overshoots by about a decimetre;
- landing descends at MPC_LAND_SPEED below MPC_LAND_ALT2 (interpolated up to MPC_Z_VEL_MAX_DN at
  MPC_LAND_ALT1) and at MPC_LAND_CRWL once a distance sensor reads less than MPC_LAND_ALT3 (SIH has one);
  the commanded descent rate changes through the same jerk limit, so the crawl speed is reached about
  0.3 m below MPC_LAND_ALT3.

Signs: ``Axis1D`` is NED z (down positive), m, m/s, m/s².
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl_mock.vehicle import VehicleParams, VehicleState


@dataclass(frozen=True, slots=True)
class Axis1D:
    """One axis of a trajectory setpoint: position, velocity, acceleration."""

    position: float
    velocity: float = 0.0
    acceleration: float = 0.0


@dataclass(frozen=True)
class JerkLimits:
    """Limits of a smoothed trajectory: speed (m/s), up and down acceleration (m/s²), jerk (m/s³)."""

    speed_up_m_s: float
    speed_down_m_s: float
    accel_up_m_s2: float
    accel_down_m_s2: float
    jerk_m_s3: float


def max_speed_from_distance(jerk: float, accel: float, distance: float) -> float:
    """The highest speed from which a jerk- and acceleration-limited braking still stops within ``distance``.

    Braking is modelled as the deceleration ramping up at ``jerk`` to ``accel`` and held: covering d at
    speed v needs about v²/(2a) + v·a/j (the second term is the time spent ramping the deceleration up),
    so v = a·(−a/j + sqrt(a²/j² + 2d/a)).
    """
    if distance <= 0.0:
        return 0.0
    ratio = accel / jerk
    return accel * (-ratio + math.sqrt(ratio * ratio + 2.0 * distance / accel))


def track_velocity(s: Axis1D, v_target: float, lim: JerkLimits, dt_s: float) -> Axis1D:
    """Move the trajectory's velocity towards ``v_target`` with bounded acceleration and jerk.

    The acceleration wanted is the largest from which the velocity can still settle on the target with the
    jerk limit (|a| ≤ sqrt(2 j |Δv|)), so the velocity arrives without overshoot.
    """
    dv = v_target - s.velocity
    a_max = lim.accel_down_m_s2 if dv > 0.0 else lim.accel_up_m_s2  # NED: +dv is accelerating downwards
    a_want = math.copysign(min(a_max, math.sqrt(2.0 * lim.jerk_m_s3 * abs(dv))), dv)
    da = max(-lim.jerk_m_s3 * dt_s, min(lim.jerk_m_s3 * dt_s, a_want - s.acceleration))
    a = s.acceleration + da
    v = s.velocity + a * dt_s
    if (v - v_target) * dv > 0.0:  # would pass the target within this step: land on it
        v, a = v_target, 0.0
    return Axis1D(s.position + v * dt_s, v, a)


def track_position(s: Axis1D, target_z: float, lim: JerkLimits, dt_s: float,
                   speed_up_m_s: float | None = None) -> Axis1D:
    """One step of the trajectory towards ``target_z``: the speed allowed by the distance left (braking
    with the limits), capped by the speed limits (``speed_up_m_s`` overrides the climb limit)."""
    d = target_z - s.position
    up = lim.speed_up_m_s if speed_up_m_s is None else speed_up_m_s
    if d < 0.0:  # target above (NED): climb, braking with the downward acceleration limit
        v_t = -min(max(0.0, up), max_speed_from_distance(lim.jerk_m_s3, lim.accel_down_m_s2, -d))
    else:
        v_t = min(lim.speed_down_m_s, max_speed_from_distance(lim.jerk_m_s3, lim.accel_up_m_s2, d))
    return track_velocity(s, v_t, lim, dt_s)


@dataclass(frozen=True)
class TakeoffParams:
    """COM_SPOOLUP_TIME, MPC_TKO_RAMP_T, MPC_TKO_SPEED, MPC_Z_VEL_P_ACC (s, s, m/s, 1/s) and g."""

    spoolup_s: float
    ramp_s: float
    speed_m_s: float
    z_vel_p_acc: float
    gravity_m_s2: float

    @property
    def ramp_start_m_s(self) -> float:
        """The ramp's initial upward velocity limit: −g/K_v, a downward demand that asks for zero thrust."""
        return -self.gravity_m_s2 / max(self.z_vel_p_acc, 0.01)


def takeoff_up_limit(p: TakeoffParams, ramp_progress: float) -> float:
    """The upward velocity limit (m/s, up positive) at a ramp progress 0..1."""
    if ramp_progress >= 1.0 or p.ramp_s <= 0.0:
        return p.speed_m_s
    start = p.ramp_start_m_s
    return start + max(0.0, ramp_progress) * (p.speed_m_s - start)


def advance_ramp(p: TakeoffParams, ramp_progress: float, dt_s: float) -> float:
    """The ramp's progress after dt_s (1 = done)."""
    if p.ramp_s <= dt_s:
        return 1.0
    return min(1.0, ramp_progress + dt_s / p.ramp_s)


def distance_sensor_m(vp: VehicleParams, v: VehicleState) -> float:
    """What SIH's downward distance sensor reads: the height of the vehicle's resting point above the
    ground along the body z axis (0 when standing on the gear), metres."""
    _, x, y, _ = v.attitude_q
    cos_tilt = max(0.1, 1.0 - 2.0 * (x * x + y * y))
    return max(0.0, v.height_m - vp.gear_height_m) / cos_tilt


@dataclass(frozen=True)
class LandParams:
    """MPC_LAND_ALT1/2/3 (m), MPC_Z_VEL_MAX_DN, MPC_LAND_SPEED, MPC_LAND_CRWL (m/s)."""

    alt1_m: float
    alt2_m: float
    alt3_m: float
    fast_m_s: float
    speed_m_s: float
    crawl_m_s: float


def land_speed(p: LandParams, height_m: float, range_m: float | None) -> float:
    """PX4's landing descent rate (m/s, down positive) at a height above home, with a distance-sensor
    reading ``range_m`` (None: no sensor) enabling the crawl below MPC_LAND_ALT3."""
    if height_m >= p.alt1_m:
        speed = p.fast_m_s
    elif height_m <= p.alt2_m or p.alt1_m <= p.alt2_m:
        speed = p.speed_m_s
    else:
        speed = p.speed_m_s + (p.fast_m_s - p.speed_m_s) * (height_m - p.alt2_m) / (p.alt1_m - p.alt2_m)
    if range_m is not None and range_m <= p.alt3_m:
        speed = p.crawl_m_s
    return speed


__all__ = [
    "Axis1D",
    "JerkLimits",
    "LandParams",
    "TakeoffParams",
    "advance_ramp",
    "distance_sensor_m",
    "land_speed",
    "max_speed_from_distance",
    "takeoff_up_limit",
    "track_position",
    "track_velocity",
]
