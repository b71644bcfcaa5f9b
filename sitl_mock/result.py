"""Landing results: the JSON object every tool that flies a scenario writes (architecture note's format).

``LandingMonitor`` is the one judge of how a flight ended, shared by the lockstep simulator and the mock
autopilot: fed each true state (and the step's touchdown event), it tracks the closest approach to the
obstacles and decides landed / collided / diverged, so both paths report alike.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any

from sitl_mock.geometry import Vec3, is_finite
from sitl_mock.vehicle import StepEvent, VehicleState
from sitl_mock.world import Sphere, clearance_m


class EndReason(StrEnum):
    """How a flight ended."""

    LANDED = "landed"
    COLLIDED = "collided"
    TIMED_OUT = "timed_out"
    DIVERGED = "diverged"
    REFUSED = "refused"  # the scenario could not be flown (bad file); see ``detail``
    ABORTED = "aborted"  # the flight was stopped from outside (mock shut down, link lost)


@dataclass(frozen=True)
class LandingResult:
    """One landing. Distances in m, speeds in m/s, time in s since the flight's start.

    ``touchdown_error_m`` is the horizontal distance from the target at touchdown; the speeds are the
    velocity's norm and its downward component at the instant of contact. ``min_clearance_m`` is the
    closest approach of the vehicle's sphere to any obstacle surface (None without obstacles).
    ``reason`` says how it ended and ``detail`` why, in words, when it did not land.
    """

    scenario: str
    landed: bool
    collided: bool
    touchdown_error_m: float | None
    touchdown_speed_m_s: float | None
    touchdown_vertical_speed_m_s: float | None
    time_s: float
    min_clearance_m: float | None
    reason: EndReason
    detail: str = ""
    law: str = ""
    measurements: str = ""
    source: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (non-finite numbers become null)."""
        out = asdict(self)
        out["reason"] = self.reason.value
        for k, v in out.items():
            if isinstance(v, float) and not math.isfinite(v):
                out[k] = None
        return out


def refused(scenario: str, source: str, detail: str) -> LandingResult:
    """The result for a scenario that could not be flown."""
    return LandingResult(scenario, False, False, None, None, None, 0.0, None, EndReason.REFUSED, detail,
                         source=source)


@dataclass
class LandingMonitor:
    """Watches one flight's true states and decides when and how it ended.

    ``divergence_radius_m``: leaving this distance from the target counts as diverged, as does any
    non-finite state. ``pads_ned_m``: every landing pad of a scenario with several (a mission's): a touchdown's
    error is then from the nearest, and the result's ``extra["pad"]`` says which (1-based).
    """

    scenario: str
    target_ned_m: Vec3
    obstacles: tuple[Sphere, ...]
    vehicle_radius_m: float
    divergence_radius_m: float
    start_time_s: float = 0.0
    pads_ned_m: tuple[Vec3, ...] = ()
    min_clearance_m: float | None = None
    result: LandingResult | None = None

    def observe(self, state: VehicleState, event: StepEvent | None) -> LandingResult | None:
        """Take one state; return the result once the flight has ended (and every call after)."""
        if self.result is not None:
            return self.result
        p = state.position_ned_m
        t = state.time_s - self.start_time_s
        if not (is_finite(p) and is_finite(state.velocity_ned_m_s) and is_finite(state.attitude_q)):
            return self._end(t, EndReason.DIVERGED, "non-finite vehicle state")
        c = clearance_m(p, self.obstacles, self.vehicle_radius_m)
        if c is not None:
            self.note_clearance(c)
            if c < 0.0:
                return self._end(t, EndReason.COLLIDED, f"hit an obstacle at {_fmt(p)}", collided=True)
        if event is not None:
            v = event.touchdown_velocity_ned_m_s
            err = math.hypot(p[0] - self.target_ned_m[0], p[1] - self.target_ned_m[1])
            extra: dict[str, Any] = {}
            if len(self.pads_ned_m) > 1:
                errs = [math.hypot(p[0] - q[0], p[1] - q[1]) for q in self.pads_ned_m]
                k = min(range(len(errs)), key=errs.__getitem__)
                err, extra = errs[k], {"pad": k + 1}
            speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
            self.result = LandingResult(self.scenario, True, False, err, speed, v[2], t, self.min_clearance_m,
                                        EndReason.LANDED, extra=extra)
            return self.result
        tg = self.target_ned_m
        d = math.sqrt((p[0] - tg[0]) ** 2 + (p[1] - tg[1]) ** 2 + (p[2] - tg[2]) ** 2)
        if d > self.divergence_radius_m:
            return self._end(t, EndReason.DIVERGED, f"{d:.1f} m from the target")
        return None

    def note_clearance(self, clearance_m: float) -> None:
        """Take a clearance (m) of a state observed elsewhere (the lockstep's vehicle kernel computes those of
        the states it does not hand over, with ``clearance_m``'s operations) into ``min_clearance_m``."""
        self.min_clearance_m = clearance_m if self.min_clearance_m is None else min(self.min_clearance_m,
                                                                                   clearance_m)

    def end_without_landing(self, time_s: float, reason: EndReason, detail: str) -> LandingResult:
        """Close the flight from outside (time limit, shutdown)."""
        if self.result is None:
            self._end(time_s - self.start_time_s, reason, detail)
        assert self.result is not None
        return self.result

    def _end(self, t: float, reason: EndReason, detail: str, collided: bool = False) -> LandingResult:
        self.result = LandingResult(self.scenario, False, collided, None, None, None, t, self.min_clearance_m,
                                    reason, detail)
        return self.result


def _fmt(p: Vec3) -> str:
    return "(" + ", ".join(f"{x:.2f}" for x in p) + ")"
