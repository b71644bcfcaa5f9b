"""The mock's PX4 parameter table and store: the parameters its modes, failsafe and land detector read.

Names, types, units, defaults and ranges follow PX4's parameter reference (v1.14-era defaults); only the
parameters the mock actually uses are listed, so a ground station sees a short but truthful table. Values
are plain Python numbers; the MAVLink encoding (PX4 sends INT32 values bytewise inside PARAM_VALUE's
float) lives in ``mavlink_io``.

Like PX4's parameter protocol (mavlink_parameters.cpp: no range check on PARAM_SET), any number of the
right type is stored, out of range or not, and ``raw`` returns it as stored (the value PARAM_VALUE echoes).
The mock's own modules read ``get``/``get_int``, which return the value constrained to the documented range
(a non-finite float: the default), so a bad value cannot break the simulation; ``out_of_range`` lists the
parameters where the two differ. Only what cannot be stored at all is refused with ``ParamError``: an
unknown name, a non-number, a fractional value for an INT32 parameter. Boot-time values (mock.yaml,
``--param``) are checked strictly instead (``strict=True``: finite and in range), since a value out of range
there is a typo in a file the user controls, better named at start than silently clamped.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from enum import Enum


class ParamType(Enum):
    """The two PX4 parameter types (MAVLink MAV_PARAM_TYPE values)."""

    INT32 = 6
    REAL32 = 9


class ParamError(ValueError):
    """A parameter name, type or value the store refuses."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (≤ 16 chars), type, default, inclusive range, unit and meaning."""

    name: str
    type: ParamType
    default: float
    minimum: float
    maximum: float
    unit: str
    description: str


def _f(name: str, default: float, lo: float, hi: float, unit: str, text: str) -> ParamSpec:
    return ParamSpec(name, ParamType.REAL32, default, lo, hi, unit, text)


def _i(name: str, default: int, lo: int, hi: int, text: str) -> ParamSpec:
    return ParamSpec(name, ParamType.INT32, default, lo, hi, "", text)


# Sorted by name, as PX4 lists them; the index of a parameter is its position here.
PARAM_TABLE: tuple[ParamSpec, ...] = tuple(sorted((
    _f("COM_DISARM_LAND", 2.0, -1.0, 20.0, "s", "disarm this long after landing is detected (<= 0: never)"),
    _f("COM_DISARM_PRFLT", 10.0, -1.0, 20.0, "s", "disarm after arming without takeoff (<= 0: never)"),
    _i("COM_OBL_RC_ACT", 0, 0, 7,
       "offboard-loss action: 0 Position, 1 Altitude, 2 Manual, 3 Return, 4 Land, 5 Hold, 6 Terminate, "
       "7 Disarm"),
    _f("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "s", "time without an offboard setpoint before the failsafe"),
    _f("LNDMC_ROT_MAX", 20.0, 0.1, 360.0, "deg/s", "max roll/pitch rate in the landed state"),
    _f("LNDMC_TRIG_TIME", 1.0, 0.1, 10.0, "s", "total time through the three land-detector stages"),
    _f("LNDMC_XY_VEL_MAX", 1.5, 0.0, 10.0, "m/s", "max horizontal speed in the landed state"),
    _f("LNDMC_Z_VEL_MAX", 0.25, 0.0, 5.0, "m/s", "max vertical speed in the landed state"),
    _f("MIS_TAKEOFF_ALT", 2.5, 0.0, 100.0, "m", "takeoff altitude above home"),
    _f("MPC_LAND_ALT1", 10.0, 0.0, 122.0, "m", "above this height descend at MPC_Z_V_AUTO_DN"),
    _f("MPC_LAND_ALT2", 5.0, 0.0, 122.0, "m", "below this height descend at MPC_LAND_SPEED"),
    _f("MPC_LAND_SPEED", 0.7, 0.1, 5.0, "m/s", "final landing descent speed"),
    _f("MPC_MANTHR_MIN", 0.08, 0.0, 1.0, "", "minimum thrust in attitude (manual-like) control"),
    _f("MPC_THR_HOVER", 0.5, 0.1, 0.8, "", "hover thrust (normalized)"),
    _f("MPC_THR_MAX", 1.0, 0.0, 1.0, "", "maximum collective thrust in position control"),
    _f("MPC_THR_MIN", 0.12, 0.05, 1.0, "", "minimum collective thrust in position control"),
    _f("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, "deg", "maximum tilt in position control"),
    _f("MPC_TKO_SPEED", 1.5, 1.0, 5.0, "m/s", "takeoff climb rate"),
    _f("MPC_XY_CRUISE", 5.0, 3.0, 20.0, "m/s", "horizontal speed in auto modes"),
    _f("MPC_XY_P", 0.95, 0.0, 2.0, "1/s", "horizontal position gain"),
    _f("MPC_XY_VEL_I_ACC", 0.4, 0.0, 60.0, "1/s^2", "horizontal velocity integral gain"),
    _f("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, "m/s", "maximum horizontal speed"),
    _f("MPC_XY_VEL_P_ACC", 1.8, 1.2, 5.0, "1/s", "horizontal velocity gain"),
    _f("MPC_Z_P", 1.0, 0.1, 1.5, "1/s", "vertical position gain"),
    _f("MPC_Z_VEL_I_ACC", 2.0, 0.2, 3.0, "1/s^2", "vertical velocity integral gain"),
    _f("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "m/s", "maximum descent speed"),
    _f("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "m/s", "maximum climb speed"),
    _f("MPC_Z_VEL_P_ACC", 4.0, 2.0, 15.0, "1/s", "vertical velocity gain"),
    _f("MPC_Z_V_AUTO_DN", 1.5, 0.5, 4.0, "m/s", "descent speed in auto modes above MPC_LAND_ALT1"),
    _f("NAV_ACC_RAD", 2.0, 0.05, 200.0, "m", "horizontal acceptance radius of a waypoint"),
    _f("NAV_MC_ALT_RAD", 0.8, 0.05, 200.0, "m", "vertical acceptance radius of a waypoint (multicopter)"),
    _i("RTL_CONE_ANG", 45, 0, 90, "return: half angle of the cone that lowers the return altitude near home"),
    _f("RTL_DESCEND_ALT", 30.0, 2.0, 100.0, "m", "return: descend to this height above home before landing"),
    _f("RTL_MIN_DIST", 10.0, 0.5, 100.0, "m", "return: within this distance of home the cone applies"),
    _f("RTL_RETURN_ALT", 60.0, 0.0, 150.0, "m", "return: climb to at most this height above home"),
), key=lambda s: s.name))

_SPEC_BY_NAME: dict[str, ParamSpec] = {s.name: s for s in PARAM_TABLE}


def spec(name: str) -> ParamSpec:
    """The spec of a parameter; ParamError if the mock has none by that name."""
    try:
        return _SPEC_BY_NAME[name]
    except KeyError:
        raise ParamError(f"unknown parameter {name!r}") from None


def check_value(s: ParamSpec, value: float, strict: bool = False) -> float | int:
    """The value as stored (int for INT32), or ParamError when it cannot be stored at all.

    No range check unless ``strict``: PX4 stores out-of-range values too (see ``constrained`` for what the
    mock uses). ``strict`` also refuses non-finite values and values outside the range.
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParamError(f"{s.name}: expected a number, got {value!r}")
    if strict and not math.isfinite(value):
        raise ParamError(f"{s.name}: must be finite, got {value}")
    if strict and not s.minimum <= value <= s.maximum:
        raise ParamError(f"{s.name}: {value} outside [{s.minimum:g}, {s.maximum:g}]")
    if s.type is ParamType.INT32:
        if not math.isfinite(value) or float(value) != float(int(value)):
            raise ParamError(f"{s.name}: INT32 parameter, got {value}")
        return int(value)
    return float(value)


def constrained(s: ParamSpec, value: float | int) -> float | int:
    """What the mock's modules use: the stored value clamped to the range; non-finite → the default."""
    if not math.isfinite(value):
        value = s.default
    value = min(max(value, s.minimum), s.maximum)
    return int(value) if s.type is ParamType.INT32 else float(value)


class ParamStore:
    """The current parameter values, by name; starts from the defaults plus optional overrides."""

    def __init__(self, overrides: Mapping[str, float] | None = None) -> None:
        self._values: dict[str, float | int] = {
            s.name: (int(s.default) if s.type is ParamType.INT32 else float(s.default)) for s in PARAM_TABLE
        }
        for name, value in (overrides or {}).items():
            self.set(name, value, strict=True)

    def __len__(self) -> int:
        return len(PARAM_TABLE)

    def __iter__(self) -> Iterator[ParamSpec]:
        return iter(PARAM_TABLE)

    def get(self, name: str) -> float:
        """Current value as a float (INT32 values are exact in a float), constrained to its range."""
        return float(constrained(spec(name), self._values[name]))

    def get_int(self, name: str) -> int:
        """Current value of an INT32 parameter, constrained to its range."""
        s = spec(name)
        if s.type is not ParamType.INT32:
            raise ParamError(f"{name}: not an INT32 parameter")
        return int(constrained(s, self._values[name]))

    def get_raw_int(self, name: str) -> int:
        """Current value of an INT32 parameter exactly as stored (PX4 modules that switch on a value see this)."""
        if spec(name).type is not ParamType.INT32:
            raise ParamError(f"{name}: not an INT32 parameter")
        return int(self._values[name])

    def out_of_range(self) -> list[str]:
        """Names of the parameters whose stored value differs from what the mock uses."""
        return [s.name for s in PARAM_TABLE if constrained(s, self._values[s.name]) != self._values[s.name]
                or not math.isfinite(self._values[s.name])]

    def raw(self, name: str) -> float | int:
        """Current value in its own type (int for INT32)."""
        spec(name)
        return self._values[name]

    def index_of(self, name: str) -> int:
        """Position of a parameter in the table (PARAM_VALUE's param_index)."""
        return PARAM_TABLE.index(spec(name))

    def by_index(self, index: int) -> ParamSpec:
        """The spec at a table index; ParamError when out of range."""
        if not 0 <= index < len(PARAM_TABLE):
            raise ParamError(f"parameter index {index} outside 0..{len(PARAM_TABLE) - 1}")
        return PARAM_TABLE[index]

    def set(self, name: str, value: float, strict: bool = False) -> float | int:
        """Store (any number of the right type, as PX4; ``strict``: finite and in range only); return the
        stored value. Refusals leave the old value."""
        stored = check_value(spec(name), value, strict)
        self._values[name] = stored
        return stored
