"""A model of PX4's position estimate (EKF2 fusing SIH's simulated GPS and barometer): the error between
the position the telemetry reports and the true one. Pure: values in, values out, randomness from the
caller's ``random.Random``.

What PX4 SITL (SIH) shows, measured side by side with the mock (docs/mock.md, "Fidelity"): in a 5 s Hold the
reported local position wanders 0.3–0.45 m horizontally and 0.10–0.13 m vertically (peak to peak), and after
a flight the reported height of the vehicle at rest is 0.04–0.63 m off the ground it took off from (the
barometer-aided height drifts in flight). The attitude estimate is good, so attitude, rates and the IMU stay
true (the IMU has its own sensor noise, ``telemetry.ImuModel``).

Model, per axis, NED metres:
- a second-order Gauss–Markov error: the velocity error ``e_v`` is an Ornstein–Uhlenbeck process
  (time constant ``vel_tau_s``, stationary σ ``*_vel_sigma_m_s``) and the position error ``e_p`` integrates
  it with a leak (``pos_tau_s``), so the reported position wanders smoothly, the reported velocity carries
  the matching error, and neither grows without bound;
- a height offset ``z_drift_m``: at each liftoff a target offset is drawn (σ ``z_drift_sigma_m``) and the
  offset moves towards it with time constant ``z_drift_tau_s`` while the vehicle flies, and holds on the
  ground. So at boot the reported height is right, during a Hold it creeps slowly, and after a landing the
  vehicle at rest reads a height off by a few tenths of a metre, as PX4's baro-aided height does. This
  shape is fitted to the measured figures, not derived from EKF2's equations (a random walk that grew
  large enough over a flight would wander far more than PX4 does within a 5 s Hold);
- GPS_RAW_INT is the simulated receiver (SIH's sensor_gps_sim): the true position plus white noise
  (σ 0.2 m horizontal, 0.5 m vertical) at its 8 Hz, independent of the estimate.

``EstimatorParams.ideal()`` makes every error zero (``Fidelity.IDEAL``).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from sitl_mock.geometry import Vec3

ZERO3: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class EstimatorParams:
    """Sizes of the estimate's errors (SI). Defaults: tuned so the mock reproduces PX4 SITL's figures."""

    vel_tau_s: float = 1.0  # correlation time of the velocity error
    pos_tau_s: float = 4.0  # leak of the position error back towards the truth (GPS keeps it bounded)
    xy_vel_sigma_m_s: float = 0.10  # stationary σ of each horizontal velocity error
    z_vel_sigma_m_s: float = 0.057  # stationary σ of the vertical velocity error
    z_drift_sigma_m: float = 0.35  # σ of the height offset a flight settles to (drawn at each liftoff)
    z_drift_tau_s: float = 20.0  # time constant with which the offset builds up while flying
    gps_xy_sigma_m: float = 0.2  # SIH sensor_gps_sim's white position noise
    gps_z_sigma_m: float = 0.5
    gps_vel_sigma_m_s: float = 0.07

    @staticmethod
    def ideal() -> EstimatorParams:
        """No estimation error at all: the telemetry is the truth."""
        return EstimatorParams(xy_vel_sigma_m_s=0.0, z_vel_sigma_m_s=0.0, z_drift_sigma_m=0.0,
                               gps_xy_sigma_m=0.0, gps_z_sigma_m=0.0, gps_vel_sigma_m_s=0.0)

    def validate(self) -> None:
        """ValueError naming the first parameter out of range."""
        for name in ("vel_tau_s", "pos_tau_s", "z_drift_tau_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("xy_vel_sigma_m_s", "z_vel_sigma_m_s", "z_drift_sigma_m", "gps_xy_sigma_m",
                     "gps_z_sigma_m", "gps_vel_sigma_m_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be >= 0, got {v}")

    @property
    def is_ideal(self) -> bool:
        """True when every error is zero."""
        return self == EstimatorParams.ideal()


@dataclass(frozen=True, slots=True)
class EstimatorError:
    """The estimate minus the truth: position (NED m, drift included) and velocity (NED m/s); the height
    offset now and the one this flight tends to; whether the vehicle was flying at the last step."""

    position_ned_m: Vec3 = ZERO3
    velocity_ned_m_s: Vec3 = ZERO3
    z_drift_m: float = 0.0
    z_drift_target_m: float = 0.0
    flying: bool = False


ZERO_ERROR = EstimatorError()  # no error: the telemetry is the truth


def step(params: EstimatorParams, err: EstimatorError, dt_s: float, flying: bool,
         rng: random.Random) -> EstimatorError:
    """Advance the error by ``dt_s`` (exact OU discretization for the velocity error; the position error
    integrates it). ``flying``: the vehicle is off the ground (the height drift grows only then)."""
    if params.is_ideal:
        return err
    a_v = math.exp(-dt_s / params.vel_tau_s)
    kick = math.sqrt(max(0.0, 1.0 - a_v * a_v))
    a_p = math.exp(-dt_s / params.pos_tau_s)
    sig = (params.xy_vel_sigma_m_s, params.xy_vel_sigma_m_s, params.z_vel_sigma_m_s)
    v_new = [0.0, 0.0, 0.0]
    p_new = [0.0, 0.0, 0.0]
    for i in range(3):
        v = err.velocity_ned_m_s[i] * a_v + sig[i] * kick * rng.gauss(0.0, 1.0)
        v_new[i] = v
        base = err.position_ned_m[i] - (err.z_drift_m if i == 2 else 0.0)
        p_new[i] = base * a_p + v * dt_s
    drift, target = err.z_drift_m, err.z_drift_target_m
    if flying and not err.flying:  # liftoff: this flight's offset (a flight ends where it left off)
        target = drift + params.z_drift_sigma_m * rng.gauss(0.0, 1.0)
    if flying:
        drift = target + (drift - target) * math.exp(-dt_s / params.z_drift_tau_s)
    p_new[2] += drift
    return EstimatorError((p_new[0], p_new[1], p_new[2]), (v_new[0], v_new[1], v_new[2]), drift, target, flying)


def estimated(position_ned_m: Vec3, velocity_ned_m_s: Vec3, err: EstimatorError) -> tuple[Vec3, Vec3]:
    """The reported position and velocity: the truth plus the error."""
    p, v, ep, ev = position_ned_m, velocity_ned_m_s, err.position_ned_m, err.velocity_ned_m_s
    return (p[0] + ep[0], p[1] + ep[1], p[2] + ep[2]), (v[0] + ev[0], v[1] + ev[1], v[2] + ev[2])


@dataclass(frozen=True, slots=True)
class GpsFix:
    """One simulated GPS receiver sample: NED position (m) and velocity (m/s) with the receiver's noise."""

    position_ned_m: Vec3
    velocity_ned_m_s: Vec3


def gps_sample(params: EstimatorParams, position_ned_m: Vec3, velocity_ned_m_s: Vec3,
               rng: random.Random) -> GpsFix:
    """SIH's sensor_gps_sim: the truth plus white noise."""
    if params.is_ideal:
        return GpsFix(position_ned_m, velocity_ned_m_s)
    n = rng.gauss
    p, v = position_ned_m, velocity_ned_m_s
    sx, sz, sv = params.gps_xy_sigma_m, params.gps_z_sigma_m, params.gps_vel_sigma_m_s
    return GpsFix((p[0] + n(0.0, sx), p[1] + n(0.0, sx), p[2] + n(0.0, sz)),
                  (v[0] + n(0.0, sv), v[1] + n(0.0, sv), v[2] + n(0.0, sv)))


__all__ = ["ZERO_ERROR", "EstimatorError", "EstimatorParams", "GpsFix", "estimated", "gps_sample", "step"]
