"""The lockstep simulator's inner loop: several airborne physics steps of sitl_mock.vehicle.step in one call,
with the landing monitor's stop tests (sitl_mock.result.LandingMonitor) between them.

Between two control ticks the command is held (zero-order hold), so the five 250 Hz physics steps of a 50 Hz
tick need no Python object per step: ``advance`` takes the state in a work array (``work_array``: the
fields of an airborne VehicleState as ``STATE`` floats, in their order), runs up to ``n`` steps and leaves
the new state there. It is ``step``'s airborne case with an attitude setpoint — the same floating-point
operations in the same order, so the same numbers (tests/scale/test_speed.py checks it against ``step`` bit
for bit, state by state) — and it stops early, without taking the step:
- ``NEEDS_STEP``: the next step is not a plain airborne one (it would touch the ground): the caller takes
  that one with ``step``, which models the contact, and gives it to the monitor;
and, after taking a step:
- ``CHECK``: the flight may have ended there — a non-finite state, a collision (clearance < 0) or a distance
  from the target near the divergence radius: the caller gives that state to ``LandingMonitor.observe``,
  which decides (the test here is deliberately looser than the monitor's, so it never misses an end);
- ``RAN``: all ``n`` steps taken, nothing to check.
The smallest clearance over the steps taken is returned for the monitor's ``min_clearance_m`` (the same
values it would have computed state by state: ``sitl_mock.world.surface_distance_m``'s operations).

It is plain Python over floats, in the subset numba compiles: with numba installed (the ``fast`` extra)
``advance`` is the compiled function's direct entry point (sitl_mock/jit.py; the work array, the constants
and the obstacles are then float64 numpy arrays made here, and a call costs ~0.2 µs), otherwise this very
function on a list and tuples, with the same numbers either way (sitl_mock/jit.py says why;
tests/scale/test_speed.py checks both against ``step``). The state stays in the work array from call to
call: a lockstep tick builds no state object unless something needs one (``state_fields``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from sitl_mock.jit import jit

RAN, NEEDS_STEP, CHECK = 0, 1, 2

# A divergence radius is tested here at this fraction of itself, so that rounding (numba's x**2 is x*x,
# CPython's is pow(x, 2)) can never hide a state the monitor would call diverged: it only adds a check.
DIVERGENCE_CHECK_FRACTION = 1.0 - 1e-9

# The work array's length: time_s, position NED ×3, velocity NED ×3, attitude q (w, x, y, z), body rate ×3,
# thrust_n (0, 1–3, 4–6, 7–10, 11–13, 14).
STATE = 15


def advance_py(n: int, s: Any, thrust_sp_n: float, q_sp: tuple[float, float, float, float], c: Any,
               obstacles: Any) -> tuple[int, int, float]:
    """Up to ``n`` airborne steps; returns ``(status, steps_taken, min_clearance)``, the state in ``s``.

    ``s``: the work array (``work_array``; its layout beside ``STATE``), read at the start and overwritten
    with the state after the steps taken.
    ``thrust_sp_n``: the motor lag's target in N (``thrust_setpoint_n``); ``q_sp``: the attitude setpoint
    (w, x, y, z).
    ``c``: the flight's constants as ``flight_constants`` lays them out (the time step among them).
    ``obstacles``: rows (centre NED ×3, radius); ``min_clearance`` is +inf without any.
    """
    a_rate, a_motor, gain_p, gain_yaw_p, rp, ry, m, drag, g, ground_z = c[0], c[1], c[2], c[3], c[4], c[5], c[6], \
        c[7], c[8], c[9]
    w0, w1, w2, gust, period, u0, u1, u2 = c[10], c[11], c[12], c[13], c[14], c[15], c[16], c[17]
    t0, t1, t2, check_d2, vehicle_radius_m, dt = c[18], c[19], c[20], c[21], c[22], c[23]
    t, px, py, pz, vx, vy, vz = s[0], s[1], s[2], s[3], s[4], s[5], s[6]
    w, x, y, z, r0, r1, r2, thrust_n = s[7], s[8], s[9], s[10], s[11], s[12], s[13], s[14]
    bw, bx, by, bz = q_sp
    n_obs = len(obstacles)
    min_clear = math.inf
    status = RAN
    taken = 0
    while taken < n:
        if gust != 0.0:
            gs = gust * math.sin(2.0 * math.pi * t / period)
            wx, wy, wz = w0 + gs * u0, w1 + gs * u1, w2 + gs * u2
        else:
            wx, wy, wz = w0, w1, w2
        # Proportional attitude loop: 2·sign(e_w)·vec(e)/τ with e = q⁻¹ ⊗ q_sp, clamped.
        e0 = w * bw + x * bx + y * by + z * bz
        if not e0 < 0.0:
            gain, gain_yaw = gain_p, gain_yaw_p
        else:
            gain, gain_yaw = -gain_p, -gain_yaw_p
        d0 = gain * (w * bx - x * bw - y * bz + z * by)
        d1 = gain * (w * by + x * bz - y * bw - z * bx)
        d2 = gain_yaw * (w * bz - x * by + y * bx - z * bw)
        d0 = d0 if d0 < rp else rp
        d0 = d0 if d0 > -rp else -rp
        d1 = d1 if d1 < rp else rp
        d1 = d1 if d1 > -rp else -rp
        d2 = d2 if d2 < ry else ry
        d2 = d2 if d2 > -ry else -ry
        n0, n1, n2 = r0 + (d0 - r0) * a_rate, r1 + (d1 - r1) * a_rate, r2 + (d2 - r2) * a_rate
        # Attitude: exact integration of a constant body rate over dt, then normalization (w ≥ 0).
        angle = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2) * dt
        if angle < 1e-12:
            qw_, qx_, qy_, qz_ = w, x, y, z
        else:
            half = angle / 2.0
            sa = math.sin(half) * dt / angle
            qw, qx, qy, qz = math.cos(half), n0 * sa, n1 * sa, n2 * sa
            nw = w * qw - x * qx - y * qy - z * qz
            nx = w * qx + x * qw + y * qz - z * qy
            ny = w * qy - x * qz + y * qw + z * qx
            nz = w * qz + x * qy - y * qx + z * qw
            nn = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
            if nw < 0.0:
                nn = -nn
            qw_, qx_, qy_, qz_ = nw / nn, nx / nn, ny / nn, nz / nn
        new_thrust = thrust_n + (thrust_sp_n - thrust_n) * a_motor
        # Forces: thrust along −z_body, gravity, drag against the air; semi-implicit Euler.
        zb0 = 2.0 * (qx_ * qz_ + qw_ * qy_)
        zb1 = 2.0 * (qy_ * qz_ - qw_ * qx_)
        zb2 = 1.0 - 2.0 * (qx_ * qx_ + qy_ * qy_)
        ax = (-new_thrust * zb0 - drag * (vx - wx)) / m
        ay = (-new_thrust * zb1 - drag * (vy - wy)) / m
        az = (-new_thrust * zb2 - drag * (vz - wz)) / m + g
        nvx, nvy, nvz = vx + ax * dt, vy + ay * dt, vz + az * dt
        npz = pz + nvz * dt
        if npz >= ground_z:
            status = NEEDS_STEP  # the ground: ``step`` takes this one
            break
        px, py, pz = px + nvx * dt, py + nvy * dt, npz
        vx, vy, vz = nvx, nvy, nvz
        w, x, y, z = qw_, qx_, qy_, qz_
        r0, r1, r2 = n0, n1, n2
        thrust_n = new_thrust
        t = t + dt
        taken += 1
        # The monitor's tests, loosened (see the module's docstring).
        if not math.isfinite(px + py + pz + vx + vy + vz + w + x + y + z):
            status = CHECK
            break
        if n_obs > 0:
            nearest = math.inf
            for j in range(n_obs):
                o = obstacles[j]
                ox, oy, oz = o[0] - px, o[1] - py, o[2] - pz
                dist = math.sqrt(ox * ox + oy * oy + oz * oz) - o[3]
                if dist < nearest:
                    nearest = dist
            clear = nearest - vehicle_radius_m
            if clear < min_clear:
                min_clear = clear
            if clear < 0.0:
                status = CHECK
                break
        e_x, e_y, e_z = px - t0, py - t1, pz - t2
        if e_x * e_x + e_y * e_y + e_z * e_z > check_d2:
            status = CHECK
            break
    if taken:
        s[0], s[1], s[2], s[3], s[4], s[5], s[6] = t, px, py, pz, vx, vy, vz
        s[7], s[8], s[9], s[10], s[11], s[12], s[13], s[14] = w, x, y, z, r0, r1, r2, thrust_n
    return status, taken, min_clear


def work_array(compiled: bool | None = None) -> Any:
    """A work array for ``advance`` (zeros): float64 numpy when compiled, a list of floats otherwise."""
    if not (COMPILED if compiled is None else compiled):
        return [0.0] * STATE
    return np.zeros(STATE)


def load_state(s: Any, time_s: float, position_ned_m: tuple[float, float, float],
               velocity_ned_m_s: tuple[float, float, float], attitude_q: tuple[float, float, float, float],
               rate_body_rad_s: tuple[float, float, float], thrust_n: float) -> None:
    """Write an airborne state's fields into the work array ``s``."""
    s[0:STATE] = (time_s, *position_ned_m, *velocity_ned_m_s, *attitude_q, *rate_body_rad_s, thrust_n)


def state_fields(s: Any) -> tuple[float, tuple[float, float, float], tuple[float, float, float],
                                  tuple[float, float, float, float], tuple[float, float, float], float]:
    """The work array's state as (time_s, position, velocity, attitude_q, rate, thrust_n), Python floats
    (a VehicleState's fields: ``sitl_mock.vehicle.airborne_state(*state_fields(s))``)."""
    t, px, py, pz, vx, vy, vz, w, x, y, z, r0, r1, r2, th = s.tolist() if isinstance(s, np.ndarray) else s
    return t, (px, py, pz), (vx, vy, vz), (w, x, y, z), (r0, r1, r2), th


def flight_constants(params: Any, dt_s: float, wind: Any, target_ned_m: tuple[float, float, float],
                     check_radius_m: float, compiled: bool | None = None) -> Any:
    """``advance``'s ``c``: ``step``'s cached constants and the params it reads (a_rate, a_motor, gain,
    gain_yaw, max_rate_roll_pitch, max_rate_yaw, mass_kg, drag_n_s_m, gravity_m_s2, ground_z); the wind as
    ``Wind.at`` computes it (steady NED ×3, gust amplitude, gust period, gust direction ×3); the target NED;
    the squared distance from it beyond which a state is handed to the monitor; the vehicle's radius; dt."""
    from sitl_mock.vehicle import _constants

    k = _constants(params, dt_s)
    v = wind.velocity_ned_m_s
    out = (k.a_rate, k.a_motor, k.gain, k.gain_yaw, k.rp, k.ry, params.mass_kg, params.drag_n_s_m,
           params.gravity_m_s2, -params.gear_height_m,
           v[0], v[1], v[2], wind.gust_amplitude_m_s, wind.gust_period_s, *wind.gust_direction(),
           target_ned_m[0], target_ned_m[1], target_ned_m[2], check_radius_m * check_radius_m, params.radius_m,
           dt_s)
    if not (COMPILED if compiled is None else compiled):
        return tuple(float(x) for x in out)
    return np.array(out, dtype=np.float64)


def obstacle_rows(spheres: Sequence[Any], compiled: bool | None = None) -> Any:
    """The obstacles as ``advance`` takes them: (cx, cy, cz, r) rows, a numpy array when compiled."""
    rows = tuple((float(s.center_ned_m[0]), float(s.center_ned_m[1]), float(s.center_ned_m[2]), float(s.radius_m))
                 for s in spheres)
    if not (COMPILED if compiled is None else compiled):
        return rows
    return np.array(rows, dtype=np.float64).reshape(len(rows), 4)


# The import-time compile and check (sitl_mock/jit.py): a level hover beside an obstacle, with a gust.
_EXAMPLE_START = (0.0, 0.0, 0.0, -5.0, 0.1, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0)
_EXAMPLE_STATE = np.array(_EXAMPLE_START)
_EXAMPLE = (5, _EXAMPLE_STATE, 14.0, (1.0, 0.0, 0.0, 0.0),
            np.array([0.1, 0.2, 13.0, 6.0, 3.8, 1.0, 1.5, 0.1, 9.8, -0.1, 0.5, 0.0, 0.0, 0.3, 4.0, 1.0, 0.0, 0.0,
                      0.0, 0.0, 0.0, 1e4, 0.3, 0.004]),
            np.array([[3.0, 0.0, -4.0, 1.0]]))


def _same_advance(compiled: Any, python: Any) -> bool:
    """jit's check for advance, which writes the state into its work array: both runs from the same start."""
    _EXAMPLE_STATE[:] = _EXAMPLE_START
    a = compiled(), _EXAMPLE_STATE.tolist()
    _EXAMPLE_STATE[:] = _EXAMPLE_START
    b = python(), _EXAMPLE_STATE.tolist()
    return bool(a == b)


advance, COMPILED = jit(advance_py, *_EXAMPLE, same=_same_advance, direct=True)


def thrust_setpoint_n(params: Any, thrust: float) -> float:
    """The motor lag's target for a normalized thrust command, as ``step`` computes it."""
    return float(max(0.0, min(1.0, thrust)) * params.max_thrust_n)
