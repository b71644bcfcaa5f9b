"""The MAVLink and PX4 enumerations the mock autopilot speaks: MAV_RESULT, MAV_SEVERITY, the MAV_CMD ids it
handles, MAV_LANDED_STATE, and PX4's flight modes with their HEARTBEAT.custom_mode encoding.

Values only (no state, no behaviour beyond the custom_mode encoding and decoding): they are the numbers on the
wire, taken from MAVLink's common.xml and PX4's ``px4_custom_mode.h`` (re-stated, not copied).
"""

from __future__ import annotations

from enum import Enum, IntEnum

FORCE_MAGIC = 21196.0  # MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming/disarming


class MavResult(IntEnum):
    """MAV_RESULT values used in COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class Severity(IntEnum):
    """MAV_SEVERITY values used in STATUSTEXT."""

    CRITICAL = 2
    WARNING = 4
    NOTICE = 5
    INFO = 6


class MavCmd(IntEnum):
    """The MAV_CMD ids the state machine handles."""

    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    DO_SET_MODE = 176
    DO_REPOSITION = 192
    COMPONENT_ARM_DISARM = 400


class LandedState(IntEnum):
    """MAV_LANDED_STATE as EXTENDED_SYS_STATE reports it."""

    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class FlightMode(Enum):
    """PX4 flight modes as (main mode, sub mode); ``custom_mode`` is HEARTBEAT's encoding."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    READY = (4, 1)
    TAKEOFF = (4, 2)
    HOLD = (4, 3)
    MISSION = (4, 4)
    RTL = (4, 5)
    LAND = (4, 6)
    ACRO = (5, 0)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)

    @property
    def custom_mode(self) -> int:
        """main << 16 | sub << 24, as PX4 puts it in HEARTBEAT.custom_mode."""
        main, sub = self.value
        return (main << 16) | (sub << 24)

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> FlightMode | None:
        """The mode for DO_SET_MODE's param2/param3 (AUTO with sub 0 means Hold), None if unknown."""
        if main == 4 and sub == 0:
            return cls.HOLD
        if main != 4:
            sub = 0
        for m in cls:
            if m.value == (main, sub):
                return m
        return None


# PX4's AUTO main mode (its sub modes): HEARTBEAT.base_mode adds AUTO | GUIDED | STABILIZE for these.
AUTO_MODES = frozenset({FlightMode.TAKEOFF, FlightMode.HOLD, FlightMode.MISSION, FlightMode.RTL, FlightMode.LAND,
                        FlightMode.READY})
# The names PX4 uses for its modes in STATUSTEXT.
PX4_MODE_NAMES = {FlightMode.MANUAL: "Manual", FlightMode.ALTCTL: "Altitude", FlightMode.POSCTL: "Position",
                  FlightMode.READY: "Ready", FlightMode.TAKEOFF: "Takeoff", FlightMode.HOLD: "Hold",
                  FlightMode.MISSION: "Mission", FlightMode.RTL: "Return", FlightMode.LAND: "Land",
                  FlightMode.ACRO: "Acro", FlightMode.OFFBOARD: "Offboard", FlightMode.STABILIZED: "Stabilized"}
