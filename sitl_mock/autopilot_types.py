"""The values that cross the mock autopilot's boundary, and the status its parts share.

In: ``AutopilotConfig`` (at boot) and ``CommandRequest`` (a decoded COMMAND_LONG/COMMAND_INT). Out: the events
(``StatusText``, ``ModeChange``, ``MissionCurrent``, ``MissionReached``) the I/O shell sends. Shared:
``SharedStatus``, what the commander, the navigator and the flight control all read — the config and
parameters, the vehicle's true state and the time (µs of the mock's boot clock), the land detector, the mode
and arming state (written only by the commander, as PX4's vehicle_status topic) — and the event queue they
all append to. Pure: no sockets, no clocks.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from sitl_mock.fidelity import Fidelity
from sitl_mock.geodesy import GeoOrigin
from sitl_mock.geometry import Vec3
from sitl_mock.land_detector import LandDetector
from sitl_mock.px4_enums import FlightMode, Severity
from sitl_mock.px4_params import ParamStore
from sitl_mock.vehicle import VehicleParams, VehicleState


@dataclass(frozen=True)
class CommandRequest:
    """A COMMAND_LONG or COMMAND_INT, decoded. ``params`` are param1..param7 (NaN where unused).

    ``params[4]``/``params[5]`` are latitude/longitude in degrees (NaN = not set) for both messages: the
    codec has already scaled COMMAND_INT's x/y (degE7) and mapped its INT32_MAX marker to NaN. ``frame`` is
    COMMAND_INT's MAV_FRAME, None for COMMAND_LONG (whose positions PX4 takes as global, altitude AMSL).
    """

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int | None = None


@dataclass(frozen=True)
class StatusText:
    """A STATUSTEXT to send."""

    severity: Severity
    text: str


@dataclass(frozen=True)
class ModeChange:
    """The mode or arming state changed at ``time_us`` (boot clock); the next HEARTBEAT carries it (PX4 sends
    no extra heartbeat on a change)."""

    time_us: int
    mode: FlightMode
    armed: bool
    reason: str


@dataclass(frozen=True)
class MissionCurrent:
    """The current mission item changed (the shell sends MISSION_CURRENT)."""

    seq: int


@dataclass(frozen=True)
class MissionReached:
    """A mission item was reached (the shell sends MISSION_ITEM_REACHED)."""

    seq: int


Event = StatusText | ModeChange | MissionCurrent | MissionReached


@dataclass(frozen=True)
class AutopilotConfig:
    """What the state machine is told at boot: the vehicle (for g), the geodetic origin, the home point."""

    vehicle: VehicleParams
    origin: GeoOrigin
    home_ned_m: Vec3
    fidelity: Fidelity = Fidelity.IDEAL  # PX4: PX4's takeoff and landing profiles (sitl_mock/auto_profiles)


@dataclass(eq=False)
class SharedStatus:
    """What the autopilot's parts read in common; one instance, owned by ``Autopilot``.

    ``vehicle``, ``now_us`` and ``tick_s`` are the latest update's (a command or a crash sets ``now_us`` to its
    time); ``mode``, ``armed`` and ``armed_us`` (boot time of the arming, None disarmed) are the
    commander's to write; ``events`` are queued oldest first for the shell.
    """

    config: AutopilotConfig
    params: ParamStore
    detector: LandDetector
    vehicle: VehicleState
    now_us: int
    armed: bool
    armed_us: int | None
    mode: FlightMode = FlightMode.HOLD
    tick_s: float = 0.004
    events: list[Event] = field(default_factory=list)

    def say(self, severity: Severity, text: str) -> None:
        """Queue a STATUSTEXT."""
        self.events.append(StatusText(severity, text))
