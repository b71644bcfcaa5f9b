"""Scripted landing missions: a YAML list of steps run one after the other, each within a timeout.

```yaml
name: two-pads
steps:
  - arm: {}
  - takeoff: {altitude_m: 8.0}                       # above home; waits for Hold after the climb
  - goto: {north_m: -5.0, east_m: 0.0, up_m: 8.0}    # relative to home; waits until there
  - land: {pad: 1}                                   # the visual landing (offboard/landing.py)
  - wait: {seconds: 2.0}
  - arm: {}
  - takeoff: {altitude_m: 6.0}
  - goto: {north_m: 6.0, east_m: 2.0, up_m: 6.0}
  - land: {pad: 2, timeout_s: 120}
```

Steps: ``arm``, ``disarm``, ``takeoff`` (altitude_m), ``goto`` (north_m, east_m, up_m; yaw_deg optional),
``land`` (pad: the visual landing on that pad of configs/client.yaml), ``autopilot_land`` (the autopilot's
own Land mode), ``hold``, ``wait`` (seconds). Every step takes an optional ``timeout_s`` (defaults in
``DEFAULT_TIMEOUTS_S``). The file is strict: an unknown step or key, a missing key, a wrong type or a
non-finite number is a ``MissionError`` naming the file, the step's number and the key.

The goto and takeoff steps know they are done from the autopilot's own position telemetry (the autopilot
navigates there); the landing law never sees a position. A step that fails ends the mission with a
``MissionError`` naming the step; a vehicle left in the air is then put in the configured failsafe mode.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from offboard.camera_io import FrameSource
from offboard.client_config import ClientConfig, FailsafeAction
from offboard.config import YAML_LOADER
from offboard.landing import LandingReport, visual_landing
from offboard.link import Link, LinkError
from offboard.pipeline import HoverEstimator

log = logging.getLogger(__name__)

# A visual landing ends by itself within configs/client.yaml's timeouts (landing_s + disarm_s, 160 s by default):
# its step's own default bound lies beyond that, so that the landing's outcome, not the step's timeout, says how
# it ended.
DEFAULT_TIMEOUTS_S = {"arm": 5.0, "disarm": 5.0, "takeoff": 40.0, "goto": 60.0, "land": 240.0,
                      "autopilot_land": 90.0, "hold": 5.0, "wait": 3600.0}
# A goto is done when the autopilot's own estimate is this close and this slow: the estimate wanders by a few
# decimetres in a hover (PX4 SITL: 0.3–0.45 m in 5 s), and PX4's own waypoint acceptance (NAV_ACC_RAD) is 2 m.
GOTO_TOLERANCE_M = 1.0
GOTO_SPEED_M_S = 0.3
POLL_S = 0.05

_ARGS: dict[str, dict[str, type]] = {
    "arm": {}, "disarm": {}, "hold": {}, "autopilot_land": {},
    "takeoff": {"altitude_m": float},
    "goto": {"north_m": float, "east_m": float, "up_m": float, "yaw_deg": float},
    "land": {"pad": int},
    "wait": {"seconds": float},
}
_OPTIONAL = {"yaw_deg", "timeout_s"}


class MissionError(ValueError):
    """A mission file that cannot be run, or a step that failed; the message names the step."""


@dataclass(frozen=True)
class Step:
    """One mission step: its kind, its arguments and its timeout (s)."""

    number: int  # 1-based, as a person counts the file's steps
    kind: str
    args: dict[str, float | int]
    timeout_s: float

    def __str__(self) -> str:
        a = ", ".join(f"{k}={v:g}" for k, v in self.args.items())
        return f"step {self.number} ({self.kind}{': ' + a if a else ''})"


@dataclass(frozen=True)
class Mission:
    """A parsed mission."""

    name: str
    steps: tuple[Step, ...]
    source: str


@dataclass
class MissionReport:
    """What the mission did: the steps done, the landings, and why it stopped if it did."""

    mission: str
    completed: list[str] = field(default_factory=list)
    landings: list[LandingReport] = field(default_factory=list)
    error: str = ""

    @property
    def ok(self) -> bool:
        """Every step done, every landing landed."""
        return not self.error and all(r.ok for r in self.landings)


def parse_mission(data: Any, source: str) -> Mission:
    """Validate a mission document (as YAML gives it)."""
    if not isinstance(data, dict):
        raise MissionError(f"{source}: (top level): expected a mapping with name and steps")
    unknown = set(data) - {"name", "steps"}
    if unknown:
        raise MissionError(f"{source}: {sorted(unknown)[0]}: unknown key")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise MissionError(f"{source}: name: expected a string")
    raw_steps = data.get("steps")
    if not isinstance(raw_steps, list) or not raw_steps:
        raise MissionError(f"{source}: steps: expected a non-empty list")
    steps = []
    for i, raw in enumerate(raw_steps, start=1):
        where = f"{source}: steps.{i}"
        if isinstance(raw, str):
            raw = {raw: {}}
        if not isinstance(raw, dict) or len(raw) != 1:
            raise MissionError(f"{where}: expected one step kind, e.g. 'land: {{pad: 1}}'")
        kind, args = next(iter(raw.items()))
        if kind not in _ARGS:
            raise MissionError(f"{where}: unknown step {kind!r} (steps: {', '.join(sorted(_ARGS))})")
        args = {} if args is None else args
        if not isinstance(args, dict):
            raise MissionError(f"{where}.{kind}: expected a mapping of arguments")
        spec = _ARGS[kind]
        for key in args:
            if key not in spec and key != "timeout_s":
                raise MissionError(f"{where}.{kind}.{key}: unknown key")
        parsed: dict[str, float | int] = {}
        for key, typ in spec.items():
            if key not in args:
                if key in _OPTIONAL:
                    continue
                raise MissionError(f"{where}.{kind}.{key}: missing key")
            parsed[key] = _number(args[key], typ, f"{where}.{kind}.{key}")
        timeout = _number(args.get("timeout_s", DEFAULT_TIMEOUTS_S[kind]), float, f"{where}.{kind}.timeout_s")
        if timeout <= 0.0:
            raise MissionError(f"{where}.{kind}.timeout_s: must be > 0")
        _check_step(kind, parsed, f"{where}.{kind}")
        steps.append(Step(i, kind, parsed, float(timeout)))
    return Mission(name, tuple(steps), source)


def _number(v: Any, typ: type, where: str) -> float | int:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise MissionError(f"{where}: expected a number, got {v!r}")
    if typ is int:
        if not isinstance(v, int):
            raise MissionError(f"{where}: expected a whole number, got {v!r}")
        return v
    if not math.isfinite(v):
        raise MissionError(f"{where}: must be finite")
    return float(v)


def _check_step(kind: str, args: dict[str, float | int], where: str) -> None:
    if kind == "takeoff" and not 0.5 <= args["altitude_m"] <= 120.0:
        raise MissionError(f"{where}.altitude_m: must be within 0.5..120 m")
    if kind == "goto" and not 0.5 <= args["up_m"] <= 120.0:
        raise MissionError(f"{where}.up_m: must be within 0.5..120 m above home")
    if kind == "land" and args["pad"] < 1:
        raise MissionError(f"{where}.pad: pads are numbered from 1")
    if kind == "wait" and args["seconds"] < 0.0:
        raise MissionError(f"{where}.seconds: must be >= 0")


def load_mission(path: str | Path) -> Mission:
    """A mission file; MissionError naming the file for an unreadable or malformed one."""
    p = Path(path)
    try:
        data = yaml.load(p.read_text(encoding="utf-8"), Loader=YAML_LOADER)
    except OSError as exc:
        raise MissionError(f"{p}: cannot read: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise MissionError(f"{p}: not valid YAML: {exc}".replace("\n", " ")) from None
    return parse_mission(data, str(p))


async def _until(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} not within {timeout_s:g} s")
        await asyncio.sleep(POLL_S)


async def run_mission(link: Link, frames: FrameSource, config: ClientConfig, mission: Mission,
                      make_hover: Callable[[float], HoverEstimator] | None = None,
                      status: Callable[[str], None] | None = None, log_dir: Path | None = None) -> MissionReport:
    """Run every step in order; a failing step stops the mission (``report.error`` names it). With ``log_dir``
    each visual landing writes its flight log there (``landing-K-pad-N.csv``)."""
    report = MissionReport(mission.name)
    tel = link.telemetry
    for step in mission.steps:
        log.info("mission %s: %s", mission.name, step)
        if status is not None:
            status(f"mission {mission.name}: {step}")
        try:
            await asyncio.wait_for(_run_step(link, frames, config, step, report, make_hover, status, log_dir),
                                   step.timeout_s)
        except TimeoutError as exc:
            report.error = f"{mission.source}: {step}: {str(exc) or f'not done within {step.timeout_s:g} s'}"
        except (LinkError, MissionError) as exc:
            report.error = f"{mission.source}: {step}: {exc}"
        if report.error:
            break
        report.completed.append(str(step))
    if report.error:
        log.error("%s", report.error)
        if tel.armed and tel.landed_state not in ("ON_GROUND", "UNKNOWN"):
            try:
                await (link.land() if config.failsafe_action is FailsafeAction.LAND else link.hold())
                report.error += f"; vehicle left in {config.failsafe_action.value}"
            except LinkError as exc:
                report.error += f"; failsafe {config.failsafe_action.value} failed: {exc}"
    return report


async def _run_step(link: Link, frames: FrameSource, config: ClientConfig, step: Step, report: MissionReport,
                    make_hover: Callable[[float], HoverEstimator] | None,
                    status: Callable[[str], None] | None, log_dir: Path | None) -> None:
    tel = link.telemetry
    a = step.args
    if step.kind == "arm":
        if tel.flight_mode not in ("HOLD", "TAKEOFF"):
            await link.hold()  # PX4 keeps the last mode (e.g. OFFBOARD) after a landing; arm from Hold
            await _until(lambda: tel.flight_mode == "HOLD", step.timeout_s / 2, "Hold mode")
        await link.arm()
        await _until(lambda: tel.armed is True, step.timeout_s, "armed")
    elif step.kind == "disarm":
        await link.disarm()
        await _until(lambda: tel.armed is False, step.timeout_s, "disarmed")
    elif step.kind == "takeoff":
        await link.takeoff(float(a["altitude_m"]))
        await _until(lambda: tel.flight_mode == "TAKEOFF" or tel.landed_state == "IN_AIR", 5.0, "takeoff start")
        target = -float(a["altitude_m"])
        await _until(lambda: tel.flight_mode == "HOLD" and tel.landed_state == "IN_AIR"
                     and tel.position_ned_m is not None and abs(tel.position_ned_m[2] - target) < 1.0,
                     step.timeout_s, f"hover at {a['altitude_m']:g} m")
    elif step.kind == "goto":
        n, e, up = float(a["north_m"]), float(a["east_m"]), float(a["up_m"])
        await link.goto_relative(n, e, up, float(a.get("yaw_deg", math.nan)))

        def there() -> bool:
            p, v = tel.position_ned_m, tel.velocity_ned_m_s
            return (p is not None and v is not None and math.dist(p, (n, e, -up)) < GOTO_TOLERANCE_M
                    and math.hypot(*v) < GOTO_SPEED_M_S)

        await _until(there, step.timeout_s, f"arrival {GOTO_TOLERANCE_M:g} m from ({n:g}, {e:g}, {up:g} up)")
    elif step.kind == "land":
        log = None if log_dir is None else log_dir / f"landing-{len(report.landings) + 1}-pad-{int(a['pad'])}.csv"
        landing = await visual_landing(link, frames, config, int(a["pad"]), make_hover=make_hover, status=status,
                                       log_path=log)
        report.landings.append(landing)
        if not landing.ok:
            raise MissionError(f"visual landing {landing.outcome.value}: {landing.detail}")
    elif step.kind == "autopilot_land":
        await link.land()
        await _until(lambda: tel.armed is False, step.timeout_s, "landed and disarmed")
    elif step.kind == "hold":
        await link.hold()
        await _until(lambda: tel.flight_mode == "HOLD", step.timeout_s, "Hold mode")
    elif step.kind == "wait":
        await asyncio.sleep(float(a["seconds"]))
