"""What the sensors tell the law, in the paper's terms (section 2), whatever produced them.

All vectors are in NED. Nothing here is a position or a height: the law sees directions and rates only.
A field that the sensor could not support in a frame is None (never a made-up value).
"""

from __future__ import annotations

from dataclasses import dataclass

from offboard.vec import Vec3


@dataclass(frozen=True, slots=True)
class ObstacleMeasurement:
    """One obstacle seen by the camera.

    ``obstacle_id`` stays the same while it is tracked; ``bearing_ned`` is p_i, the unit vector from the
    camera towards the nearest surface point; ``ddot_over_d_1_s`` is ḋ_i/d_i (1/s, negative when closing),
    as measured by the flow divergence, div Φ(p_i) = −2 ḋ_i/d_i.
    """

    obstacle_id: int
    bearing_ned: Vec3
    ddot_over_d_1_s: float


@dataclass(frozen=True, slots=True)
class Measurements:
    """One measurement instant.

    ``time_s``: the autopilot clock at the frame. ``target_bearing_ned``: b = −ξ/|ξ|, the unit vector from
    the camera to the landing point (None when the target is not seen). ``w_ned_1_s``: w = v/h, velocity over
    height (1/s), from the ground's optical flow (None when the fit is not valid). ``obstacles``: the
    obstacles seen in this frame.
    """

    time_s: float
    target_bearing_ned: Vec3 | None
    w_ned_1_s: Vec3 | None
    obstacles: tuple[ObstacleMeasurement, ...] = ()
