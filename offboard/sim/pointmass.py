"""The paper's ideal model: a point mass with perfect attitude, eq. (2), flown by the law.

With the thrust direction and magnitude applied instantly, the law's commanded acceleration (gravity already
compensated, offboard.law) *is* the acceleration: ξ̈ = a(ξ, v). The law sees what the paper's section 5 sees
without noise — the target bearing b = −ξ/|ξ|, w = v/h and, for every sphere (spherical camera: always
visible), p_i towards its nearest surface point and ḋ_i/d_i = −v·p_i/d_i — and is evaluated through
offboard.law.acceleration, the same code LandingLaw.step runs. Its one piece of memory, γ̄_i = ∫ ḋ_i/d_i dt
(eq. 7), is integrated here as extra states of the ODE (so RK4's sub-stages do not advance the law), from the
start of the flight, which is when every obstacle is first seen; eq. (7) says γ̄_i = ln(d_i(t)/d_i(0)).

Integration is classical RK4 with a step that shrinks with the height h and the obstacle distance d,
dt = min(max_step_s, c·h/k, c·d/(k + k_D), m·h/|v|, m·d/|v|): the damping −k v/h has the time constant h/k,
so the dynamics stiffen as h → 0 (RK4 is stable for k·dt/h < 2.78, hence c ≤ 2.5), and m bounds the relative
change of h, d and the bearing per step.

A flight ends at the gear height (``gear_height_m``: the camera touches down there; the crossing is refined
by interpolation and reported with its speed and horizontal error), below ``stop_height_m`` (the paper's point
only tends to the ground), on contact with an obstacle (surface distance ≤ ``vehicle_radius_m`` + 1 mm), when the
state stops being finite, or at ``time_limit_s``. Pure, deterministic, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

from offboard.config import LawConfig, with_gain_overrides
from offboard.law import LawGains, acceleration
from offboard.measurements import Measurements, ObstacleMeasurement
from offboard.vec import Vec3
from sitl_mock.scenario import Scenario
from sitl_mock.world import Sphere

# Contact is declared this close to a sphere (m): the step shrinks with the distance, so without a tolerance a
# point driven into a sphere would approach its surface in ever smaller steps instead of reaching it.
CONTACT_TOLERANCE_M = 1e-3


class PointMassEnd(StrEnum):
    """How a point-mass flight ended."""

    TOUCHDOWN = "touchdown"  # camera reached the gear height
    STOPPED = "stopped"  # h fell below stop_height_m (no gear)
    COLLIDED = "collided"  # surface distance to a sphere ≤ vehicle radius (+ CONTACT_TOLERANCE_M)
    TIME_LIMIT = "time_limit"
    DIVERGED = "diverged"  # non-finite state or command
    CROSSED_GROUND = "crossed_ground"  # h ≤ 0 without a gear: what Theorem 1 (item 1) rules out


@dataclass(frozen=True)
class PointMassConfig:
    """Integration and stopping parameters (s, m)."""

    step_fraction: float = 0.25  # c in dt ≤ c·h/k and c·d/(k+k_D): RK4 is stable on the damping to c ≈ 2.78
    motion_fraction: float = 0.1  # m in dt ≤ m·h/|v| and m·d/|v|: h and d change by at most ~m of themselves
    max_step_s: float = 0.02
    time_limit_s: float = 120.0
    gear_height_m: float | None = None  # touchdown height of the camera, None for the paper's point
    stop_height_m: float = 1e-4  # end when h falls below this (used when there is no gear)
    vehicle_radius_m: float = 0.0  # collision when the surface distance is ≤ this
    record_every_s: float | None = 0.0  # 0: every step, None: only start and end

    def validate(self) -> None:
        """Raise ValueError naming the first parameter out of range."""
        if not 0.0 < self.step_fraction <= 2.5:
            raise ValueError(f"step_fraction must be in (0, 2.5], got {self.step_fraction}")
        if not 0.0 < self.motion_fraction <= 0.5:
            raise ValueError(f"motion_fraction must be in (0, 0.5], got {self.motion_fraction}")
        for name in ("max_step_s", "time_limit_s", "stop_height_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be a finite number > 0, got {v}")
        if self.gear_height_m is not None and not self.gear_height_m > 0.0:
            raise ValueError(f"gear_height_m must be > 0, got {self.gear_height_m}")
        if not self.vehicle_radius_m >= 0.0:
            raise ValueError(f"vehicle_radius_m must be >= 0, got {self.vehicle_radius_m}")


@dataclass(frozen=True, slots=True)
class PointMassSample:
    """One instant: time (s), position and velocity (NED m, m/s), the law's acceleration (NED m/s², gravity
    not included) and each obstacle's γ̄_i."""

    time_s: float
    position_ned_m: Vec3
    velocity_ned_m_s: Vec3
    accel_ned_m_s2: Vec3
    gamma_bar: tuple[float, ...]


@dataclass(frozen=True)
class PointMassFlight:
    """A finished point-mass flight.

    ``touchdown_*`` are set when it ended at the gear height: horizontal distance from the target (m), speed
    and downward speed (m/s). ``min_clearance_m`` is the smallest surface distance to any sphere minus the
    vehicle radius (None without spheres). ``steps`` counts RK4 steps.
    """

    end: PointMassEnd
    time_s: float
    final: PointMassSample
    trajectory: tuple[PointMassSample, ...]
    touchdown_error_m: float | None
    touchdown_speed_m_s: float | None
    touchdown_vertical_speed_m_s: float | None
    min_clearance_m: float | None
    steps: int


# State layout: (x, y, z, vx, vy, vz, γ̄_1, ..., γ̄_n) as a tuple of floats, NED relative to the target.
State = tuple[float, ...]


@dataclass(frozen=True)
class _Obstacle:
    """A sphere relative to the target: centre (NED m) and radius (m)."""

    cx: float
    cy: float
    cz: float
    r: float


def ideal_measurements(time_s: float, xi_ned_m: Vec3, velocity_ned_m_s: Vec3,
                       obstacles: Sequence[Sphere], target_ned_m: Vec3 = (0.0, 0.0, 0.0)) -> Measurements:
    """The paper's noise-free measurements at a state (ξ relative to the target; spheres in world NED)."""
    obs = tuple(_Obstacle(s.center_ned_m[0] - target_ned_m[0], s.center_ned_m[1] - target_ned_m[1],
                          s.center_ned_m[2] - target_ned_m[2], s.radius_m) for s in obstacles)
    m, _ = _measure(time_s, (*xi_ned_m, *velocity_ned_m_s), obs)
    return m


def _measure(t: float, s: State, obs: tuple[_Obstacle, ...]) -> tuple[Measurements, tuple[float, ...]]:
    """Measurements at state s, and each obstacle's ḋ_i/d_i (the γ̄_i derivatives)."""
    x, y, z, vx, vy, vz = s[0], s[1], s[2], s[3], s[4], s[5]
    r = math.sqrt(x * x + y * y + z * z)
    h = -z
    bearing = (-x / r, -y / r, -z / r)
    w = (vx / h, vy / h, vz / h)
    seen: list[ObstacleMeasurement] = []
    rates: list[float] = []
    for i, o in enumerate(obs):
        dx, dy, dz = o.cx - x, o.cy - y, o.cz - z
        dc = math.sqrt(dx * dx + dy * dy + dz * dz)
        p = (dx / dc, dy / dc, dz / dc)
        d = dc - o.r
        rate = -(vx * p[0] + vy * p[1] + vz * p[2]) / d  # ḋ/d with ḋ = −v·p
        seen.append(ObstacleMeasurement(i, p, rate))
        rates.append(rate)
    return Measurements(t, bearing, w, tuple(seen)), tuple(rates)


_NO_GAMMAS: dict[int, float] = {}


def _deriv(gains: LawGains, t: float, s: State, obs: tuple[_Obstacle, ...]) -> tuple[State, Vec3]:
    m, rates = _measure(t, s, obs)
    gbar = {i: s[6 + i] for i in range(len(obs))} if obs else _NO_GAMMAS
    a = acceleration(gains, m, gbar).accel_ned_m_s2
    return (s[3], s[4], s[5], a[0], a[1], a[2], *rates), a


def _axpy(a: float, x: State, y: State) -> State:
    return tuple([yi + a * xi for xi, yi in zip(x, y)])  # noqa: B905 - equal lengths by construction


def _rk4(gains: LawGains, t: float, s: State, dt: float, obs: tuple[_Obstacle, ...],
         k1: State) -> State:
    k2, _ = _deriv(gains, t + 0.5 * dt, _axpy(0.5 * dt, k1, s), obs)
    k3, _ = _deriv(gains, t + 0.5 * dt, _axpy(0.5 * dt, k2, s), obs)
    k4, _ = _deriv(gains, t + dt, _axpy(dt, k3, s), obs)
    c = dt / 6.0
    return tuple([si + c * (a + 2.0 * (b + cc) + d) for si, a, b, cc, d in zip(s, k1, k2, k3, k4)])  # noqa: B905


def _surface_distance(s: State, obs: tuple[_Obstacle, ...]) -> float:
    return min((math.sqrt((o.cx - s[0]) ** 2 + (o.cy - s[1]) ** 2 + (o.cz - s[2]) ** 2) - o.r for o in obs),
               default=math.inf)


def _sample(t: float, s: State, a: Vec3, target: Vec3) -> PointMassSample:
    return PointMassSample(t, (s[0] + target[0], s[1] + target[1], s[2] + target[2]), (s[3], s[4], s[5]), a,
                           tuple(s[6:]))


def _hermite_crossing(s0: State, f0: State, s1: State, f1: State, dt: float, z_cross: float) -> float:
    """Fraction θ ∈ [0, 1] of the step at which z reaches z_cross (cubic Hermite in z, bisection)."""
    z0, z1, dz0, dz1 = s0[2], s1[2], f0[2] * dt, f1[2] * dt

    def z(th: float) -> float:
        h00 = 2 * th**3 - 3 * th**2 + 1
        h10 = th**3 - 2 * th**2 + th
        h01 = -2 * th**3 + 3 * th**2
        h11 = th**3 - th**2
        return h00 * z0 + h10 * dz0 + h01 * z1 + h11 * dz1

    lo, hi = 0.0, 1.0
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if z(mid) < z_cross:  # still above (NED: z < z_cross means higher)
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def simulate(gains: LawGains, start_ned_m: Vec3, velocity_ned_m_s: Vec3 = (0.0, 0.0, 0.0),
             obstacles: Sequence[Sphere] = (), config: PointMassConfig | None = None,
             target_ned_m: Vec3 = (0.0, 0.0, 0.0)) -> PointMassFlight:
    """Fly the point mass from a start (world NED, camera above the ground plane z = 0) to its end."""
    cfg = config or PointMassConfig()
    cfg.validate()
    gains.validate()
    tx, ty, tz = target_ned_m
    if start_ned_m[2] >= 0.0:
        raise ValueError(f"start height must be > 0 (z_ned < 0), got z = {start_ned_m[2]}")
    obs = tuple(_Obstacle(o.center_ned_m[0] - tx, o.center_ned_m[1] - ty, o.center_ned_m[2] - tz, o.radius_m)
                for o in obstacles)
    s: State = (start_ned_m[0] - tx, start_ned_m[1] - ty, start_ned_m[2] - tz, *velocity_ned_m_s,
                *(0.0 for _ in obs))
    gear = cfg.gear_height_m
    stop_h = gear if gear is not None else cfg.stop_height_m
    k, kd = gains.k_m_s, (gains.k_d_m_s if gains.use_damping else 0.0)
    c_stiff, c_move = cfg.step_fraction, cfg.motion_fraction
    t = 0.0
    f, a = _deriv(gains, t, s, obs)
    traj: list[PointMassSample] = [_sample(t, s, a, target_ned_m)]
    next_rec = cfg.record_every_s
    min_surface = _surface_distance(s, obs)
    end = PointMassEnd.TIME_LIMIT
    td: tuple[float, float, float] | None = None
    steps = 0
    while t < cfg.time_limit_s:
        h = -s[2]
        speed = math.sqrt(s[3] * s[3] + s[4] * s[4] + s[5] * s[5]) + 1e-300
        dt = min(c_stiff * h / k, c_move * h / speed, cfg.max_step_s, cfg.time_limit_s - t)
        if obs:
            d = _step_clearance(s, obs)
            dt = min(dt, c_stiff * d / (k + kd), c_move * d / speed)
        s1 = _rk4(gains, t, s, dt, obs, f)
        steps += 1
        if not math.isfinite(sum(s1)):  # a NaN or inf anywhere (or an overflow of the sum: diverged too)
            end = PointMassEnd.DIVERGED
            break
        if -s1[2] <= 0.0 and gear is None:
            end = PointMassEnd.CROSSED_GROUND
            break
        try:
            f1, a1 = _deriv(gains, t + dt, s1, obs)
        except (ZeroDivisionError, ValueError):
            end = PointMassEnd.DIVERGED
            break
        if -s1[2] <= stop_h:
            if gear is not None:
                th = _hermite_crossing(s, f, s1, f1, dt, -gear)
                dt_c = th * dt
                sc = _rk4(gains, t, s, dt_c, obs, f)  # re-integrate exactly to the crossing
                fc, ac = _deriv(gains, t + dt_c, sc, obs)
                t, s, f, a = t + dt_c, sc, fc, ac
                vx, vy, vz = s[3], s[4], s[5]
                td = (math.hypot(s[0], s[1]), math.sqrt(vx * vx + vy * vy + vz * vz), vz)
                end = PointMassEnd.TOUCHDOWN
            else:
                t, s, f, a = t + dt, s1, f1, a1
                end = PointMassEnd.STOPPED
            min_surface = min(min_surface, _surface_distance(s, obs))
            break
        t, s, f, a = t + dt, s1, f1, a1
        min_surface = min(min_surface, _surface_distance(s, obs))
        if min_surface <= cfg.vehicle_radius_m + CONTACT_TOLERANCE_M:
            end = PointMassEnd.COLLIDED
            break
        if next_rec is not None and t >= next_rec:
            traj.append(_sample(t, s, a, target_ned_m))
            next_rec = t + cfg.record_every_s if cfg.record_every_s else t
    final = _sample(t, s, a, target_ned_m)
    if traj[-1].time_s != t:
        traj.append(final)
    return PointMassFlight(
        end=end,
        time_s=t,
        final=final,
        trajectory=tuple(traj),
        touchdown_error_m=td[0] if td else None,
        touchdown_speed_m_s=td[1] if td else None,
        touchdown_vertical_speed_m_s=td[2] if td else None,
        min_clearance_m=(min_surface - cfg.vehicle_radius_m) if obs else None,
        steps=steps,
    )


def _step_clearance(s: State, obs: tuple[_Obstacle, ...]) -> float:
    """Smallest surface distance (m) from state s to the spheres (inf without spheres)."""
    return max(_surface_distance(s, obs), 1e-9)


def fly_scenario(scenario: Scenario, law: LawConfig, config: PointMassConfig | None = None) -> PointMassFlight:
    """Fly a scenario file's start, target and spheres on the ideal model (the scenario's gains applied)."""
    law = with_gain_overrides(law, scenario.gains, scenario.source)
    st = scenario.start
    return simulate(law.gains, st.position_ned_m, st.velocity_ned_m_s, scenario.obstacles, config,
                    scenario.target_ned_m)
