"""In-flight hover-thrust estimation from the IMU and the commanded thrust (pure; no clock, no I/O).

Why: the law's acceleration becomes a normalized thrust through the hover thrust (offboard/setpoint.py:
thrust = |f| · θ / g). A wrong θ scales every command by θ_believed/θ_true — a constant vertical error the
flow damping only scales (README, "Law and gains"). PX4 learns θ in flight (mc_hover_thrust_estimator);
this is the same kind of estimator for the client, which has no position estimate: it measures the vertical
acceleration with the accelerometer only.

Model (NED, z down). The accelerometer measures the specific force f (FRD, m/s², gravity not included:
level and at rest it reads (0, 0, −g)); rotated into NED, a = R f + g e3 is the acceleration. The rotors'
vertical specific force is −g · T_z / θ, where T_z = T · (R e3)_z is the upward component of the commanded
normalized thrust T (T_z = T level, T cos(tilt) tilted, negative upside down) and θ the hover thrust, so

    a_z = g − g · T_z / θ          (a_z > 0: accelerating downwards)

A scalar EKF with θ as its only, constant (random-walk) state, as PX4's zero-order hover thrust EKF:
- predict: P += q² · dt (q = ``process_noise_1_sqrt_s``, a random walk of θ);
- measure: innovation ν = a_z,meas − (g − g T_z/θ), H = ∂a_z/∂θ = g T_z / θ², S = H P H + R;
- gate: the sample is fused only when ν² < gate² · S (``gate_sd`` standard deviations);
- recovery: innovations persistently of one sign (their low-passed signed test ratio beyond
  ``recovery_ratio``) mean θ has moved (a payload, a sagging battery) or the filter is wrong, and P is
  bumped so that it can follow again. PX4 bumps only on rejected samples; here on every such sample, so
  that a step too small to be gated out (0.5 → 0.6) is followed in seconds, not in tens of seconds;
- adaptive noise: R follows the residual's variance about its own low-passed mean plus H P H, with time
  constant ``noise_time_constant_s``, kept within [``accel_var_min``, ``accel_var_max``] (m²/s⁴);
- no desensitization with speed (PX4 scales R up above HTE_VZ_THR and HTE_VXY_THR): the client has no
  velocity, and one dead-reckoned from a_z made a trap — a vehicle climbing away because θ is still wrong
  desensitized the very estimator that would stop the climb (hover 0.4 believed 0.5: 6 of 20 lockstep
  starts climbed away);
- vertical drag, a second state (given the vertical flow w_z = v_z/h): without it θ absorbs the drag of every
  climb and descent (a descent at 3.5 m/s with 0.3 N/(m/s) on 1 kg read about 9 % low; PX4 SIH's 1 N/(m/s)
  after a 20 m climb, 0.33 for 0.49), and the thrust then cancels the vertical drag — high up the vehicle's
  only strong vertical damping (the flow's −k·w_z is k/h per second) — so that a climb does not stop where
  the law ends it (issue 10's hover campaign: 36 of 200 hidden-pad starts climbed on and drifted away). The
  model is a_z = g − g·T_z/θ − β_v·w_z, with β_v = (c/m)·h (m/s) propagated like offboard/drag.py's β,
  β_v ← β_v · exp(−w_z dt), its variance by the same factor squared plus a random walk; H = [g T_z/θ², −w_z].
  A constant θ and a drag that grows with the speed and the height separate over a climb, but only if θ is
  not free to follow: θ's random walk (tuned for a wrong seed) would take the slow ramp of the drag. So
  once θ is ``valid``, while the drag is uncertain (σ(β_v)·|w_z| > ``drag_uncertain_m_s2``), θ's random
  walk is ``held_process_noise_1_sqrt_s`` and the recovery bump is off: a climb teaches β_v (θ does not
  change because the vehicle climbs). The drag term is used only once θ is valid (or β_v known): a seed
  20 % off makes the vehicle fall or climb at once, which a wide β_v prior would take for drag. A
  hidden-pad start climbs at once, but slowly at first, and θ is learnt alone in that first second. The
  pipeline gives w_z (the drag filter's low-passed flow) and, once offboard/drag.py's horizontal fit of β is
  valid, its β as ``known_beta`` (more accurate: the horizontal accelerometer sees the drag alone), which
  replaces this filter's;
- bounds: θ stays within [``min_estimate``, ``max_estimate``];
- valid: P below ``valid_variance`` (and, to become valid, the last test ratio passing) for
  ``valid_hold_s`` of consecutive fused samples; invalid at once when not in the air.

What it does not learn from, and how it knows (each sample is then skipped: predicted, not fused):
- ``in_air=False``: on the ground the contact force holds the vehicle (a_z = 0 whatever T). No IMU test
  can tell resting on the gear from hovering, hence the flag, for a caller that has a land detector
  (MAVSDK's ``landed_state``). The pipeline stops feeding once its touchdown detector cuts the thrust, but
  feeds while contact is only suspected: a vehicle lighter than believed, climbing against the law's
  downward command, looks like a contact until the estimate is right (offboard/pipeline.py).
- T_z outside [``min_thrust_z``, ``max_thrust_z``]: thrust cut or near idle (motors at their minimum, where
  the thrust curve is least linear, or a vehicle tipping over), or saturated at the top (PX4 no longer
  delivers what was asked). A tilt-limited setpoint is fine: the thrust asked for is still delivered.
- |a_z| above ``max_accel_z_m_s2`` or |f| above ``max_specific_force_m_s2``: an impact (touchdown, a
  collision) or a bad sample, not flight.
- any non-finite input, a time that does not advance, or a gap longer than ``max_dt_s`` (only the clock
  is taken then): NaN and inf never reach the state. Each skip is counted by reason in ``skipped``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from offboard.vec import Vec3

Quat = tuple[float, float, float, float]

HISTORY_S = 1.0
"""How far back ``rewind`` can go (s of fused samples)."""
HISTORY_STEP_S = 0.02
"""One kept state per this much time (s): 50 states, a few µs a sample."""


@dataclass(frozen=True)
class HoverConfig:
    """Tuning of the hover-thrust EKF. Thrusts normalized 0..1 like PX4's; SI otherwise.

    Defaults follow PX4's (HTE_HT_ERR_INIT 0.1, HTE_ACC_GATE 3, accel noise 5 m²/s⁴ at start, 1..400,
    noise learning 2 s, bounds 0.1..0.9, valid below a variance of 1e-3) except where the client's use
    differs: the process noise is a true random walk per √s (PX4 scales its HTE_HT_NOISE by dt²), larger, so
    that the estimate follows in a fraction of a second (the lockstep robustness rows were measured with
    0.0005 to 0.05; 0.02 landed best), and validity needs 0.5 s, not 2 s, because a landing from 2 m lasts a
    few seconds and the law needs θ from its start. Tuned with a 250 Hz IMU; at 100 Hz it is a little slower.
    """

    gravity_m_s2: float = 9.80665
    initial_std: float = 0.1  # 1σ of the seed (normalized thrust)
    process_noise_1_sqrt_s: float = 0.02  # random-walk σ of θ per √s
    gate_sd: float = 3.0  # innovation gate, standard deviations
    accel_var_init_m2_s4: float = 5.0  # R at the start and after reset
    accel_var_min_m2_s4: float = 1.0
    accel_var_max_m2_s4: float = 400.0
    noise_time_constant_s: float = 2.0  # adaptation of R
    residual_time_constant_s: float = 1.0  # low pass of the residual (its bias) and of the signed test ratio
    recovery_ratio: float = 0.2  # |low-passed signed test ratio| above which P is bumped
    recovery_bump: float = 1000.0  # P += recovery_bump · q² · dt per sample while innovations stay one-sided
    min_estimate: float = 0.1
    max_estimate: float = 0.9
    valid_variance: float = 1e-3  # P below this (σ = 0.03, PX4's) counts towards valid
    valid_hold_s: float = 0.5
    min_thrust_z: float = 0.1  # learn only while the vertical thrust is within these
    max_thrust_z: float = 0.9
    max_accel_z_m_s2: float = 6.0  # |a_z| above this is an impact or a bad sample
    max_specific_force_m_s2: float = 40.0
    max_dt_s: float = 0.5  # a longer gap between samples restarts the clock only
    # The vertical drag β_v (m/s: the drag's specific force is −β_v·w_z), a second state fitted jointly with θ
    # when the caller gives the vertical flow (see the module docstring). Its prior is no drag, ±initial std.
    beta_initial_std_m_s: float = 10.0  # like offboard/drag.py's β: up to ~20 m/s at 20 m with SIH's 1/s
    beta_noise_rel_1_sqrt_s: float = 0.01  # relative random walk of β_v per √s (its height part is predicted)
    beta_noise_abs_m_s_sqrt_s: float = 0.01  # and an absolute floor
    max_beta_m_s: float = 200.0
    # Once θ is valid, while the vertical drag is uncertain — its spread σ(β_v)·|w_z| above
    # ``drag_uncertain_m_s2`` — θ's random walk is ``held_process_noise_1_sqrt_s`` and the recovery bump is off:
    # a climb's drag then teaches β_v instead of θ (θ does not change because the vehicle climbs).
    drag_uncertain_m_s2: float = 0.1
    held_process_noise_1_sqrt_s: float = 0.001

    def validate(self) -> None:
        """Raise ValueError naming the first value out of range."""
        positive = ("gravity_m_s2", "initial_std", "gate_sd", "accel_var_init_m2_s4", "accel_var_min_m2_s4",
                    "noise_time_constant_s", "residual_time_constant_s", "recovery_ratio", "valid_variance",
                    "max_accel_z_m_s2", "max_specific_force_m_s2", "max_dt_s", "beta_initial_std_m_s",
                    "max_beta_m_s", "drag_uncertain_m_s2")
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be a finite number > 0, got {v}")
        for name in ("process_noise_1_sqrt_s", "recovery_bump", "valid_hold_s", "beta_noise_rel_1_sqrt_s",
                     "beta_noise_abs_m_s_sqrt_s", "held_process_noise_1_sqrt_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")
        if not self.accel_var_min_m2_s4 <= self.accel_var_init_m2_s4 <= self.accel_var_max_m2_s4:
            raise ValueError("need accel_var_min_m2_s4 <= accel_var_init_m2_s4 <= accel_var_max_m2_s4")
        if not 0.0 < self.min_estimate < self.max_estimate < 1.0:
            raise ValueError(f"need 0 < min_estimate < max_estimate < 1, got {self.min_estimate}, "
                             f"{self.max_estimate}")
        if not 0.0 < self.min_thrust_z < self.max_thrust_z <= 1.0:
            raise ValueError(f"need 0 < min_thrust_z < max_thrust_z <= 1, got {self.min_thrust_z}, "
                             f"{self.max_thrust_z}")


def sample_interval(last_time_s: float | None, time_s: float, max_dt_s: float
                    ) -> tuple[float | None, float | None, str]:
    """The clock step of an IMU-fed filter: (the new last time, dt or None, why None).

    A non-finite time or one that does not advance is skipped as "time" and leaves the clock where it was; the
    first sample and one after a gap longer than ``max_dt_s`` only restart the clock ("gap").
    """
    if not math.isfinite(time_s) or (last_time_s is not None and time_s <= last_time_s):
        return last_time_s, None, "time"
    if last_time_s is None or time_s - last_time_s > max_dt_s:
        return time_s, None, "gap"
    return time_s, time_s - last_time_s, ""


def vertical_thrust(thrust: float, q_wxyz: Quat) -> float:
    """T_z = T · (R e3)_z: the upward share of a normalized thrust along −z_body at attitude q (FRD→NED).

    Level: T; tilted by φ: T cos φ; upside down: negative. NaN in, NaN out.
    """
    w, x, y, z = q_wxyz
    n2 = w * w + x * x + y * y + z * z
    if not n2 > 0.0:
        return math.nan
    return thrust * (1.0 - 2.0 * (x * x + y * y) / n2)


def specific_force_ned(accel_body_frd_m_s2: Vec3, q_wxyz: Quat) -> Vec3:
    """R(q) f: an accelerometer's specific force (body FRD, m/s²) in NED. The quaternion is normalized here."""
    w, x, y, z = q_wxyz
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0.0:
        return (math.nan, math.nan, math.nan)
    w, x, y, z = w / n, x / n, y / n, z / n
    v = accel_body_frd_m_s2
    # v' = v + 2w (u × v) + 2 u × (u × v), u = (x, y, z)
    cx = y * v[2] - z * v[1]
    cy = z * v[0] - x * v[2]
    cz = x * v[1] - y * v[0]
    return (
        v[0] + 2.0 * (w * cx + y * cz - z * cy),
        v[1] + 2.0 * (w * cy + z * cx - x * cz),
        v[2] + 2.0 * (w * cz + x * cy - y * cx),
    )


@dataclass
class HoverThrustEstimator:
    """The EKF and its bookkeeping. Feed ``update`` every IMU sample in time order (100–250 Hz).

    ``estimate`` (normalized thrust) is always finite and within the bounds; use it when ``valid``, the
    seed (MPC_THR_HOVER) otherwise. ``variance`` is θ's variance (normalized thrust²); ``beta_m_s`` and
    ``beta_var`` the vertical drag's (m/s, m²/s²; its prior until samples with a vertical flow come).
    ``innovation`` (m/s²), ``test_ratio`` (ν²/(gate² S), < 1 passes) and ``accel_var_m2_s4`` (R) are the last
    sample's. ``fused``, ``rejected`` (gated out) and ``skipped`` (by reason) count samples since the last reset.
    """

    seed: float
    config: HoverConfig = field(default_factory=HoverConfig)
    estimate: float = field(init=False)
    variance: float = field(init=False)
    beta_m_s: float = field(init=False)
    beta_var: float = field(init=False)
    valid: bool = field(init=False)
    innovation: float = field(init=False)
    test_ratio: float = field(init=False)
    accel_var_m2_s4: float = field(init=False)
    fused: int = field(init=False)
    rejected: int = field(init=False)
    skipped: dict[str, int] = field(init=False)
    _cov_theta_beta: float = field(init=False)
    _last_time_s: float | None = field(init=False)
    _residual_lpf: float = field(init=False)
    _signed_ratio_lpf: float = field(init=False)
    _valid_since_s: float | None = field(init=False)
    _history: deque[tuple[float, tuple[float, ...]]] = field(init=False)

    def __post_init__(self) -> None:
        self.config.validate()
        self.reset(self.seed)

    def reset(self, seed: float) -> None:
        """Start again from ``seed`` (clamped to the bounds) with the initial uncertainty, no vertical drag
        learnt; invalid."""
        if not (math.isfinite(seed) and 0.0 < seed < 1.0):
            raise ValueError(f"hover thrust seed must be a finite number in (0, 1), got {seed}")
        c = self.config
        self.seed = seed
        self.estimate = min(c.max_estimate, max(c.min_estimate, seed))
        self.variance = c.initial_std**2
        self.beta_m_s = 0.0
        self.beta_var = c.beta_initial_std_m_s**2
        self._cov_theta_beta = 0.0
        self.valid = False
        self.innovation = 0.0
        self.test_ratio = 0.0
        self.accel_var_m2_s4 = c.accel_var_init_m2_s4
        self.fused = 0
        self.rejected = 0
        self.skipped = {}
        self._last_time_s = None
        self._residual_lpf = 0.0
        self._signed_ratio_lpf = 0.0
        self._valid_since_s = None
        self._history = deque()

    def _state(self) -> tuple[float, ...]:
        return (self.estimate, self.variance, self.beta_m_s, self.beta_var, self._cov_theta_beta,
                self.accel_var_m2_s4, self._residual_lpf, self._signed_ratio_lpf)

    def _remember(self, time_s: float) -> None:
        """Keep the filter's state after a fused sample, one per HISTORY_STEP_S, for HISTORY_S (see rewind)."""
        h = self._history
        if not h or time_s - h[-1][0] >= HISTORY_STEP_S:
            h.append((time_s, self._state()))
        while h and time_s - h[0][0] > HISTORY_S:
            h.popleft()

    def rewind(self, to_time_s: float) -> bool:
        """Put θ, β_v and their statistics back as they were after the last sample fused at or before
        ``to_time_s`` (kept for HISTORY_S): for a caller that learns that the samples since were taken on the
        ground (a touchdown detector's stillness test, which lags the impact). The clock, the counters and
        ``valid`` stay. False (nothing changed) when no state that old is kept."""
        kept = [state for t, state in self._history if t <= to_time_s]
        if not kept:
            return False
        (self.estimate, self.variance, self.beta_m_s, self.beta_var, self._cov_theta_beta, self.accel_var_m2_s4,
         self._residual_lpf, self._signed_ratio_lpf) = kept[-1]
        self._history = deque(item for item in self._history if item[0] <= to_time_s)
        return True

    def _skip(self, reason: str) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + 1

    def update(self, time_s: float, thrust_z: float, specific_force_ned_m_s2: Vec3, *, in_air: bool = True,
               w_z_1_s: float | None = None, known_beta: tuple[float, float] | None = None) -> None:
        """One IMU sample: ``time_s`` (s, any monotonic clock), ``thrust_z`` (the commanded normalized thrust's
        upward component, see vertical_thrust) and the accelerometer's specific force rotated into NED (m/s²,
        see specific_force_ned). ``in_air``: the land detector's verdict (False: do not learn, invalid).

        ``w_z_1_s``: the vertical flow w_z = v_z/h now (1/s, NED: positive descending), or None: then the
        vertical drag is not in the model (the sample is explained by θ alone) and β_v is held.
        ``known_beta``: (β_v, its variance) from a better source (offboard/drag.py's horizontal fit, once
        valid), which replaces this filter's own before the sample is fused.
        """
        c = self.config
        self._last_time_s, dt, skip = sample_interval(self._last_time_s, time_s, c.max_dt_s)
        if dt is None:
            self._skip(skip)
            return
        # Predict: β_v = (c/m)·h follows the height, ḣ/h = −w_z, so β_v · exp(−w_z dt); θ is a random walk.
        w_z = w_z_1_s if w_z_1_s is not None and math.isfinite(w_z_1_s) else None
        if w_z is not None:
            decay = math.exp(max(-1.0, min(1.0, -w_z * dt)))
            self.beta_m_s = min(c.max_beta_m_s, self.beta_m_s * decay)
            self.beta_var *= decay * decay
            self._cov_theta_beta *= decay
        self.beta_var = min(c.beta_initial_std_m_s**2,
                            self.beta_var + (c.beta_noise_rel_1_sqrt_s * self.beta_m_s
                                             + c.beta_noise_abs_m_s_sqrt_s) ** 2 * dt)
        if known_beta is not None and all(math.isfinite(v) for v in known_beta) and known_beta[1] >= 0.0:
            self.beta_m_s = min(c.max_beta_m_s, max(0.0, known_beta[0]))
            self.beta_var = known_beta[1]
            self._cov_theta_beta = 0.0
        held = self.valid and w_z is not None and math.sqrt(self.beta_var) * abs(w_z) > c.drag_uncertain_m_s2
        q = c.held_process_noise_1_sqrt_s if held else c.process_noise_1_sqrt_s
        self.variance = min(1.0, self.variance + q * q * dt)
        if not in_air:
            self._skip("on_ground")
            self.valid = False
            self._valid_since_s = None
            return
        f = specific_force_ned_m_s2
        if not (math.isfinite(thrust_z) and all(math.isfinite(v) for v in f)):
            self._skip("non_finite")
            return
        a_z = f[2] + c.gravity_m_s2
        if abs(a_z) > c.max_accel_z_m_s2 or math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2) > c.max_specific_force_m_s2:
            self._skip("implausible")
            return
        if not c.min_thrust_z <= thrust_z <= c.max_thrust_z:
            self._skip("thrust_range")
            return
        # The drag term is fitted only once θ is valid (or β_v is known): before, a start that falls or climbs
        # because the seed is wrong would have its thrust error taken for drag (β_v's prior is wide and the
        # flow large low down): measured, a vehicle 20 % heavier than believed, starting 4.9 m up, touched
        # down 0.7 m off within 3 s. θ alone learns the seed's error in under a second, as before.
        joint = w_z is not None and (self.valid or known_beta is not None)
        self._fuse(time_s, dt, thrust_z, a_z, w_z if joint and w_z is not None else 0.0, held)

    def _predicted(self, thrust_z: float, w_z: float) -> float:
        g = self.config.gravity_m_s2
        return g - g * thrust_z / self.estimate - self.beta_m_s * w_z

    def _fuse(self, time_s: float, dt: float, thrust_z: float, a_z: float, w_z: float, held: bool) -> None:
        c = self.config
        g, theta = c.gravity_m_s2, self.estimate
        p_tt, p_tb, p_bb = self.variance, self._cov_theta_beta, self.beta_var
        # H = [∂a_z/∂θ, ∂a_z/∂β_v] = [g T_z/θ², −w_z]; with w_z = 0 the scalar EKF of θ.
        h_t, h_b = g * thrust_z / (theta * theta), -w_z
        r = self.accel_var_m2_s4
        php = h_t * h_t * p_tt + 2.0 * h_t * h_b * p_tb + h_b * h_b * p_bb
        s = max(php + r, r)
        nu = a_z - self._predicted(thrust_z, w_z)
        ratio = nu * nu / (c.gate_sd * c.gate_sd * s)
        residual = nu
        if ratio < 1.0:
            ph_t = p_tt * h_t + p_tb * h_b  # P Hᵀ
            ph_b = p_tb * h_t + p_bb * h_b
            k_t, k_b = ph_t / s, ph_b / s
            self.estimate = min(c.max_estimate, max(c.min_estimate, theta + k_t * nu))
            self.beta_m_s = min(c.max_beta_m_s, max(0.0, self.beta_m_s + k_b * nu))  # drag never pushes
            # P − K S Kᵀ, kept symmetric and positive.
            self.variance = min(1.0, max(1e-10, p_tt - k_t * ph_t))
            self.beta_var = max(1e-8, p_bb - k_b * ph_b)
            lim = 0.999 * math.sqrt(self.variance * self.beta_var)
            self._cov_theta_beta = max(-lim, min(lim, p_tb - k_t * ph_b))
            residual = a_z - self._predicted(thrust_z, w_z)  # after the update θ has moved
            self.fused += 1
        else:
            self.rejected += 1
        if abs(self._signed_ratio_lpf) > c.recovery_ratio and not held:
            # Innovations persistently of one sign: θ has changed (or the filter is off); let it follow again.
            self.variance = min(1.0, self.variance + c.recovery_bump * c.process_noise_1_sqrt_s**2 * dt)
        a_lpf = dt / (c.residual_time_constant_s + dt)
        self._residual_lpf += a_lpf * (residual - self._residual_lpf)
        signed = math.copysign(min(1.0, ratio), nu)
        self._signed_ratio_lpf += a_lpf * (signed - self._signed_ratio_lpf)
        # Adaptive R (the residual about its own mean, plus what P explains).
        a_noise = dt / (c.noise_time_constant_s + dt)
        dev = residual - self._residual_lpf
        h_t = g * thrust_z / (self.estimate * self.estimate)
        php = h_t * h_t * self.variance + 2.0 * h_t * h_b * self._cov_theta_beta + h_b * h_b * self.beta_var
        r_new = (1.0 - a_noise) * self.accel_var_m2_s4 + a_noise * (dev * dev + max(0.0, php))
        self.accel_var_m2_s4 = min(c.accel_var_max_m2_s4, max(c.accel_var_min_m2_s4, r_new))
        self.innovation = nu
        self.test_ratio = ratio
        self._remember(time_s)
        # Validity: a small P held for valid_hold_s; to become valid the sample must also pass the gate.
        small = self.variance < c.valid_variance and (self.valid or ratio < 1.0)
        if not small:
            self._valid_since_s = None
            self.valid = False
            return
        if self._valid_since_s is None:
            self._valid_since_s = time_s
        self.valid = time_s - self._valid_since_s >= c.valid_hold_s
