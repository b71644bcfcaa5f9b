"""The control path of one vehicle, shared by the lockstep simulator and the live client (pure).

One ``Pipeline`` turns what the vehicle's sensors give — camera frames, the autopilot's attitude and body
rates, the IMU's specific force — into the attitude/thrust setpoint to stream, with everything in between:

    frame + attitude history ──estimator──▶ Measurements ──law──▶ acceleration ──setpoint──▶ attitude, thrust
                      IMU specific force ──hover-thrust estimate──┘        touchdown detector ──┘
                      (with the vertical drag −β_v·w_z: IMU + flow ──drag estimate, offboard/drag.py)

``estimate(frame, t)`` runs the vision estimator, ``control(m)`` the law, the touchdown detector and the
setpoint conversion; ``on_frame`` is both (the live client, one call per frame). The lockstep simulator
calls them separately, because it estimates at the camera's rate and controls at the control rate on the
latest measurement. Nothing here reads a clock or does I/O: times are the autopilot's boot clock (s) as the
caller gives them, and the same inputs give the same outputs.

Phases (``Phase``): ``fly`` — the law commands; ``cut`` — ground contact was detected and the thrust is
ramped to zero with the attitude level, so that the autopilot's land detector (which in attitude offboard
needs low thrust) declares the landing; ``landed`` — thrust held at zero. The touchdown detector needs no
height: the ground shows as a downward command that the IMU does not see happen, with no vertical flow,
with the pad below (see ``TouchdownDetector``). A cut that turns out to be in the air (the IMU sees the
vehicle fall) goes back to ``fly``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from offboard.config import LawConfig
from offboard.drag import DragConfig, DragEstimator
from offboard.law import MAX_INTEGRATION_STEP_S, LandingLaw, LawMode, LawOutput
from offboard.measurements import Measurements
from offboard.setpoint import AttitudeSetpoint, ThrustLimits, acceleration_to_setpoint, attitude_from_body_z
from offboard.vec import Vec3, finite
from offboard.vision.attitude import AttitudeHistory, matrix
from offboard.vision.estimator import Diagnostics, Estimator
from offboard.vision.target import TargetSource

GRAVITY_M_S2 = 9.80665


class Phase(StrEnum):
    """Where the landing is."""

    FLY = "fly"  # the law commands
    CUT = "cut"  # ground contact detected: thrust ramping to zero, level
    LANDED = "landed"  # thrust at zero, level: waiting for the autopilot to disarm


# Enum members read once for the control tick: in CPython 3.11 ``Phase.FLY`` is looked up through EnumType's
# __getattr__ hook, ~0.17 µs a read (a fiftieth of an ideal lockstep tick), a module global ~0.02 µs.
_FLY = Phase.FLY
_TRACK = LawMode.TRACK

HOVER_REWIND_FILTERS = 2.0
"""When ground contact is declared, the hover estimate is taken back to what it was this many of the stillness
filter's time constants (``TouchdownConfig.still_filter_s``) before the stillness began to hold: the test holds
only once the filtered acceleration has settled after the impact, ≈ 1.6 of them."""


class HoverEstimator(Protocol):
    """An in-flight estimate of the normalized thrust that holds the vehicle (PX4's MPC_THR_HOVER)."""

    @property
    def estimate(self) -> float: ...

    def update(self, time_s: float, thrust_z: float, specific_force_ned_m_s2: Vec3, *, in_air: bool = True,
               w_z_1_s: float | None = None, known_beta: tuple[float, float] | None = None) -> None:
        """One IMU sample: the vertical part of the commanded normalized thrust (positive up) and the
        measured specific force rotated to NED (m/s², −g on z when at rest); ``in_air`` False: do not learn.
        ``w_z_1_s``: the vertical flow (1/s), for a vertical drag −β_v·w_z fitted with the hover thrust (None:
        no drag in the model); ``known_beta``: (β_v in m/s, its variance) when another filter knows it."""
        ...

    def rewind(self, to_time_s: float) -> bool:
        """Forget what was learnt after ``to_time_s`` (the samples since were taken on the ground); False when
        it cannot go back that far."""
        ...


@dataclass(frozen=True)
class TouchdownConfig:
    """The touchdown detector's thresholds (units in the names).

    Contact is declared when, for ``contact_time_s`` without a break, all hold: the law tracks the target;
    the target's bearing is within ``max_bearing_tilt_deg`` of straight down; the vertical flow w_z (= v_z/h)
    is below ``max_w_z_1_s`` (the vehicle no longer comes down, whatever its height); the law commands at
    least ``min_command_down_m_s2`` downward; and the IMU's vertical acceleration is, either way, below
    ``max_accel_ratio`` times that command (the ground holds the vehicle still). A free-flying vehicle follows
    a downward command within the motor lag, so the last two together are the ground's signature. Held for
    ``slow_contact_time_s``, they are taken as contact without the bearing test: the bearing may be
    dead-reckoned (near the ground its direction can be tens of degrees off) or rightly measured beside the
    vehicle (a touchdown 12 cm from the centre sees it 39° off at gear height). While
    the evidence holds at all (``suspected``), the hover-thrust estimator does not learn: on the ground the
    IMU shows no acceleration whatever the thrust, and learning there would drive the estimate down.
    """

    enabled: bool = True
    contact_time_s: float = 0.3
    slow_contact_time_s: float = 1.0  # the same evidence without the bearing test, for this long
    max_bearing_tilt_deg: float = 25.0
    max_w_z_1_s: float = 0.15
    min_command_down_m_s2: float = 0.5
    max_accel_ratio: float = 0.3
    accel_filter_s: float = 0.05  # low-pass time constant of the IMU's vertical acceleration for the fall check
    # ... and for the stillness test, longer: an IMU's noise on the ground (PX4 SIH's) must not break the
    # stillness of a landed vehicle again and again (measured: no contact declared in 140 s on PX4 SITL).
    still_filter_s: float = 0.25
    cut_ramp_s: float = 0.5  # thrust ramps from its last value to zero over this
    fall_accel_m_s2: float = 3.0  # during the cut, a downward acceleration beyond this means "in the air"

    def validate(self) -> None:
        """Raise ValueError naming the first bad threshold."""
        for name in ("contact_time_s", "slow_contact_time_s", "max_w_z_1_s", "min_command_down_m_s2",
                     "max_accel_ratio", "accel_filter_s", "still_filter_s", "cut_ramp_s", "fall_accel_m_s2"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"touchdown.{name} must be a finite number > 0, got {v}")
        if not 0.0 < self.max_bearing_tilt_deg < 90.0:
            raise ValueError(f"touchdown.max_bearing_tilt_deg must be in (0, 90), got {self.max_bearing_tilt_deg}")


@dataclass
class TouchdownDetector:
    """Ground contact without a height (see TouchdownConfig). Pure: fed with the law's output, the
    measurements and the filtered IMU vertical acceleration (NED, m/s², positive down)."""

    config: TouchdownConfig
    _since_s: float | None = None

    def reset(self) -> None:
        """Forget a contact in progress."""
        self._since_s = None

    @property
    def suspected(self) -> bool:
        """The stillness evidence holds now (contact not yet declared, or not declarable)."""
        return self._since_s is not None

    def update(self, m: Measurements, out: LawOutput, accel_down_m_s2: float | None,
               bearing_measured: bool = True) -> bool:
        """True once the stillness has held for ``contact_time_s`` with the pad measured below, or for
        ``slow_contact_time_s`` whatever the bearing (``bearing_measured`` False: it is dead-reckoned)."""
        c = self.config
        w = m.w_ned_1_s
        cmd_down = out.accel_ned_m_s2[2]
        still = (c.enabled and out.mode is _TRACK and w is not None and accel_down_m_s2 is not None
                 and w[2] < c.max_w_z_1_s
                 and cmd_down >= c.min_command_down_m_s2
                 # |a| small: neither following the command down nor climbing against it (a vehicle lighter
                 # than believed climbs while the law asks it down: that is not the ground either).
                 and abs(accel_down_m_s2) < c.max_accel_ratio * cmd_down)
        if not still:
            self._since_s = None
            return False
        if self._since_s is None:
            self._since_s = m.time_s
        held = m.time_s - self._since_s
        if held >= c.slow_contact_time_s:
            return True  # still this long: the ground, wherever the pad is (a touchdown beside it, say)
        b = m.target_bearing_ned
        below = bearing_measured and b is not None and b[2] >= math.cos(math.radians(c.max_bearing_tilt_deg))
        return below and held >= c.contact_time_s


@dataclass(frozen=True)
class PipelineConfig:
    """What a pipeline is built from: the law preset, the hover thrust it starts from, the yaw to hold."""

    law: LawConfig
    hover_thrust: float  # the seed (PX4's MPC_THR_HOVER); the estimator's value replaces it in flight
    yaw_deg: float  # heading held during the landing (degrees from north towards east)
    gravity_m_s2: float = GRAVITY_M_S2
    touchdown: TouchdownConfig = field(default_factory=TouchdownConfig)
    # With a hover-thrust estimator: the drag filter whose β (once valid) and low-passed vertical flow it is
    # given for its vertical-drag term (so that drag is not learnt as hover thrust); None: no drag term.
    drag: DragConfig | None = field(default_factory=DragConfig)
    # With a hover-thrust estimator: the vertical hold while searching and holding (see Pipeline._vertical_hold),
    # a_z += −k ∫ w_z dt = k ln(h/h_ref), bounded; 0: off.
    vertical_hold_m_s2: float = 1.0
    vertical_hold_max_m_s2: float = 2.0


@dataclass(frozen=True, slots=True)
class Tick:
    """One control step: what came in, what the law said, what goes out."""

    time_s: float
    phase: Phase
    measurements: Measurements
    law: LawOutput | None  # None once the thrust is being cut
    setpoint: AttitudeSetpoint
    hover_thrust: float
    diagnostics: Diagnostics | None = None


_new = object.__new__
_SET_TICK = tuple(Tick.__dict__[f].__set__ for f in ("time_s", "phase", "measurements", "law", "setpoint",
                                                      "hover_thrust", "diagnostics"))


def level_setpoint(yaw_deg: float, thrust: float) -> AttitudeSetpoint:
    """Roll and pitch zero at the given heading, with the given normalized thrust (may be 0)."""
    q = attitude_from_body_z((0.0, 0.0, 1.0), math.radians(yaw_deg))
    return AttitudeSetpoint(q, 0.0, 0.0, yaw_deg, thrust, False)


class Pipeline:
    """Estimator → law → touchdown → setpoint for one landing. Feed it in time order."""

    def __init__(self, config: PipelineConfig, estimator: Estimator | None = None,
                 hover: HoverEstimator | None = None, history: AttitudeHistory | None = None) -> None:
        config.touchdown.validate()
        for name in ("vertical_hold_m_s2", "vertical_hold_max_m_s2"):
            v = getattr(config, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")
        self.config = config
        self.estimator = estimator
        self.hover = hover
        self.drag = DragEstimator(config.drag) if hover is not None and config.drag is not None else None
        self.law = LandingLaw(config.law.gains)
        self.history = history if history is not None else AttitudeHistory()
        self.touchdown = TouchdownDetector(config.touchdown)
        self._limits: tuple[float, ThrustLimits] | None = None
        self.limits(config.hover_thrust)  # refuses a hover thrust that does not fit the law's limits
        self.phase = Phase.FLY
        self.last_setpoint: AttitudeSetpoint | None = None
        # The last control tick's law output (None once the thrust is cut), phase and hover thrust, as its Tick
        # has them (``control_setpoint`` builds no Tick).
        self.last_law_output: LawOutput | None = None
        self.last_phase = Phase.FLY
        self._tick_hover = config.hover_thrust
        self._cut_start: tuple[float, float] | None = None  # (time_s, thrust) when the cut began
        self._accel_down: float | None = None  # filtered vertical acceleration, NED, m/s² (fall check)
        self._accel_down_slow: float | None = None  # the same, filtered longer (stillness test)
        self._accel_time_s: float | None = None
        self._hold_log_h = 0.0  # ∫ w_z dt while searching or holding since the last track: −ln(h/h_ref)
        self._hold_time_s: float | None = None

    # -- inputs ---------------------------------------------------------------------------------------------

    def add_attitude(self, time_s: float, q_wxyz: tuple[float, float, float, float],
                     rate_body_rad_s: Vec3 | None = None) -> None:
        """An attitude sample (FRD→NED) with the body rates (rad/s) at ``time_s`` (autopilot clock)."""
        self.history.add(time_s, q_wxyz, rate_body_rad_s)

    def add_imu(self, time_s: float, accel_body_frd_m_s2: Vec3, q_wxyz: tuple[float, float, float, float]
                ) -> None:
        """An accelerometer sample (specific force, body FRD, m/s²) with the attitude at that instant.

        Feeds the hover-thrust estimator with the last commanded thrust and the touchdown detector with the
        vehicle's vertical acceleration. Non-finite samples are ignored.
        """
        if not (math.isfinite(time_s) and finite(accel_body_frd_m_s2) and all(math.isfinite(c) for c in q_wxyz)):
            return
        r = matrix(q_wxyz)
        f = r @ np.asarray(accel_body_frd_m_s2, dtype=float)
        f_ned: Vec3 = (float(f[0]), float(f[1]), float(f[2]))
        a_down = f_ned[2] + self.config.gravity_m_s2
        if self._accel_down is None or self._accel_down_slow is None or self._accel_time_s is None:
            self._accel_down = self._accel_down_slow = a_down
        elif time_s > self._accel_time_s:
            dt = time_s - self._accel_time_s
            td = self.config.touchdown
            self._accel_down += (1.0 - math.exp(-dt / td.accel_filter_s)) * (a_down - self._accel_down)
            self._accel_down_slow += (1.0 - math.exp(-dt / td.still_filter_s)) * (a_down - self._accel_down_slow)
        self._accel_time_s = time_s if self._accel_time_s is None else max(self._accel_time_s, time_s)
        sp = self.last_setpoint
        if self.hover is not None and sp is not None and self.phase is Phase.FLY:
            # Vertical part of the thrust vector: the commanded thrust acts along the body's −z at the attitude
            # the vehicle has (this sample's), whose NED z component is R[2, 2] (positive up once negated).
            # Not fed while the ground's stillness is suspected: on the ground the IMU shows no acceleration
            # whatever the thrust, and learning there drives the estimate (and the thrust) down to its floor —
            # measured live, on a touchdown 12 cm beside the pad centre, where the measured bearing (39° off)
            # kept the contact from being declared. A vehicle lighter than believed, climbing against the
            # law's downward command, is not still (|a| is large) and keeps learning.
            rz = float(r[2, 2])
            in_air = not self.touchdown.suspected
            if self.drag is None:
                self.hover.update(time_s, sp.thrust * rz, f_ned, in_air=in_air)
            else:
                # The vertical drag is not thrust: learnt as hover thrust, a climb or a descent makes a thrust
                # that cancels the vertical drag (and with it the vertical damping: a climb that does not stop)
                # but not the horizontal. The hover-thrust estimator fits the vertical drag −β_v·w_z with θ,
                # and takes β_v from the drag filter (offboard/drag.py) once that one's horizontal fit is valid;
                # before, in a straight climb, it learns β_v from the vertical channel itself (offboard/hover.py).
                self.drag.update(time_s, accel_body_frd_m_s2, r, in_air=in_air)
                self.hover.update(time_s, sp.thrust * rz, f_ned, in_air=in_air, w_z_1_s=self.drag.flow_z_1_s(time_s),
                                  known_beta=self.drag.vertical_beta())

    # -- the two halves ---------------------------------------------------------------------------------------

    @property
    def hover_thrust(self) -> float:
        """The hover thrust the setpoint conversion uses now (estimate if any, else the seed)."""
        if self.hover is not None:
            est = self.hover.estimate
            if math.isfinite(est):
                return est
        return self.config.hover_thrust

    def limits(self, hover_thrust: float) -> ThrustLimits:
        """The setpoint limits at a hover thrust (raises ValueError when it does not fit the law's)."""
        # The last limits built are kept: without a hover estimator they are the same every tick, and
        # building and validating them was a tenth of the tick.
        cached = self._limits
        if cached is not None and cached[0] == hover_thrust:
            return cached[1]
        lim = self.config.law.limits(hover_thrust, self.config.gravity_m_s2)
        self._limits = (hover_thrust, lim)
        return lim

    def estimate(self, frame: NDArray[np.uint8], time_s: float) -> tuple[Measurements, Diagnostics]:
        """The estimator on one frame (needs ``estimator`` and the attitude history around ``time_s``)."""
        if self.estimator is None:
            raise RuntimeError("this pipeline has no vision estimator")
        return self.estimator.process(frame, time_s, self.history)

    def control(self, m: Measurements, diagnostics: Diagnostics | None = None) -> Tick:
        """The setpoint for one measurement instant, with what led to it (raises SetpointError on a non-finite
        command)."""
        sp = self.control_setpoint(m, diagnostics)
        # Tick(m.time_s, self.phase, m, law, sp, hover, diagnostics) without the frozen dataclass's __init__
        # (its per-field object.__setattr__ was a seventh of the tick): the same object, field for field.
        tick = _new(Tick)
        t0, t1, t2, t3, t4, t5, t6 = _SET_TICK
        t0(tick, m.time_s)
        t1(tick, self.last_phase)
        t2(tick, m)
        t3(tick, self.last_law_output)
        t4(tick, sp)
        t5(tick, self._tick_hover)
        t6(tick, diagnostics)
        return tick

    def control_setpoint(self, m: Measurements, diagnostics: Diagnostics | None = None) -> AttitudeSetpoint:
        """``control``'s setpoint alone, with the same changes of state, for a caller that needs nothing else of
        the Tick (the lockstep simulator's short path: building it was a fifteenth of that tick). After it,
        ``last_phase`` and ``last_law_output`` are the Tick's phase and law (raises SetpointError as ``control``)."""
        # Every control tick of every flight: ``hover_thrust``, ``touchdown.suspected``, ``_vertical_hold``'s
        # and ``limits``' first tests are written out here (the same values; without a hover estimator none
        # of them changes from tick to tick).
        hover_est = self.hover
        hover = self.config.hover_thrust if hover_est is None else self.hover_thrust
        if self.drag is not None:
            self.drag.add_flow(m.time_s, m.w_ned_1_s)
        if self.phase is not _FLY:
            return self._cutting(m, hover, diagnostics)
        # The law's wind integral holds while the last setpoint was limited (anti-windup: the command it asked
        # for was not flown) and while ground contact is suspected (on the ground the flow says "still" whatever
        # the command; a guard: the law learns only holding, climbing or descending in place, and contact is
        # suspected only while tracking).
        sp_last = self.last_setpoint
        saturated = sp_last is not None and sp_last.saturated
        touchdown = self.touchdown
        out = self.law.step(m, freeze_integral=touchdown._since_s is not None or saturated)
        if hover_est is not None:
            out = self._vertical_hold(m, out, saturated)
        cached = self._limits
        if cached is not None and cached[0] == hover:
            limits = cached[1]
        else:
            try:
                limits = self.limits(hover)
            except ValueError:
                limits = self.limits(self.config.hover_thrust)  # an estimate outside the limits is not used
                hover = self.config.hover_thrust
        sp = acceleration_to_setpoint(out.accel_ned_m_s2, self.config.yaw_deg, limits)
        measured = diagnostics is None or diagnostics.target_source is TargetSource.DETECTED
        if touchdown.update(m, out, self._accel_down_slow, measured):
            if self.hover is not None and touchdown._since_s is not None:
                # The stillness test held only once its slow filter had settled after the impact (≈ 0.4 s with
                # still_filter_s = 0.25 s), and until it held the hover estimator learnt on the ground (the demo's
                # estimate walked 0.488 → 0.416 there): that is taken back now that the contact is declared, so
                # the estimate reported (and kept, should the vehicle turn out to be in the air) is the flight's.
                # Only here, at the declaration: the flight itself is not changed.
                self.hover.rewind(touchdown._since_s - HOVER_REWIND_FILTERS * self.config.touchdown.still_filter_s)
            self.phase = Phase.CUT
            self._cut_start = (m.time_s, sp.thrust)
            return self._cutting(m, hover, diagnostics)
        self.last_setpoint = sp
        self.last_law_output, self.last_phase, self._tick_hover = out, _FLY, hover
        return sp

    def _vertical_hold(self, m: Measurements, out: LawOutput, saturated: bool) -> LawOutput:
        """The law's command plus a vertical hold on the flow while it searches or holds (with estimation).

        Why: there the law's vertical channel is −k·w_z alone, a damping of k/h per second, weak high up, so a
        small error of the thrust — the hover-thrust estimate's bias from what it learnt in a transient or a
        climb, the accelerometer's bias (the mock's 0.04 m/s² is 0.4 % of θ), the part of the drag not yet
        known — leaves a steady vertical speed δ/(c/m + k/h): measured, 0.2 m/s up for 60 s of search, 42 to
        55 m (regression-0079 of the hover campaign), where the pad was no longer decoded. ∫ w_z dt =
        −ln(h/h_ref) exactly, so −k_h ∫ w_z dt is a spring on the height ratio from where the search or hold
        began, with no height measured: a bias δ leaves h/h_ref = exp(δ/k_h) instead of a drift. Integrated
        only in those modes, held otherwise and zeroed by tracking (the landing's vertical stays the law's);
        frozen while the last setpoint was limited (anti-windup); bounded by ``vertical_hold_max_m_s2``.
        """
        k = self.config.vertical_hold_m_s2
        if self.hover is None or k <= 0.0:
            return out
        last, self._hold_time_s = self._hold_time_s, m.time_s
        if out.mode is LawMode.TRACK:
            self._hold_log_h = 0.0
            return out
        if out.mode not in (LawMode.SEARCH, LawMode.HOLD):
            return out
        w = m.w_ned_1_s
        if last is not None and w is not None and math.isfinite(w[2]) and not saturated:
            self._hold_log_h += w[2] * min(MAX_INTEGRATION_STEP_S, max(0.0, m.time_s - last))
        lim = self.config.vertical_hold_max_m_s2
        a_z = min(lim, max(-lim, -k * self._hold_log_h))
        a = out.accel_ned_m_s2
        return replace(out, accel_ned_m_s2=(a[0], a[1], a[2] + a_z))

    def on_frame(self, frame: NDArray[np.uint8], time_s: float) -> Tick:
        """Estimate, then control: one call per camera frame."""
        m, diag = self.estimate(frame, time_s)
        return self.control(m, diag)

    def _cutting(self, m: Measurements, hover: float, diagnostics: Diagnostics | None) -> AttitudeSetpoint:
        c = self.config.touchdown
        assert self._cut_start is not None
        t0, thrust0 = self._cut_start
        if self._accel_down is not None and self._accel_down > c.fall_accel_m_s2:
            # Falling: the "contact" was not the ground. Back to the law (its state is intact).
            self.phase = Phase.FLY
            self._cut_start = None
            self.touchdown.reset()
            return self.control_setpoint(m, diagnostics)
        frac = min(1.0, max(0.0, (m.time_s - t0) / c.cut_ramp_s))
        thrust = thrust0 * (1.0 - frac)
        if frac >= 1.0:
            self.phase = Phase.LANDED
        sp = level_setpoint(self.config.yaw_deg, thrust)
        self.last_setpoint = sp
        self.last_law_output, self.last_phase, self._tick_hover = None, self.phase, hover
        return sp
