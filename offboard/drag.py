"""In-flight linear-drag estimation from the accelerometer and the optical flow (pure; no clock, no I/O).

Why: the hover-thrust estimator (offboard/hover.py) explains the vertical specific force by the thrust
alone, so in a climb or a descent the vertical drag is absorbed into its hover thrust: after a 20 m
acquisition climb and the fast descent that follows, on PX4 SIH's 1 N/(m/s) airframe, the estimate read 0.33
for a true 0.49. The thrust then cancels the vertical drag but not the horizontal one, the vehicle descends
about three times faster than it closes on the pad, and it touches down 5–11 cm off (the live sweep's two
misses). With the drag known, the vertical drag is taken out of the sample before the hover-thrust estimator
sees it, and the two axes are treated alike again.

Model (the rotor-drag accelerometer model of Mahony, Kumar and Corke, 2012, with SIH's linear drag). The
rotors push along the body's −z only, so the body-horizontal (FRD x, y) specific force is aerodynamic:

    f_body_xy = (Rᵀ (−(c/m) (v − v_wind)))_xy = (−β Rᵀ w + Rᵀ d)_xy,     β = (c/m) h,  d = (c/m) v_wind

with w = v/h from the flow (NED, 1/s), R the attitude (FRD→NED), h the height, c/m the drag per mass (1/s)
and d the steady wind's drag (NED m/s², horizontal). Neither h nor c/m is known, but their product β (m/s)
is observable from the flow and the accelerometer, and it evolves with the flow alone: ḣ = −v_z = −w_z h,
so β(t + dt) = β(t) · exp(−w_z dt). A linear Kalman filter holds x = (β, d_n, d_e):
- predict: β ← β · exp(−w_z dt), its variance scaled by the same factor squared, plus the random walks
  ``beta_noise_rel_1_sqrt_s`` (relative, per √s) and ``drag_wind_noise_m_s2_sqrt_s`` (d, per √s: gusts);
- measure: the two body-horizontal accelerometer components (and the flow, both low-passed alike),
  H = [−(Rᵀw)_x, R_nx, R_ex; −(Rᵀw)_y, R_ny, R_ey], noise ``accel_noise_m_s2``, each
  sample gated at ``gate_sd`` standard deviations (an impact, a bad sample);
- the vertical drag of a sample is −β_v w_z (NED z) with β_v = ``vertical_ratio``·β: once the estimate is
  ``valid`` (β's standard deviation below ``valid_rel_std`` of β plus ``valid_abs_std_m_s``, for
  ``valid_hold_s``; valid until it exceeds twice that), ``vertical_beta`` gives (β_v, its variance) and
  ``flow_z_1_s`` the low-passed w_z to the hover-thrust estimator, which models −β_v·w_z itself.

Isotropic drag (``vertical_ratio`` 1) is SIH's and the mock's airframe; a real multirotor's rotor drag acts
mostly in the rotor plane and its vertical drag is smaller: set ``vertical_ratio`` from a flight log, or 0
to leave the hover-thrust estimator as it was. β is observable only while the vehicle moves horizontally
(w_xy ≠ 0): in a straight climb it is not learned; there the hover-thrust estimator fits the vertical drag
itself from the vertical accelerometer (offboard/hover.py's β_v, with θ held), and once the approach begins
β becomes valid here within a second or two and replaces that one (``vertical_beta``).

What it does not learn from: no flow (w None or older than ``max_w_age_s``; β is then held, its variance
growing), contact (``in_air`` False), a non-finite sample, a time that does not advance or a gap longer than
``max_dt_s``. Non-finite input never reaches the state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from offboard.hover import sample_interval
from offboard.vec import Vec3


@dataclass(frozen=True)
class DragConfig:
    """Tuning of the drag filter (SI units; β in m/s, d in m/s², accelerometer noise in m/s²)."""

    initial_beta_std_m_s: float = 10.0  # β = (c/m) h: up to ~20 m/s at 20 m with SIH's 1/s
    initial_wind_std_m_s2: float = 1.0
    beta_noise_rel_1_sqrt_s: float = 0.01  # relative random walk of β per √s (c/m is constant; h is predicted)
    beta_noise_abs_m_s_sqrt_s: float = 0.01  # and an absolute floor, so that β = 0 can still move
    drag_wind_noise_m_s2_sqrt_s: float = 0.2  # random walk of the wind's drag (gusts)
    accel_noise_m_s2: float = 0.5  # 1σ of a body-horizontal accelerometer sample, unmodelled effects included
    gate_sd: float = 4.0
    valid_rel_std: float = 0.25
    valid_abs_std_m_s: float = 0.1
    valid_hold_s: float = 0.5
    vertical_ratio: float = 1.0  # vertical drag per unit of horizontal (1: isotropic, SIH's; 0: not corrected)
    max_w_age_s: float = 0.2  # a flow sample older than this is not used
    # Both sides of the regression — the flow and the body-horizontal specific force — are low-passed with
    # this time constant before the update: noise on a regressor biases a least-squares fit towards zero
    # (regression dilution), and averaging ~10 flow samples makes that bias negligible.
    filter_time_constant_s: float = 0.25
    max_dt_s: float = 0.5
    max_beta_m_s: float = 200.0  # a bound far above any real vehicle (c/m ≤ 2/s at 100 m)

    def validate(self) -> None:
        """Raise ValueError naming the first value out of range."""
        positive = ("initial_beta_std_m_s", "initial_wind_std_m_s2", "accel_noise_m_s2", "gate_sd",
                    "valid_rel_std", "valid_abs_std_m_s", "max_w_age_s", "max_dt_s", "max_beta_m_s",
                    "filter_time_constant_s")
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be a finite number > 0, got {v}")
        for name in ("beta_noise_rel_1_sqrt_s", "beta_noise_abs_m_s_sqrt_s", "drag_wind_noise_m_s2_sqrt_s",
                     "valid_hold_s", "vertical_ratio"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")


@dataclass
class DragEstimator:
    """The filter and its bookkeeping. Feed ``add_flow`` with each flow measurement and ``update`` with each
    accelerometer sample, in time order. ``beta_m_s`` (β = (c/m) h, m/s), ``wind_drag_ned_m_s2`` (d) and
    their variances; ``valid`` as above; ``fused``, ``rejected`` and ``skipped`` (by reason) count samples."""

    config: DragConfig = field(default_factory=DragConfig)
    x: NDArray[np.float64] = field(init=False)
    p: NDArray[np.float64] = field(init=False)
    valid: bool = field(init=False)
    fused: int = field(init=False)
    rejected: int = field(init=False)
    skipped: dict[str, int] = field(init=False)
    _w: Vec3 | None = field(init=False)
    _w_time_s: float = field(init=False)
    _last_time_s: float | None = field(init=False)
    _w_lpf: NDArray[np.float64] | None = field(init=False)  # the flow, low-passed (NED, 1/s)
    _f_lpf: NDArray[np.float64] | None = field(init=False)  # the body-horizontal specific force, low-passed
    _valid_since_s: float | None = field(init=False)

    def __post_init__(self) -> None:
        self.config.validate()
        self.reset()

    def reset(self) -> None:
        """Back to the prior: β = 0, no wind, invalid."""
        c = self.config
        self.x = np.zeros(3)
        self.p = np.diag([c.initial_beta_std_m_s**2, c.initial_wind_std_m_s2**2, c.initial_wind_std_m_s2**2])
        self.valid = False
        self.fused = 0
        self.rejected = 0
        self.skipped = {}
        self._w = None
        self._w_time_s = -math.inf
        self._last_time_s = None
        self._w_lpf = None
        self._f_lpf = None
        self._valid_since_s = None

    @property
    def beta_m_s(self) -> float:
        return float(self.x[0])

    @property
    def beta_var(self) -> float:
        return float(self.p[0, 0])

    @property
    def wind_drag_ned_m_s2(self) -> Vec3:
        return (float(self.x[1]), float(self.x[2]), 0.0)

    def _skip(self, reason: str) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + 1

    def add_flow(self, time_s: float, w_ned_1_s: Vec3 | None) -> None:
        """The latest flow measurement w = v/h (NED, 1/s) at ``time_s``; None: the fit was not valid."""
        if w_ned_1_s is None or not math.isfinite(time_s) or not all(math.isfinite(v) for v in w_ned_1_s):
            return
        if time_s >= self._w_time_s:
            self._w, self._w_time_s = w_ned_1_s, time_s

    def _flow(self, time_s: float) -> Vec3 | None:
        if self._w is None or abs(time_s - self._w_time_s) > self.config.max_w_age_s:
            return None
        return self._w

    def flow_z_1_s(self, time_s: float) -> float | None:
        """The low-passed vertical flow w_z (NED, 1/s, positive descending) the vertical drag is computed from,
        None without a recent flow measurement."""
        if self._w_lpf is None or self._flow(time_s) is None:
            return None
        return float(self._w_lpf[2])

    def vertical_beta(self) -> tuple[float, float] | None:
        """(β_v, its variance) = (``vertical_ratio``·β, ratio²·var β) when valid, else None: the vertical drag
        per unit of w_z (m/s; the drag's specific force is −β_v·w_z) for the hover-thrust estimator."""
        if not self.valid:
            return None
        r = self.config.vertical_ratio
        return r * float(self.x[0]), r * r * float(self.p[0, 0])

    def update(self, time_s: float, accel_body_frd_m_s2: Vec3, r_frd_to_ned: NDArray[np.float64], *,
               in_air: bool = True) -> None:
        """One accelerometer sample (specific force, body FRD, m/s²) with the attitude's rotation matrix."""
        c = self.config
        self._last_time_s, dt, skip = sample_interval(self._last_time_s, time_s, c.max_dt_s)
        if dt is None:
            self._skip(skip)
            if skip == "gap":
                self._w_lpf = self._f_lpf = None
            return
        w = self._flow(time_s)
        # Predict: β follows the height (exp(−w_z dt)); without flow it is held and its variance grows.
        if w is not None:
            decay = math.exp(-w[2] * dt)
            self.x[0] *= decay
            self.p[0, :] *= decay
            self.p[:, 0] *= decay
        q_beta = (c.beta_noise_rel_1_sqrt_s * abs(self.x[0]) + c.beta_noise_abs_m_s_sqrt_s) ** 2 * dt
        q_wind = c.drag_wind_noise_m_s2_sqrt_s**2 * dt
        self.p[0, 0] += q_beta
        self.p[1, 1] += q_wind
        self.p[2, 2] += q_wind
        if not in_air:
            self._skip("on_ground")
            self._invalidate()
            self._w_lpf = self._f_lpf = None
            return
        if w is None:
            self._skip("no_flow")  # held, not invalidated: flow_z_1_s is None without a recent flow
            return
        f = accel_body_frd_m_s2
        if not (all(math.isfinite(v) for v in f) and bool(np.all(np.isfinite(r_frd_to_ned)))):
            self._skip("non_finite")
            return
        r = r_frd_to_ned
        w_now = np.asarray(w, dtype=float)
        f_now = np.array([f[0], f[1]])
        if self._w_lpf is None or self._f_lpf is None:
            self._w_lpf, self._f_lpf = w_now, f_now
        else:
            a = 1.0 - math.exp(-dt / c.filter_time_constant_s)
            self._w_lpf = self._w_lpf + a * (w_now - self._w_lpf)
            self._f_lpf = self._f_lpf + a * (f_now - self._f_lpf)
        w_body = r.T @ self._w_lpf
        h = np.array([[-w_body[0], r[0, 0], r[1, 0]],
                      [-w_body[1], r[0, 1], r[1, 1]]])
        z = self._f_lpf
        nu = z - h @ self.x
        s = h @ self.p @ h.T + np.eye(2) * c.accel_noise_m_s2**2
        s_inv = np.linalg.inv(s)
        if float(nu @ s_inv @ nu) > c.gate_sd**2 * 2.0:
            self.rejected += 1
            return
        k = self.p @ h.T @ s_inv
        self.x = self.x + k @ nu
        self.x[0] = min(c.max_beta_m_s, max(0.0, float(self.x[0])))  # drag never pushes forward
        self.p = (np.eye(3) - k @ h) @ self.p
        self.p = 0.5 * (self.p + self.p.T)
        self.fused += 1
        std = math.sqrt(max(0.0, float(self.p[0, 0])))
        bound = c.valid_rel_std * abs(float(self.x[0])) + c.valid_abs_std_m_s
        if self.valid:
            # Hysteresis: a valid estimate stays valid until its spread is twice the bound, so that the
            # correction the hover-thrust estimator sees does not switch on and off from sample to sample.
            if std > 2.0 * bound:
                self._invalidate()
        elif std < bound:
            if self._valid_since_s is None:
                self._valid_since_s = time_s
            self.valid = time_s - self._valid_since_s >= c.valid_hold_s
        else:
            self._valid_since_s = None

    def _invalidate(self) -> None:
        self.valid = False
        self._valid_since_s = None
