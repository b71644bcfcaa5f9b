"""Simulated inertial sensors. Pure: randomness comes from the caller's ``random.Random``.

Accelerometer: what a real one measures is the specific force — every force on the vehicle except gravity,
per unit mass, in body FRD (m/s²). In the air that is the rotors' thrust along −z_body (the motor-lagged
``state.thrust_n``) and the drag against the air-relative velocity; level hover reads (0, 0, −g). Resting on
the ground the contact force holds the vehicle still, so it reads −g e3 rotated into the body whatever the
thrust. (The ground impact itself — one physics step — is not modelled as a spike: the model is a function
of one state, not of its history.) The mock's HIGHRES_IMU and the lockstep simulator's IMU both should use
``accel_body_frd_m_s2`` so the two cannot differ.
"""

from __future__ import annotations

import random

from sitl_mock.geometry import Vec3, body_z_ned, rotate_inverse
from sitl_mock.vehicle import VehicleParams, VehicleState


def gyro_body_rad_s(params: VehicleParams, state: VehicleState, rng: random.Random) -> Vec3:
    """A gyro sample (body FRD, rad/s): the true rate plus the constant bias and white noise."""
    g = rng.gauss
    return gyro_from_normals(params, state, g(), g(), g())


def gyro_from_normals(params: VehicleParams, state: VehicleState, z0: float, z1: float, z2: float) -> Vec3:
    """``gyro_body_rad_s`` given its three standard normal draws (the same numbers: ``gauss(0, s)`` is
    ``0.0 + z * s``), for a caller that draws its normals in blocks."""
    r, b, s = state.rate_body_rad_s, params.gyro_bias_rad_s, params.gyro_noise_rad_s
    return (r[0] + b[0] + (0.0 + z0 * s), r[1] + b[1] + (0.0 + z1 * s), r[2] + b[2] + (0.0 + z2 * s))


def specific_force_body_frd_m_s2(params: VehicleParams, state: VehicleState,
                                 wind_ned_m_s: Vec3 = (0.0, 0.0, 0.0)) -> Vec3:
    """The true specific force (body FRD, m/s², no gravity) at a state, with the wind the step used.

    In the air: (−thrust · R e3 − c (v − wind)) / m rotated into the body, the same forces as
    sitl_mock.vehicle.step; on the ground: −g e3 rotated into the body.
    """
    q = state.attitude_q
    if state.on_ground:
        return rotate_inverse(q, (0.0, 0.0, -params.gravity_m_s2))
    m, c, t = params.mass_kg, params.drag_n_s_m, state.thrust_n
    zb = body_z_ned(q)
    v = state.velocity_ned_m_s
    f_ned = (
        (-t * zb[0] - c * (v[0] - wind_ned_m_s[0])) / m,
        (-t * zb[1] - c * (v[1] - wind_ned_m_s[1])) / m,
        (-t * zb[2] - c * (v[2] - wind_ned_m_s[2])) / m,
    )
    return rotate_inverse(q, f_ned)


def accel_body_frd_m_s2(params: VehicleParams, state: VehicleState, rng: random.Random,
                        wind_ned_m_s: Vec3 = (0.0, 0.0, 0.0)) -> Vec3:
    """An accelerometer sample (body FRD, m/s²): the specific force plus the constant bias and white noise."""
    f = specific_force_body_frd_m_s2(params, state, wind_ned_m_s)
    b, s = params.accel_bias_m_s2, params.accel_noise_m_s2
    return (f[0] + b[0] + rng.gauss(0.0, s), f[1] + b[1] + rng.gauss(0.0, s), f[2] + b[2] + rng.gauss(0.0, s))
