"""PX4's multicopter land detector, in three stages: ground contact → maybe landed → landed.

Behaviour (read from PX4's ``MulticopterLandDetector``; re-implemented, not copied):
- ground contact: commanded thrust low (≤ MPC_THR_MIN + 30 % of the range up to MPC_THR_HOVER), no vertical
  movement (|v_down| ≤ LNDMC_Z_VEL_MAX, widened 2.5× once maybe-landed), no horizontal movement
  (|v_xy| ≤ LNDMC_XY_VEL_MAX), and — when the mode controls climb rate — a commanded descent;
- maybe landed: ground contact held for LNDMC_TRIG_TIME/3, thrust at minimum (≤ MPC_THR_MIN + 10 % of the
  range in climb-rate modes; ≤ MPC_MANTHR_MIN + 0.01 in attitude control, so an attitude-offboard client must
  cut thrust), and roll/pitch rate ≤ LNDMC_ROT_MAX (widened 2.5× once maybe-landed);
- landed: maybe-landed held for another LNDMC_TRIG_TIME/3.
Each stage turns on only after its condition held for the hysteresis time and turns off at once when it
fails. Disarmed counts as landed. Inputs are the true velocity and body rate (a perfect estimator) and the
thrust the autopilot commanded on the previous tick (PX4 uses its actuator throttle the same way).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from sitl_mock.geometry import Vec3

_WIDEN = 2.5  # PX4 widens the movement thresholds once maybe-landed, against prop-wash false exits
_DESCENT_SP_THRESHOLD_FRACTION = 0.9  # a commanded descent is vz_sp > this × LNDMC_Z_VEL_MAX


class LandStage(IntEnum):
    """How far the detector has got; each stage implies the ones before it."""

    IN_AIR = 0
    GROUND_CONTACT = 1
    MAYBE_LANDED = 2
    LANDED = 3


@dataclass(frozen=True)
class LandDetectorParams:
    """Thresholds (PX4 parameter names in comments); speeds m/s, rates rad/s, time s, thrust 0..1."""

    z_vel_max_m_s: float  # LNDMC_Z_VEL_MAX
    xy_vel_max_m_s: float  # LNDMC_XY_VEL_MAX
    rot_max_rad_s: float  # LNDMC_ROT_MAX (deg/s in PX4)
    trigger_time_s: float  # LNDMC_TRIG_TIME
    thr_min: float  # MPC_THR_MIN
    thr_hover: float  # MPC_THR_HOVER
    man_thr_min: float  # MPC_MANTHR_MIN
    # Share of the way from MPC_THR_MIN to hover below which thrust counts as low for ground contact: PX4
    # uses 0.3, or 0.6 while its hover-thrust estimator is valid (always, in flight, on SIH; Fidelity.PX4).
    low_thrust_share: float = 0.3


@dataclass(frozen=True)
class LandDetectorInput:
    """One sample: the vehicle's motion, what was commanded, and how the mode controls the vehicle.

    ``climb_rate_control`` is True in modes run by the position controller (Hold, Land, offboard position
    or velocity); ``velocity_sp_down_m_s`` is that controller's vertical velocity setpoint (NED down,
    positive descending), None outside climb-rate control.
    """

    time_us: int
    armed: bool
    velocity_ned_m_s: Vec3
    rate_body_rad_s: Vec3
    thrust: float
    climb_rate_control: bool
    velocity_sp_down_m_s: float | None


class _Hysteresis:
    """Turns true after the input held true for ``delay_us``; turns false at once."""

    def __init__(self) -> None:
        self.state = False
        self._since_us: int | None = None

    def update(self, value: bool, now_us: int, delay_us: int) -> bool:
        if not value:
            self.state = False
            self._since_us = None
        elif not self.state:
            if self._since_us is None:
                self._since_us = now_us
            if now_us - self._since_us >= delay_us:
                self.state = True
        return self.state

    def force(self, value: bool) -> None:
        self.state = value
        self._since_us = None


class LandDetector:
    """Stateful detector; feed it one ``LandDetectorInput`` per physics tick."""

    def __init__(self, params: LandDetectorParams, landed: bool = True) -> None:
        self.params = params
        self._ground = _Hysteresis()
        self._maybe = _Hysteresis()
        self._landed = _Hysteresis()
        for h in (self._ground, self._maybe, self._landed):
            h.force(landed)

    @property
    def stage(self) -> LandStage:
        """The current stage."""
        if self._landed.state:
            return LandStage.LANDED
        if self._maybe.state:
            return LandStage.MAYBE_LANDED
        if self._ground.state:
            return LandStage.GROUND_CONTACT
        return LandStage.IN_AIR

    @property
    def landed(self) -> bool:
        """True in the LANDED stage."""
        return self._landed.state

    def update(self, sample: LandDetectorInput) -> LandStage:
        """Advance by one sample; return the stage."""
        p = self.params
        delay_us = round(p.trigger_time_s * 1e6 / 3.0)
        now = sample.time_us
        if not sample.armed:
            for h in (self._ground, self._maybe, self._landed):
                h.force(True)
            return LandStage.LANDED
        vx, vy, vz = sample.velocity_ned_m_s
        widen = _WIDEN if self._maybe.state else 1.0
        vertical_movement = abs(vz) > p.z_vel_max_m_s * widen
        horizontal_movement = math.hypot(vx, vy) > p.xy_vel_max_m_s
        low_thrust = sample.thrust <= p.thr_min + (p.thr_hover - p.thr_min) * p.low_thrust_share
        contact = low_thrust and not vertical_movement and not horizontal_movement
        if sample.climb_rate_control and not (self._maybe.state or self._landed.state):
            vsp = sample.velocity_sp_down_m_s
            in_descend = vsp is not None and vsp > _DESCENT_SP_THRESHOLD_FRACTION * p.z_vel_max_m_s
            contact = contact and in_descend
        ground = self._ground.update(contact, now, delay_us)

        # Climb-rate modes: 10 % of the range above MPC_THR_MIN; attitude control: MPC_MANTHR_MIN + 0.01.
        min_thrust = p.man_thr_min + 0.01
        if sample.climb_rate_control:
            min_thrust = p.thr_min + (p.thr_hover - p.thr_min) * 0.1
        r0, r1, _ = sample.rate_body_rad_s
        rotating = math.hypot(r0, r1) > p.rot_max_rad_s * widen
        maybe = self._maybe.update(ground and sample.thrust <= min_thrust and not rotating, now, delay_us)
        self._landed.update(maybe, now, delay_us)
        return self.stage
