"""Simulated inertial sensors. Pure: randomness comes from the caller's ``random.Random``."""

from __future__ import annotations

import random

from sitl_mock.geometry import Vec3
from sitl_mock.vehicle import VehicleParams, VehicleState


def gyro_body_rad_s(params: VehicleParams, state: VehicleState, rng: random.Random) -> Vec3:
    """A gyro sample (body FRD, rad/s): the true rate plus the constant bias and white noise."""
    r, b, s = state.rate_body_rad_s, params.gyro_bias_rad_s, params.gyro_noise_rad_s
    return (r[0] + b[0] + rng.gauss(0.0, s), r[1] + b[1] + rng.gauss(0.0, s), r[2] + b[2] + rng.gauss(0.0, s))
