"""How closely the mock imitates PX4 SITL (SIH): the one switch every part of the mock consults.

``Fidelity.PX4`` (the default) models what a client meets on real PX4 SITL with its SIH simulator: an
estimator's drift and noise on the position telemetry, PX4's takeoff and landing profiles, its default
stream set and rates, and PX4's latencies. ``Fidelity.IDEAL`` keeps the mock's exact behaviour — the
true state in every telemetry message and instantaneous responses — for tests that check something else
and want exact numbers. Pure: an enum, no state.
"""

from __future__ import annotations

from enum import Enum


class Fidelity(Enum):
    """``px4``: behave like PX4 SITL (SIH); ``ideal``: exact telemetry and instantaneous behaviours."""

    PX4 = "px4"
    IDEAL = "ideal"

    @property
    def is_px4(self) -> bool:
        """True when PX4's imperfections (estimator, profiles, latencies) are to be modelled."""
        return self is Fidelity.PX4

    @classmethod
    def parse(cls, value: str | Fidelity) -> Fidelity:
        """``"px4"``/``"ideal"`` (case-insensitive) or a Fidelity; ValueError naming the choices otherwise."""
        if isinstance(value, Fidelity):
            return value
        try:
            return cls(str(value).strip().lower())
        except ValueError:
            choices = ", ".join(f.value for f in cls)
            raise ValueError(f"fidelity must be one of {choices}, got {value!r}") from None


DEFAULT_FIDELITY = Fidelity.PX4

__all__ = ["DEFAULT_FIDELITY", "Fidelity"]
