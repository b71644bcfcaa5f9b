"""The landing law of Rosa, Hamel, Mahony and Samson (IFAC 2014), in acceleration form.

With ξ the camera position relative to the landing point, h the height, v the velocity (all NED), the
paper's law (9) is a_L = −k (v/h + λ ξ/|ξ|). It is computed here from sensor quantities only: the target
bearing b = −ξ/|ξ| and w = v/h, so a_L = −k w + k Λ b, where Λ = diag(λ_xy, λ_xy, λ_z). The paper has
λ_xy = λ_z = λ (= 1 s⁻¹ in its units); the product's default makes the horizontal bearing gain larger, so
that the path turns vertical near the ground and touches down on the point (see docs and configs/law/).

Obstacle terms (paper eq. 10 and 13), each switchable:
- damping  a_D = k_D Σ (ḋ_i/d_i) p_i   (ḋ_i/d_i from the flow divergence, negative when closing);
- repulsion a_R = k_R Σ γ_i p_i,  γ_i = min(0, γ̄_i), γ̄_i = ∫ ḋ_i/d_i dt = ln(d_i(t)/d_i(0)) integrated
  from the moment obstacle i is first observed (eq. 7–8).

Units: k and k_D in m/s (they multiply 1/s rates), k·λ and k_R in m/s².

When a measurement is missing the law does not invent it; ``lost_target`` says what to do:
- ``hold``: brake on the flow, a = −k w (comes to rest over the ground, holds height);
- ``descend``: a = −k w + k λ_z c e3 with c = ``lost_descent_fraction``: a descent whose speed the flow
  scales with height (v_z → λ_z c h), so it still slows to a soft touchdown;
and without w the law commands a = 0 (level, hover thrust) and says so in the output's mode.

Before the target has ever been seen, ``unseen_target: climb`` first climbs on the flow for up to
``acquire_climb_s`` seconds, a = −k (w + c e3) with c = ``acquire_climb_1_s`` (so h grows by a factor
e^(c t): a gentle rise whose speed scales with height, no height needed), to look over what hides the target
and see it less obliquely; then it holds. ``hold`` holds from the start.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum

from offboard.measurements import Measurements
from offboard.vec import ZERO, Vec3, add, finite, scale


class LostTarget(StrEnum):
    """Response when the target bearing is missing."""

    HOLD = "hold"
    DESCEND = "descend"


class UnseenTarget(StrEnum):
    """Response before the target has been seen for the first time."""

    HOLD = "hold"
    CLIMB = "climb"


class LawMode(StrEnum):
    """What the law did with this measurement."""

    TRACK = "track"  # target and flow: the full law
    HOLD = "hold"  # no target: brake on the flow
    DESCEND = "descend"  # no target: cautious descent on the flow
    ACQUIRE = "acquire"  # target never seen yet: climbing on the flow to find it
    BLIND = "blind"  # no valid flow: level at hover thrust


@dataclass(frozen=True)
class LawGains:
    """Gains and switches of the law (configs/law/*.yaml)."""

    k_m_s: float = 1.0
    lambda_xy_1_s: float = 1.0
    lambda_z_1_s: float = 1.0
    k_d_m_s: float = 1.0
    k_r_m_s2: float = 0.1
    use_damping: bool = True
    use_repulsion: bool = True
    lost_target: LostTarget = LostTarget.HOLD
    lost_descent_fraction: float = 0.3
    unseen_target: UnseenTarget = UnseenTarget.HOLD
    acquire_climb_1_s: float = 0.1
    acquire_climb_s: float = 15.0

    def validate(self) -> None:
        """Raise ValueError naming the first gain out of range."""
        for name in ("k_m_s", "lambda_xy_1_s", "lambda_z_1_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be a finite number > 0, got {v}")
        for name in ("k_d_m_s", "k_r_m_s2", "lost_descent_fraction", "acquire_climb_1_s", "acquire_climb_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")


@dataclass(frozen=True, slots=True)
class LawOutput:
    """The commanded acceleration (NED, m/s², gravity not included) and its parts."""

    accel_ned_m_s2: Vec3
    landing_ned_m_s2: Vec3
    damping_ned_m_s2: Vec3
    repulsion_ned_m_s2: Vec3
    mode: LawMode


@dataclass
class _Track:
    gamma_bar: float = 0.0
    last_time_s: float = 0.0
    last_rate_1_s: float = 0.0


@dataclass
class LandingLaw:
    """The law with its state: the per-obstacle divergence integrals γ̄_i, and whether (and since when) the
    target has been seen, for the acquisition climb.

    Deterministic and free of I/O: ``step`` takes a Measurements and returns a LawOutput. Measurements must
    arrive in time order; ``reset`` forgets the obstacles and the target.
    """

    gains: LawGains
    _tracks: dict[int, _Track] = field(default_factory=dict)
    _target_seen: bool = False
    _first_time_s: float | None = None

    def __post_init__(self) -> None:
        self.gains.validate()

    def reset(self) -> None:
        """Forget every obstacle (γ̄ restarts at 0 on next sight) and the target's first sight."""
        self._tracks.clear()
        self._target_seen = False
        self._first_time_s = None

    def gamma(self, obstacle_id: int) -> float:
        """γ_i = min(0, γ̄_i) for a tracked obstacle, 0 for an unknown one."""
        t = self._tracks.get(obstacle_id)
        return min(0.0, t.gamma_bar) if t else 0.0

    def step(self, m: Measurements) -> LawOutput:
        """The acceleration command for one measurement instant (advances each obstacle's γ̄_i)."""
        for ob in m.obstacles:
            if not (finite(ob.bearing_ned) and math.isfinite(ob.ddot_over_d_1_s)):
                continue
            track = self._tracks.get(ob.obstacle_id)
            if track is None:
                # First sight: d_i(0) is now, γ̄_i starts at 0 (eq. 7).
                self._tracks[ob.obstacle_id] = _Track(0.0, m.time_s, ob.ddot_over_d_1_s)
            else:
                # Trapezoidal integral of ḋ/d over the measurement interval.
                dt = max(0.0, m.time_s - track.last_time_s)
                track.gamma_bar += 0.5 * (track.last_rate_1_s + ob.ddot_over_d_1_s) * dt
                track.last_time_s = m.time_s
                track.last_rate_1_s = ob.ddot_over_d_1_s
        if self._first_time_s is None:
            self._first_time_s = m.time_s
        if m.target_bearing_ned is not None and finite(m.target_bearing_ned):
            self._target_seen = True
        acquiring = (not self._target_seen and self.gains.unseen_target is UnseenTarget.CLIMB
                     and m.time_s - self._first_time_s < self.gains.acquire_climb_s)
        return acceleration(self.gains, m, {i: t.gamma_bar for i, t in self._tracks.items()}, acquiring)


def acceleration(gains: LawGains, m: Measurements, gamma_bar: Mapping[int, float],
                 acquiring: bool = False) -> LawOutput:
    """The law's command for one measurement, given each obstacle's divergence integral γ̄_i (pure).

    ``gamma_bar`` maps obstacle ids to γ̄_i = ∫ ḋ_i/d_i dt (eq. 7; missing ids count as 0); the repulsion uses
    γ_i = min(0, γ̄_i) (eq. 8). LandingLaw.step is this function plus the bookkeeping of γ̄_i; a simulator
    that integrates γ̄_i itself (e.g. as a state of an ODE) calls it directly. ``acquiring``: the target has
    never been seen and the acquisition climb is still allowed (LandingLaw keeps that state).
    """
    g = gains
    damping = ZERO
    repulsion = ZERO
    for ob in m.obstacles:
        if not (finite(ob.bearing_ned) and math.isfinite(ob.ddot_over_d_1_s)):
            continue
        if g.use_damping:
            damping = add(damping, scale(g.k_d_m_s * ob.ddot_over_d_1_s, ob.bearing_ned))
        if g.use_repulsion:
            gamma = min(0.0, gamma_bar.get(ob.obstacle_id, 0.0))
            repulsion = add(repulsion, scale(g.k_r_m_s2 * gamma, ob.bearing_ned))

    w = m.w_ned_1_s if m.w_ned_1_s is not None and finite(m.w_ned_1_s) else None
    b = m.target_bearing_ned
    if b is not None and not finite(b):
        b = None
    k = g.k_m_s
    if w is None:
        landing, mode = ZERO, LawMode.BLIND
    elif b is not None:
        landing = (
            -k * w[0] + k * g.lambda_xy_1_s * b[0],
            -k * w[1] + k * g.lambda_xy_1_s * b[1],
            -k * w[2] + k * g.lambda_z_1_s * b[2],
        )
        mode = LawMode.TRACK
    elif acquiring:
        landing = (-k * w[0], -k * w[1], -k * (w[2] + g.acquire_climb_1_s))
        mode = LawMode.ACQUIRE
    elif g.lost_target is LostTarget.DESCEND:
        landing = (-k * w[0], -k * w[1], -k * w[2] + k * g.lambda_z_1_s * g.lost_descent_fraction)
        mode = LawMode.DESCEND
    else:
        landing, mode = scale(-k, w), LawMode.HOLD
    total = add(add(landing, damping), repulsion)
    return LawOutput(total, landing, damping, repulsion, mode)
