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
and see it less obliquely, and at most by the factor ``acquire_climb_max_ratio`` of its starting height,
measured by the flow itself (ln(h/h0) = −∫ w_z dt): the time bound alone let a vehicle whose thrust cancels
its drag (the hover-thrust estimate learns it as thrust in a climb) rise e^(c·30 s) = 20-fold, 16 m to 67 m
in 25 s, where a 4 m pad is no longer decoded anyway; then it holds. ``hold`` holds from the start.

Search (``search: expanding_square``; the product's, off in the paper's preset): when the target has not been
seen by the end of the climb, or is lost (the estimator's dead reckoning ran out and the bearing is None), the
law flies an expanding square on the flow alone instead of holding: legs north, east, south, west, … (the
first towards the last bearing seen, if any), of 1, 1, 2, 2, 3, 3, … times ``search_leg_h`` heights, each
flown at w_xy → u d (u = ``search_speed_1_s``, d the leg's direction; ground speed u·h) at constant height
(w_z → 0): a = −k (w − u d) with the obstacle terms as in every mode. A leg's length is measured by the flow
itself, ∫ w·d dt (metres over height: the pattern scales with the height, no height needed), and a leg that
cannot progress ends after twice its nominal time. The search is bounded: ``search_s`` seconds over the whole
flight, then the ``lost_target`` behaviour (hold, or descend) — the give-up, which the client turns into its
``gave_up`` outcome and failsafe (offboard/landing.py). A sight of the target ends the search (tracking).

Wind (``k_i_m_s2`` > 0; 0 in the paper's preset): a bounded integral of the law's horizontal error,
a_I = −k_I ∫ sat(e_xy) dt, e = −(landing term)/k = w − r with the mode's reference r (Λb tracking, u d
searching, 0 holding or climbing), added to the command in every mode. A steady horizontal force d (wind on
the drag, a tilted thrust axis) leaves the proportional law with a steady error — a vehicle holding on the
flow drifts downwind at v = d/(k/h + c) (c the drag per mass: 1.8 m/s at 10 m in 3 m/s), a tracking one lags
the target by the bearing offset d/(k λ_xy) — and the integral removes it: e → 0 and a_I → −d. Since ∫ w dt is
the ground covered in heights, a hold's integral is a spring of stiffness k_I/h: the vehicle gives about
|d|/k_I heights before it holds, so k_I must be large for a hold high up (the default vehicle in 3 m/s,
d = 0.9 m/s²: 1.8 heights at 0.5 m/s², 72 m at 40 m up; 0.3 heights at the product's 3 m/s²). Where it
learns, and what:
- holding, climbing, descending in place (``INTEGRAL_LEARNS_IN``): the whole error, at ``k_i_m_s2``;
- searching: the error across the leg only, at ``k_i_m_s2`` — along it the error is mostly the drag of the
  leg's own speed (the leg's flow-measured length and its timeout allow for that), and learning it would
  fly the legs at their nominal ground speed u·h, a pattern several times larger; across it, it is the wind.
  It holds for ``SEARCH_TURN_SETTLE_S`` after each turn, while the vehicle still runs along the last leg;
- tracking: the whole error at ``k_i_track_m_s2`` (0: held, a feed-forward of what was learned before). A
  small gain: tracking, a_I = −k_I ∫ (v + λ ξ)/h dt adds a third state to the loop, which stays stable at
  every height for k_I < c k λ_xy/(λ_xy − c) (0.68 m/s² with the default drag, 0.3 /s) and, without drag,
  below h ≈ k²/k_I + k/λ_xy (8.8 m at 0.5; the descent halves h about every second). Its cost is the drag of
  the approach itself, learned and then outlasting the motion: measured (tools/robustness.py, ideal
  measurements, the product's 0.25) the worst nominal error 0.6 → 0.7 cm and with SIH's drag 1 N/(m/s)
  0.3 → 1.5 cm, against 5.2 → 4.1 cm in 3 m/s wind with gusts, 11.3 → 8.3 cm in 6 m/s, 41.5 → 19.2 cm with
  drag 1 in 3 m/s (at 0.5: 3.4, 6.8, 13.7 cm, but a far approach in camera mode, regression-0036 found from
  21 m up, learned enough of its own motion to overshoot into a sphere beside the pad);
- never along an obstacle in view: the error's part along the horizontal bearing of an obstacle (where the
  obstacle terms push) is removed, all of it with two obstacles in different directions;
- not blind (no valid flow), for ``integral_settle_s`` after every mode change (the switch's own transient is
  no disturbance), and when the caller says so (``step(freeze_integral=True)``: the pipeline freezes it while
  ground contact is suspected and when the last setpoint was limited).
Horizontal only: the vertical is the hover-thrust estimate's (offboard/hover.py) and the touchdown detector's.
Anti-windup: |a_I| ≤ ``integral_max_m_s2`` and the integrand clamped to ``integral_error_max_1_s``. The part
of a_I that points towards an obstacle in view is removed from the command, so it never pushes into one.
``reset`` zeroes it. ``acceleration()`` with its defaults (no integral) is the paper's law, which the theorem
tests fly.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum

from offboard.measurements import Measurements, ObstacleMeasurement
from offboard.vec import ZERO, Vec3, add, dot, finite, scale

MAX_INTEGRATION_STEP_S = 0.25  # a longer gap between measurements integrates only this long (no jump on a gap)
SEARCH_LEG_TIMEOUT_FACTOR = 2.0  # a search leg that has not been flown in this many times its nominal time ends
# After a turn of the search the integral holds this long: the vehicle still moves along the last leg, slowing
# with its drag's time constant (mass / drag: 1 kg / 0.3 N/(m/s) ≈ 3.3 s for the default vehicle), and that
# motion is across the new leg, where the integral learns. Measured (ideal measurements, 3 m/s wind with gusts,
# 30 searches 3-35 m up): the farthest point from the start 34 m with the mode change's 1 s, 31 m with 3 s.
SEARCH_TURN_SETTLE_S = 3.0


class LostTarget(StrEnum):
    """Response when the target bearing is missing."""

    HOLD = "hold"
    DESCEND = "descend"


class UnseenTarget(StrEnum):
    """Response before the target has been seen for the first time."""

    HOLD = "hold"
    CLIMB = "climb"


class Search(StrEnum):
    """What to do once the target is unseen after the climb, or lost: hold at once, or search first."""

    NONE = "none"
    EXPANDING_SQUARE = "expanding_square"


class LawMode(StrEnum):
    """What the law did with this measurement."""

    TRACK = "track"  # target and flow: the full law
    HOLD = "hold"  # no target: brake on the flow
    DESCEND = "descend"  # no target: cautious descent on the flow
    ACQUIRE = "acquire"  # target never seen yet: climbing on the flow to find it
    SEARCH = "search"  # target not found by the climb, or lost: an expanding square on the flow
    BLIND = "blind"  # no valid flow: hover thrust (level, but for the wind integral's held tilt)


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
    acquire_climb_max_ratio: float = 3.0  # the climb ends when h/h0 (from the flow) reaches this
    search: Search = Search.NONE
    search_speed_1_s: float = 0.4  # ground speed over height along a leg (1/s)
    search_leg_h: float = 1.5  # the square's step: legs of 1, 1, 2, 2, ... times this many heights
    search_s: float = 60.0  # search time over the whole flight, then the lost_target behaviour
    k_i_m_s2: float = 0.0  # wind integral: a_I = -k_I ∫ sat(e_xy) dt holding, climbing, searching (0: off)
    k_i_track_m_s2: float = 0.0  # its gain while tracking (0: held while tracking)
    integral_max_m_s2: float = 2.0  # |a_I| bound
    integral_error_max_1_s: float = 0.3  # the integrand's clamp (1/s)
    integral_settle_s: float = 1.0  # the integral holds this long after every mode change

    def validate(self) -> None:
        """Raise ValueError naming the first gain out of range."""
        for name in ("k_m_s", "lambda_xy_1_s", "lambda_z_1_s", "search_speed_1_s", "search_leg_h",
                     "integral_error_max_1_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be a finite number > 0, got {v}")
        if not (math.isfinite(self.acquire_climb_max_ratio) and self.acquire_climb_max_ratio >= 1.0):
            raise ValueError(f"acquire_climb_max_ratio must be a finite number >= 1, "
                             f"got {self.acquire_climb_max_ratio}")
        for name in ("k_d_m_s", "k_r_m_s2", "lost_descent_fraction", "acquire_climb_1_s", "acquire_climb_s",
                     "search_s", "k_i_m_s2", "k_i_track_m_s2", "integral_max_m_s2", "integral_settle_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")


# Where the wind integral learns the whole horizontal error at k_I: where the vehicle should be still over the
# ground, so that a steady error is a disturbance. Searching it learns the error across the leg only (along it
# the error is also the drag of the leg's own speed), tracking at its own gain k_I,track (LandingLaw._learn).
INTEGRAL_LEARNS_IN = frozenset({LawMode.HOLD, LawMode.ACQUIRE, LawMode.DESCEND})


@dataclass(frozen=True, slots=True)
class LawOutput:
    """The commanded acceleration (NED, m/s², gravity not included) and its parts."""

    accel_ned_m_s2: Vec3
    landing_ned_m_s2: Vec3
    damping_ned_m_s2: Vec3
    repulsion_ned_m_s2: Vec3
    mode: LawMode
    integral_ned_m_s2: Vec3 = ZERO  # the wind integral's part, as applied (towards no obstacle in view)


@dataclass
class _Track:
    gamma_bar: float = 0.0
    last_time_s: float = 0.0
    last_rate_1_s: float = 0.0


# Leg directions of the expanding square, turning clockwise seen from above (north, east, south, west in NED).
def _turn_clockwise(d: tuple[float, float]) -> tuple[float, float]:
    return (-d[1], d[0])


@dataclass
class _Search:
    """Where the expanding square is: the leg (0-based), its direction (NED x, y), how far along it the flow
    says the vehicle has flown (heights) and for how long (s)."""

    leg: int
    direction: tuple[float, float]
    flown_h: float = 0.0
    leg_time_s: float = 0.0


def search_leg_length_h(gains: LawGains, leg: int) -> float:
    """Length of leg ``leg`` (0-based) of the expanding square, in heights: 1, 1, 2, 2, 3, 3, … × the step."""
    return (leg // 2 + 1) * gains.search_leg_h


@dataclass
class LandingLaw:
    """The law with its state: the per-obstacle divergence integrals γ̄_i, whether (and since when) the
    target has been seen, for the acquisition climb, the search's progress and the wind integral.

    Deterministic and free of I/O: ``step`` takes a Measurements and returns a LawOutput. Measurements must
    arrive in time order (the same one twice integrates nothing); ``reset`` forgets everything.
    """

    gains: LawGains
    _tracks: dict[int, _Track] = field(default_factory=dict)
    _target_seen: bool = False
    _first_time_s: float | None = None
    _last_time_s: float | None = None
    _last_bearing_xy: tuple[float, float] | None = None  # unit horizontal direction of the last bearing
    _search: _Search | None = None
    _search_used_s: float = 0.0
    _climb_log_h: float = 0.0  # ln(h/h0) climbed so far in the acquisition climb, −∫ w_z dt
    _integral_xy: tuple[float, float] = (0.0, 0.0)  # a_I, NED x and y, m/s²
    _mode: LawMode | None = None  # the last mode, and since when
    _learn_since_s: float = 0.0  # since when the integral may learn (mode change, search turn)

    def __post_init__(self) -> None:
        self.gains.validate()

    def reset(self) -> None:
        """Forget every obstacle (γ̄ restarts at 0 on next sight), the target's first sight, the search and
        the wind integral."""
        self._tracks.clear()
        self._target_seen = False
        self._first_time_s = None
        self._last_time_s = None
        self._last_bearing_xy = None
        self._search = None
        self._search_used_s = 0.0
        self._climb_log_h = 0.0
        self._integral_xy = (0.0, 0.0)
        self._mode = None
        self._learn_since_s = 0.0

    def gamma(self, obstacle_id: int) -> float:
        """γ_i = min(0, γ̄_i) for a tracked obstacle, 0 for an unknown one."""
        t = self._tracks.get(obstacle_id)
        return min(0.0, t.gamma_bar) if t else 0.0

    @property
    def integral_ned_m_s2(self) -> Vec3:
        """The wind integral a_I (NED, m/s², z = 0) before the obstacle projection."""
        return (self._integral_xy[0], self._integral_xy[1], 0.0)

    @property
    def search_time_s(self) -> float:
        """Seconds searched so far (of ``search_s``)."""
        return self._search_used_s

    def step(self, m: Measurements, freeze_integral: bool = False) -> LawOutput:
        """The acceleration command for one measurement instant (advances each obstacle's γ̄_i, the search and
        the wind integral; ``freeze_integral``: hold the integral this instant, e.g. on suspected contact).

        It runs every control tick of every flight (the lockstep simulator's ~1,100 a landing, where it was a
        third of the tick), so the builtin min/max are written out as comparisons that pick the same operand,
        the enum members are module globals, and ``acceleration``'s checks of b and w, which this makes
        already, are not made twice (``_command``): the same operations on the same floats."""
        g = self.gains
        time_s = m.time_s
        obstacles = m.obstacles
        if obstacles:
            self._integrate_obstacles(obstacles, time_s)
        if self._first_time_s is None:
            self._first_time_s = time_s
        # The interval this measurement stands for: 0 for the same measurement twice (a controller faster
        # than the camera), bounded after a gap: min(MAX_INTEGRATION_STEP_S, max(0.0, t − last)), and the last
        # time max(last, t).
        last = self._last_time_s
        if last is None:
            dt = 0.0
            self._last_time_s = time_s
        else:
            dt = time_s - last
            dt = dt if dt > 0.0 else 0.0
            dt = dt if dt < MAX_INTEGRATION_STEP_S else MAX_INTEGRATION_STEP_S
            self._last_time_s = time_s if time_s > last else last
        b = m.target_bearing_ned
        # finite(v), its sum's test inline (vec.finite: the element-wise look only when the sum is not finite)
        if b is not None and (_isfinite(b[0] + b[1] + b[2]) or finite(b)):
            self._target_seen = True
            nxy = _hypot(b[0], b[1])
            if nxy > 1e-3:
                self._last_bearing_xy = (b[0] / nxy, b[1] / nxy)
        else:
            b = None
        w = m.w_ned_1_s
        if w is not None and not (_isfinite(w[0] + w[1] + w[2]) or finite(w)):
            w = None
        acquiring = (not self._target_seen and g.unseen_target is _CLIMB
                     and time_s - self._first_time_s < g.acquire_climb_s
                     and self._climb_log_h < math.log(g.acquire_climb_max_ratio))
        if acquiring and w is not None:
            self._climb_log_h -= w[2] * dt
        search_ref = None
        if b is not None or acquiring:
            self._search = None  # a sight ends a search; the next one starts afresh (its time budget does not)
        elif g.search is _EXPANDING_SQUARE and self._search_used_s < g.search_s:
            search_ref = self._search_reference(w, dt, time_s)
        integral_on = g.k_i_m_s2 > 0.0 or g.k_i_track_m_s2 > 0.0
        integral = (self._integral_xy[0], self._integral_xy[1], 0.0) if integral_on else ZERO
        gamma_bar = {i: t.gamma_bar for i, t in self._tracks.items()} if obstacles else _NO_GAMMA
        out = _command(g, obstacles, gamma_bar, w, b, acquiring, search_ref, integral)
        mode = out.mode
        if mode is not self._mode:
            # A new mode: the integral holds for a while (the law's own transient of the switch is no disturbance).
            self._mode, self._learn_since_s = mode, time_s
        if (integral_on and dt > 0.0 and not freeze_integral
                and time_s - self._learn_since_s >= g.integral_settle_s):
            self._learn(out, m, dt)
        return out

    def _integrate_obstacles(self, obstacles: tuple[ObstacleMeasurement, ...], time_s: float) -> None:
        """Advance each seen obstacle's γ̄_i to ``time_s`` (a first sight starts it at 0)."""
        for ob in obstacles:
            if not (finite(ob.bearing_ned) and math.isfinite(ob.ddot_over_d_1_s)):
                continue
            track = self._tracks.get(ob.obstacle_id)
            if track is None:
                # First sight: d_i(0) is now, γ̄_i starts at 0 (eq. 7).
                self._tracks[ob.obstacle_id] = _Track(0.0, time_s, ob.ddot_over_d_1_s)
            else:
                # Trapezoidal integral of ḋ/d over the measurement interval.
                dt = max(0.0, time_s - track.last_time_s)
                track.gamma_bar += 0.5 * (track.last_rate_1_s + ob.ddot_over_d_1_s) * dt
                track.last_time_s = time_s
                track.last_rate_1_s = ob.ddot_over_d_1_s

    def _search_reference(self, w: Vec3 | None, dt: float, time_s: float) -> tuple[float, float]:
        """Advance the expanding square by ``dt`` and return this instant's w_xy reference, u·d (1/s)."""
        g = self.gains
        if self._search is None:
            self._search = _Search(0, self._last_bearing_xy or (1.0, 0.0))
        s = self._search
        self._search_used_s += dt
        s.leg_time_s += dt
        if w is not None:
            s.flown_h += (w[0] * s.direction[0] + w[1] * s.direction[1]) * dt  # ∫ w·d dt: heights along the leg
        length_h = search_leg_length_h(g, s.leg)
        if s.flown_h >= length_h or s.leg_time_s >= SEARCH_LEG_TIMEOUT_FACTOR * length_h / g.search_speed_1_s:
            self._search = s = _Search(s.leg + 1, _turn_clockwise(s.direction))
            # A turn: the vehicle still moves along the last leg for a while, which the integral must not learn.
            self._learn_since_s = time_s + max(0.0, SEARCH_TURN_SETTLE_S - self.gains.integral_settle_s)
        u = g.search_speed_1_s
        return (u * s.direction[0], u * s.direction[1])

    def _learn(self, out: LawOutput, m: Measurements, dt: float) -> None:
        """Advance the wind integral by ``dt`` on the part of this instant's error that is a disturbance."""
        g = self.gains
        mode = out.mode
        if mode in INTEGRAL_LEARNS_IN or mode is _SEARCH:
            gain = g.k_i_m_s2
        elif mode is _TRACK:
            gain = g.k_i_track_m_s2
        else:
            return  # blind: no error to learn from
        if gain == 0.0:
            return
        # The law's horizontal error e = w − r is −(landing term)/k in every mode that has one.
        ex, ey = -out.landing_ned_m_s2[0] / g.k_m_s, -out.landing_ned_m_s2[1] / g.k_m_s
        if mode is _SEARCH and self._search is not None:
            # Only across the leg: along it the error is mostly the drag of the leg's own speed (which the leg's
            # flow-measured length and its timeout already allow for); across it, it is the wind.
            dx, dy = self._search.direction
            along = ex * dx + ey * dy
            ex, ey = ex - along * dx, ey - along * dy
        if (g.use_damping or g.use_repulsion) and m.obstacles:  # (none in view: nothing to remove)
            ex, ey = _across_obstacles(ex, ey, m)
        n = math.hypot(ex, ey)
        if n > g.integral_error_max_1_s:
            ex, ey = ex * g.integral_error_max_1_s / n, ey * g.integral_error_max_1_s / n
        ix, iy = self._integral_xy[0] - gain * ex * dt, self._integral_xy[1] - gain * ey * dt
        n = math.hypot(ix, iy)
        if n > g.integral_max_m_s2:
            ix, iy = ix * g.integral_max_m_s2 / n, iy * g.integral_max_m_s2 / n
        self._integral_xy = (ix, iy)


def _across_obstacles(ex: float, ey: float, m: Measurements) -> tuple[float, float]:
    """The horizontal error less its part along the horizontal bearing of any obstacle in view: there the
    obstacle terms push (and the vehicle's answer to the push is no disturbance to learn away). Two obstacles
    in different directions leave nothing; one straight below or above (no horizontal bearing) removes nothing."""
    first: tuple[float, float] | None = None
    for ob in m.obstacles:
        if not (finite(ob.bearing_ned) and math.isfinite(ob.ddot_over_d_1_s)):
            continue
        n = math.hypot(ob.bearing_ned[0], ob.bearing_ned[1])
        if n < 1e-6:
            continue
        px, py = ob.bearing_ned[0] / n, ob.bearing_ned[1] / n
        if first is None:
            first = (px, py)
        elif abs(first[0] * py - first[1] * px) > 1e-3:
            return (0.0, 0.0)  # two directions span the plane
    if first is None:
        return (ex, ey)
    along = ex * first[0] + ey * first[1]
    return (ex - along * first[0], ey - along * first[1])


def acceleration(gains: LawGains, m: Measurements, gamma_bar: Mapping[int, float],
                 acquiring: bool = False, search_w_xy_1_s: tuple[float, float] | None = None,
                 integral_ned_m_s2: Vec3 = ZERO) -> LawOutput:
    """The law's command for one measurement, given each obstacle's divergence integral γ̄_i (pure).

    ``gamma_bar`` maps obstacle ids to γ̄_i = ∫ ḋ_i/d_i dt (eq. 7; missing ids count as 0); the repulsion uses
    γ_i = min(0, γ̄_i) (eq. 8). LandingLaw.step is this function plus the bookkeeping of γ̄_i, the climb, the
    search and the wind integral; a simulator that integrates γ̄_i itself (e.g. as a state of an ODE) calls it
    directly. ``acquiring``: the target has never been seen and the acquisition climb is still allowed;
    ``search_w_xy_1_s``: searching, with this horizontal w reference (used without a target and when not
    acquiring); ``integral_ned_m_s2``: the wind integral a_I, added in every mode less its component towards
    each obstacle in view (LandingLaw keeps those states). With the defaults this is the paper's law.
    """
    w = m.w_ned_1_s if m.w_ned_1_s is not None and finite(m.w_ned_1_s) else None
    b = m.target_bearing_ned
    if b is not None and not finite(b):
        b = None
    return _command(gains, m.obstacles, gamma_bar, w, b, acquiring, search_w_xy_1_s, integral_ned_m_s2)


def _command(g: LawGains, obstacles: tuple[ObstacleMeasurement, ...], gamma_bar: Mapping[int, float],
             w: Vec3 | None, b: Vec3 | None, acquiring: bool, search_w_xy_1_s: tuple[float, float] | None,
             integral_ned_m_s2: Vec3) -> LawOutput:
    """``acceleration`` once w and b are known finite (None where missing or not finite)."""
    damping = ZERO
    repulsion = ZERO
    applied = integral_ned_m_s2
    for ob in obstacles:
        if not (finite(ob.bearing_ned) and math.isfinite(ob.ddot_over_d_1_s)):
            continue
        if g.use_damping:
            damping = add(damping, scale(g.k_d_m_s * ob.ddot_over_d_1_s, ob.bearing_ned))
        if g.use_repulsion:
            gamma = min(0.0, gamma_bar.get(ob.obstacle_id, 0.0))
            repulsion = add(repulsion, scale(g.k_r_m_s2 * gamma, ob.bearing_ned))
        if applied != ZERO and (g.use_damping or g.use_repulsion):
            towards = dot(applied, ob.bearing_ned)
            if towards > 0.0:  # never push into an obstacle in view
                applied = add(applied, scale(-towards, ob.bearing_ned))
    k = g.k_m_s
    if w is None:
        landing, mode = ZERO, _BLIND
    elif b is not None:
        k_lxy, k_lz = k * g.lambda_xy_1_s, k * g.lambda_z_1_s  # k·λ·b is (k·λ)·b
        landing = (
            -k * w[0] + k_lxy * b[0],
            -k * w[1] + k_lxy * b[1],
            -k * w[2] + k_lz * b[2],
        )
        mode = _TRACK
    elif acquiring:
        landing = (-k * w[0], -k * w[1], -k * (w[2] + g.acquire_climb_1_s))
        mode = _ACQUIRE
    elif search_w_xy_1_s is not None:
        landing = (-k * (w[0] - search_w_xy_1_s[0]), -k * (w[1] - search_w_xy_1_s[1]), -k * w[2])
        mode = _SEARCH
    elif g.lost_target is _LOST_DESCEND:
        landing = (-k * w[0], -k * w[1], -k * w[2] + k * g.lambda_z_1_s * g.lost_descent_fraction)
        mode = _DESCEND
    else:
        landing, mode = scale(-k, w), _HOLD
    # add(add(landing, damping), repulsion), then add(total, applied) unless it is zero
    total = (landing[0] + damping[0] + repulsion[0], landing[1] + damping[1] + repulsion[1],
             landing[2] + damping[2] + repulsion[2])
    if applied != ZERO:
        total = (total[0] + applied[0], total[1] + applied[1], total[2] + applied[2])
    # LawOutput(total, landing, damping, repulsion, mode, applied) without the frozen dataclass's __init__ (its
    # per-field object.__setattr__): the same object, field for field.
    out = _new(LawOutput)
    s0, s1, s2, s3, s4, s5 = _SET_OUT
    s0(out, total)
    s1(out, landing)
    s2(out, damping)
    s3(out, repulsion)
    s4(out, mode)
    s5(out, applied)
    return out


# Read once: in CPython 3.11 an enum member (``LawMode.TRACK``) is looked up through EnumType's __getattr__
# hook, ~0.17 µs a read, a module global ~0.02 µs.
_TRACK, _HOLD, _DESCEND, _ACQUIRE, _SEARCH, _BLIND = (LawMode.TRACK, LawMode.HOLD, LawMode.DESCEND, LawMode.ACQUIRE,
                                                      LawMode.SEARCH, LawMode.BLIND)
_CLIMB, _EXPANDING_SQUARE, _LOST_DESCEND = UnseenTarget.CLIMB, Search.EXPANDING_SQUARE, LostTarget.DESCEND
_NO_GAMMA: Mapping[int, float] = {}  # γ̄ of a measurement without obstacles (never read)
_isfinite, _hypot = math.isfinite, math.hypot
_new = object.__new__
_SET_OUT = tuple(LawOutput.__dict__[f].__set__ for f in ("accel_ned_m_s2", "landing_ned_m_s2", "damping_ned_m_s2",
                                                         "repulsion_ned_m_s2", "mode", "integral_ned_m_s2"))
