"""The multirotor model: translational dynamics (paper eq. 2) behind a realistic attitude and thrust response.

Frames and signs: world NED with the ground plane at z = 0 (so height h = −z), body FRD. The vehicle's
reference point is its camera: ``position_ned_m`` is the camera position, and the landing gear holds the
camera ``gear_height_m`` above the ground when it stands on it, so h never reaches 0.

What is modelled, per physics step of ``dt_s``:
- attitude: PX4-like cascade — a proportional attitude loop (time constant ``attitude_time_constant_s``)
  produces a body-rate demand clamped to the rate limits, and the body rate follows that demand with a
  first-order lag (``rate_time_constant_s``); or a body-rate setpoint drives the rate loop directly;
- thrust: first-order motor lag (``thrust_time_constant_s``) towards ``thrust · max_thrust_n`` where
  ``max_thrust_n = m g / hover_thrust``;
- forces: thrust along −body z, gravity, linear drag against the air-relative velocity (wind);
- ground: an inelastic contact at gear height with static friction; the vehicle lifts off when thrust
  exceeds its weight.
Lags are discretized exactly (``1 − exp(−dt/τ)``), so any physics step shorter than the lags is stable;
translation uses semi-implicit Euler.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl_mock.geometry import (
    IDENTITY_Q,
    Quat,
    Vec3,
    body_z_ned,
    euler_from_quat,
    quat_from_euler,
    quat_integrate,
    quat_mul,
)


@dataclass(frozen=True)
class VehicleParams:
    """Physical and inner-loop parameters of the vehicle (configs/vehicle.yaml)."""

    mass_kg: float
    gravity_m_s2: float
    hover_thrust: float  # normalized thrust (0..1) that holds the vehicle in hover, like PX4's MPC_THR_HOVER
    thrust_time_constant_s: float  # motor/propeller lag
    attitude_time_constant_s: float  # 1 / attitude P gain (PX4 MC_ROLL_P ≈ 6.5 → 0.15 s)
    yaw_weight: float  # yaw's share of the attitude gain (PX4 MC_YAW_WEIGHT)
    rate_time_constant_s: float  # closed-loop rate response
    max_rate_roll_pitch_rad_s: float
    max_rate_yaw_rad_s: float
    drag_n_s_m: float  # linear drag coefficient, N per m/s of air-relative speed
    gear_height_m: float  # camera height above ground when standing on the gear
    radius_m: float  # radius of the sphere that must stay clear of obstacles
    gyro_noise_rad_s: float  # white noise σ per gyro sample
    gyro_bias_rad_s: Vec3  # constant gyro bias, body FRD
    accel_noise_m_s2: float  # accelerometer white noise σ per sample
    accel_bias_m_s2: Vec3  # constant accelerometer bias, body FRD

    @property
    def max_thrust_n(self) -> float:
        """Thrust at normalized command 1."""
        return self.mass_kg * self.gravity_m_s2 / self.hover_thrust

    def validate(self) -> None:
        """Raise ValueError naming the first parameter out of its physical range."""
        positive = (
            "mass_kg",
            "gravity_m_s2",
            "thrust_time_constant_s",
            "attitude_time_constant_s",
            "rate_time_constant_s",
            "max_rate_roll_pitch_rad_s",
            "max_rate_yaw_rad_s",
            "gear_height_m",
            "radius_m",
        )
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 < self.hover_thrust < 1.0:
            raise ValueError(f"hover_thrust must be in (0, 1), got {self.hover_thrust}")
        for name in ("drag_n_s_m", "gyro_noise_rad_s", "accel_noise_m_s2", "yaw_weight"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True, slots=True)
class VehicleState:
    """The vehicle's true state. Position is the camera's, in NED metres; attitude rotates FRD into NED."""

    time_s: float
    position_ned_m: Vec3
    velocity_ned_m_s: Vec3
    attitude_q: Quat
    rate_body_rad_s: Vec3
    thrust_n: float
    on_ground: bool

    @property
    def height_m(self) -> float:
        """Camera height above the ground plane."""
        return -self.position_ned_m[2]


@dataclass(frozen=True, slots=True)
class VehicleCommand:
    """What the autopilot's inner loops are asked to track.

    ``thrust`` is normalized 0..1 (1 = ``max_thrust_n``). Exactly one of ``attitude_q`` (w, x, y, z, FRD→NED)
    and ``rate_body_rad_s`` is set; the autopilot validates before building one (never NaN here).
    """

    thrust: float
    attitude_q: Quat | None = None
    rate_body_rad_s: Vec3 | None = None


@dataclass(frozen=True, slots=True)
class StepEvent:
    """Something that happened during a step: first ground contact, with the velocity just before it."""

    touchdown_velocity_ned_m_s: Vec3


def initial_state(
    params: VehicleParams,
    position_ned_m: Vec3,
    velocity_ned_m_s: Vec3 = (0.0, 0.0, 0.0),
    yaw_rad: float = 0.0,
    thrust: float | None = None,
) -> VehicleState:
    """A level vehicle at a position; in the air it starts with hover thrust, on the ground with none."""
    on_ground = -position_ned_m[2] <= params.gear_height_m + 1e-9
    if thrust is None:
        thrust = 0.0 if on_ground else params.hover_thrust
    if on_ground:
        position_ned_m = (position_ned_m[0], position_ned_m[1], -params.gear_height_m)
        velocity_ned_m_s = (0.0, 0.0, 0.0)
    return VehicleState(
        time_s=0.0,
        position_ned_m=position_ned_m,
        velocity_ned_m_s=velocity_ned_m_s,
        attitude_q=quat_from_euler(0.0, 0.0, yaw_rad),
        rate_body_rad_s=(0.0, 0.0, 0.0),
        thrust_n=thrust * params.max_thrust_n,
        on_ground=on_ground,
    )


def _rate_demand(params: VehicleParams, q: Quat, q_sp: Quat) -> Vec3:
    """Body-rate demand of a proportional attitude loop: 2·sign(w)·vec(q⁻¹ q_sp) / τ, clamped."""
    w, x, y, z = q
    e = quat_mul((w, -x, -y, -z), q_sp)
    gain = 2.0 / params.attitude_time_constant_s
    if e[0] < 0.0:
        gain = -gain
    rp = params.max_rate_roll_pitch_rad_s
    ry = params.max_rate_yaw_rad_s
    return (
        max(-rp, min(rp, gain * e[1])),
        max(-rp, min(rp, gain * e[2])),
        max(-ry, min(ry, gain * params.yaw_weight * e[3])),
    )


_new = object.__new__
_SET_STATE = tuple(VehicleState.__dict__[f].__set__ for f in ("time_s", "position_ned_m", "velocity_ned_m_s",
                                                                 "attitude_q", "rate_body_rad_s", "thrust_n",
                                                                 "on_ground"))


def airborne_state(time_s: float, position_ned_m: Vec3, velocity_ned_m_s: Vec3, attitude_q: Quat,
                    rate_body_rad_s: Vec3, thrust_n: float) -> VehicleState:
    """VehicleState(..., on_ground=False) without the frozen dataclass's __init__ (half its cost: this is
    built every physics step); the same object, field for field."""
    st = _new(VehicleState)
    s0, s1, s2, s3, s4, s5, s6 = _SET_STATE
    s0(st, time_s)
    s1(st, position_ned_m)
    s2(st, velocity_ned_m_s)
    s3(st, attitude_q)
    s4(st, rate_body_rad_s)
    s5(st, thrust_n)
    s6(st, False)
    return st


@dataclass(frozen=True, slots=True)
class _StepConstants:
    """What ``step`` derives from the parameters and dt alone (cached: the same values, computed once)."""

    a_rate: float
    a_motor: float
    gain: float
    gain_yaw: float
    rp: float
    ry: float
    max_thrust_n: float


_last_constants: tuple[VehicleParams | None, float, _StepConstants | None] = (None, 0.0, None)


def _constants(params: VehicleParams, dt_s: float) -> _StepConstants:
    global _last_constants
    p, dt, k = _last_constants
    if p is params and dt == dt_s and k is not None:
        return k
    gain = 2.0 / params.attitude_time_constant_s
    k = _StepConstants(
        a_rate=1.0 - math.exp(-dt_s / params.rate_time_constant_s),
        a_motor=1.0 - math.exp(-dt_s / params.thrust_time_constant_s),
        gain=gain,
        gain_yaw=gain * params.yaw_weight,
        rp=params.max_rate_roll_pitch_rad_s,
        ry=params.max_rate_yaw_rad_s,
        max_thrust_n=params.max_thrust_n,
    )
    _last_constants = (params, dt_s, k)
    return k


def step(
    params: VehicleParams,
    state: VehicleState,
    command: VehicleCommand,
    dt_s: float,
    wind_ned_m_s: Vec3 = (0.0, 0.0, 0.0),
) -> tuple[VehicleState, StepEvent | None]:
    """Advance the vehicle by dt_s; return the new state and the touchdown event if contact began.

    The helpers (_rate_demand, quat_integrate, body_z_ned) are written out inline here, with the same
    floating-point operations in the same order, because this runs a quarter of a million times a minute in
    a sweep; tests/unit/test_vehicle.py checks it against the helpers bit for bit.
    """
    k = _constants(params, dt_s)
    rp, ry = k.rp, k.ry
    w, x, y, z = state.attitude_q
    # Inner loops.
    if command.rate_body_rad_s is not None:
        # A rate setpoint is clamped to the same limits the attitude loop's demands are (PX4's MC_*RATE_MAX).
        c0, c1, c2 = command.rate_body_rad_s
        d0, d1, d2 = max(-rp, min(rp, c0)), max(-rp, min(rp, c1)), max(-ry, min(ry, c2))
    elif command.attitude_q is not None:
        # Proportional attitude loop: 2·sign(e_w)·vec(e)/τ with e = q⁻¹ ⊗ q_sp, clamped.
        bw, bx, by, bz = command.attitude_q
        e0 = w * bw + x * bx + y * by + z * bz
        gain, gain_yaw = (k.gain, k.gain_yaw) if not e0 < 0.0 else (-k.gain, -k.gain_yaw)
        d0 = gain * (w * bx - x * bw - y * bz + z * by)
        d1 = gain * (w * by + x * bz - y * bw - z * bx)
        d2 = gain_yaw * (w * bz - x * by + y * bx - z * bw)
        # max(-r, min(r, d)) spelled out (builtin min/max calls cost more than the rest of the loop).
        d0 = d0 if d0 < rp else rp
        d0 = d0 if d0 > -rp else -rp
        d1 = d1 if d1 < rp else rp
        d1 = d1 if d1 > -rp else -rp
        d2 = d2 if d2 < ry else ry
        d2 = d2 if d2 > -ry else -ry
    else:
        d0 = d1 = d2 = 0.0
    a_rate = k.a_rate
    r0, r1, r2 = state.rate_body_rad_s
    r0, r1, r2 = r0 + (d0 - r0) * a_rate, r1 + (d1 - r1) * a_rate, r2 + (d2 - r2) * a_rate
    rate = (r0, r1, r2)
    # Attitude: exact integration of a constant body rate over dt, then normalization (w ≥ 0).
    angle = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2) * dt_s
    if angle < 1e-12:
        q = state.attitude_q
    else:
        half = angle / 2.0
        sa = math.sin(half) * dt_s / angle
        qw, qx, qy, qz = math.cos(half), r0 * sa, r1 * sa, r2 * sa
        nw = w * qw - x * qx - y * qy - z * qz
        nx = w * qx + x * qw + y * qz - z * qy
        ny = w * qy - x * qz + y * qw + z * qx
        nz = w * qz + x * qy - y * qx + z * qw
        n = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        if nw < 0.0:
            n = -n
        w, x, y, z = nw / n, nx / n, ny / n, nz / n
        q = (w, x, y, z)
    thrust_sp_n = max(0.0, min(1.0, command.thrust)) * k.max_thrust_n
    thrust_n = state.thrust_n + (thrust_sp_n - state.thrust_n) * k.a_motor

    # Forces: thrust along −z_body, gravity, drag against the air.
    m = params.mass_kg
    zb0, zb1, zb2 = 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)
    vx, vy, vz = state.velocity_ned_m_s
    c = params.drag_n_s_m
    ax = (-thrust_n * zb0 - c * (vx - wind_ned_m_s[0])) / m
    ay = (-thrust_n * zb1 - c * (vy - wind_ned_m_s[1])) / m
    az = (-thrust_n * zb2 - c * (vz - wind_ned_m_s[2])) / m + params.gravity_m_s2

    px, py, pz = state.position_ned_m
    time_s = state.time_s + dt_s
    ground_z = -params.gear_height_m
    if state.on_ground:
        if az < 0.0:
            # Thrust beats weight: lift off from the resting position.
            vx, vy, vz = ax * dt_s, ay * dt_s, az * dt_s
            new = VehicleState(time_s, (px + vx * dt_s, py + vy * dt_s, pz + vz * dt_s), (vx, vy, vz), q, rate,
                               thrust_n, False)
            return new, None
        # Resting on the gear: the ground holds it level and still; yaw is kept.
        _, _, yaw = euler_from_quat(q)
        new = VehicleState(time_s, (px, py, ground_z), (0.0, 0.0, 0.0), quat_from_euler(0.0, 0.0, yaw),
                           (0.0, 0.0, 0.0), thrust_n, True)
        return new, None

    vx, vy, vz = vx + ax * dt_s, vy + ay * dt_s, vz + az * dt_s
    px, py, pz = px + vx * dt_s, py + vy * dt_s, pz + vz * dt_s
    if pz >= ground_z:
        # Inelastic touchdown on the gear; the event carries the velocity at impact.
        event = StepEvent((vx, vy, vz))
        _, _, yaw = euler_from_quat(q)
        new = VehicleState(time_s, (px, py, ground_z), (0.0, 0.0, 0.0), quat_from_euler(0.0, 0.0, yaw),
                           (0.0, 0.0, 0.0), thrust_n, True)
        return new, event
    return airborne_state(time_s, (px, py, pz), (vx, vy, vz), q, rate, thrust_n), None


def step_reference(
    params: VehicleParams,
    state: VehicleState,
    command: VehicleCommand,
    dt_s: float,
    wind_ned_m_s: Vec3 = (0.0, 0.0, 0.0),
) -> tuple[VehicleState, StepEvent | None]:
    """``step`` written with the geometry helpers: the readable definition, kept to test ``step`` against."""
    if command.rate_body_rad_s is not None:
        rp, ry = params.max_rate_roll_pitch_rad_s, params.max_rate_yaw_rad_s
        c0, c1, c2 = command.rate_body_rad_s
        demand = (max(-rp, min(rp, c0)), max(-rp, min(rp, c1)), max(-ry, min(ry, c2)))
    elif command.attitude_q is not None:
        demand = _rate_demand(params, state.attitude_q, command.attitude_q)
    else:
        demand = (0.0, 0.0, 0.0)
    a_rate = 1.0 - math.exp(-dt_s / params.rate_time_constant_s)
    r0, r1, r2 = state.rate_body_rad_s
    rate = (r0 + (demand[0] - r0) * a_rate, r1 + (demand[1] - r1) * a_rate, r2 + (demand[2] - r2) * a_rate)
    q = quat_integrate(state.attitude_q, rate, dt_s)
    a_motor = 1.0 - math.exp(-dt_s / params.thrust_time_constant_s)
    thrust_sp_n = max(0.0, min(1.0, command.thrust)) * params.max_thrust_n
    thrust_n = state.thrust_n + (thrust_sp_n - state.thrust_n) * a_motor
    m = params.mass_kg
    zb = body_z_ned(q)
    vx, vy, vz = state.velocity_ned_m_s
    c = params.drag_n_s_m
    ax = (-thrust_n * zb[0] - c * (vx - wind_ned_m_s[0])) / m
    ay = (-thrust_n * zb[1] - c * (vy - wind_ned_m_s[1])) / m
    az = (-thrust_n * zb[2] - c * (vz - wind_ned_m_s[2])) / m + params.gravity_m_s2
    px, py, pz = state.position_ned_m
    time_s = state.time_s + dt_s
    ground_z = -params.gear_height_m
    if state.on_ground:
        if az < 0.0:
            vx, vy, vz = ax * dt_s, ay * dt_s, az * dt_s
            return VehicleState(time_s, (px + vx * dt_s, py + vy * dt_s, pz + vz * dt_s), (vx, vy, vz), q, rate,
                                thrust_n, False), None
        _, _, yaw = euler_from_quat(q)
        return VehicleState(time_s, (px, py, ground_z), (0.0, 0.0, 0.0), quat_from_euler(0.0, 0.0, yaw),
                            (0.0, 0.0, 0.0), thrust_n, True), None
    vx, vy, vz = vx + ax * dt_s, vy + ay * dt_s, vz + az * dt_s
    px, py, pz = px + vx * dt_s, py + vy * dt_s, pz + vz * dt_s
    if pz >= ground_z:
        _, _, yaw = euler_from_quat(q)
        return VehicleState(time_s, (px, py, ground_z), (0.0, 0.0, 0.0), quat_from_euler(0.0, 0.0, yaw),
                            (0.0, 0.0, 0.0), thrust_n, True), StepEvent((vx, vy, vz))
    return VehicleState(time_s, (px, py, pz), (vx, vy, vz), q, rate, thrust_n, False), None


__all__ = [
    "IDENTITY_Q",
    "StepEvent",
    "VehicleCommand",
    "VehicleParams",
    "VehicleState",
    "airborne_state",
    "initial_state",
    "step",
    "step_reference",
]
