"""A differential run, mock vs real PX4 SITL: one scripted flight over raw MAVLink, its trace, the comparison.

The script (``fly``) talks to one autopilot over one UDP socket with pymavlink's codec, as a ground station
(system 255, component 190, HEARTBEAT at 1 Hz), and records every message that arrives with its arrival
time (host monotonic, s). The same script runs against PX4 SITL SIH (its offboard-API link, instance N:
``Endpoint.px4(N)``) and against the in-process mock (``run_mock``: ``MockRuntime`` on an OS-chosen port, 1×,
fidelity px4). Both are started with MIS_TAKEOFF_ALT = 5 and COM_OBL_RC_ACT = 4 (Land on offboard loss).

The flight: 8 s on the ground counting messages by type; arm; NAV_TAKEOFF (to MIS_TAKEOFF_ALT); Hold 5 s;
a 0.5 s burst of attitude setpoints, 2 s of silence, DO_SET_MODE Offboard (the stream is stale: PX4 ACKs it
and stays in Hold); two requests PX4 refuses or ignores in the air (disarm; DO_SET_MODE Position without
RC); attitude offboard, level at thrust 0.5 (about SIH's hover thrust) at 20 Hz, DO_SET_MODE Offboard, 3 s;
the stream stops half-way between two heartbeats (so that both switches are seen at the same heartbeat);
the offboard-loss failsafe lands the vehicle; the script waits for the auto-disarm. Every wait is bounded.

``compare`` turns two traces into rows (name, PX4, mock, verdict): the same mode sequence, the same ACK
results, timings and speeds within ``TOLERANCE`` (relative; ``ROW_TOLERANCE`` where PX4's own spread over
repeated runs is wider, ``ROW_ABS_TOLERANCE_S`` in seconds where that spread does not scale with the value),
the rates of ``KEY_MESSAGES`` within it, and every message type seen by either side (side by side, not
judged). Differences measured and documented in docs/mock.md are ``KNOWN_DIFFERENCES``,
held within their own bound so that they cannot grow unnoticed. Figures that depend on the 1 Hz heartbeat's
phase (a mode seen 0-1 s after it changed) are printed, not judged, except where the script fixes the phase
(the stream stops half-way between two heartbeats). Vertical figures of the landing and the offboard climb
come from HIL_STATE_QUATERNION (SIH's truth, requested at 50 Hz after the rate window), the takeoff's also
from LOCAL_POSITION_NED (the estimate, which PX4's controller flies).
"""

from __future__ import annotations

import asyncio
import math
import os
import socket
import statistics
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2

TOLERANCE = 0.20  # PX4's own run-to-run spread on most figures is within this (docs/mock.md, five runs)
# Differences measured and documented in docs/mock.md ("What it does not model"), judged with a wider bound
# so that they cannot grow unnoticed. Name prefix -> (what differs, bound).
KNOWN_DIFFERENCES: dict[str, tuple[str, float]] = {
    "takeoff: climb starts": ("the mock's estimate leaves the ground 0.8 s before its truth (PX4's 0.1-0.4 s)",
                              0.40),
    "takeoff: 95 %": ("PX4 lifts off ~0.7 s later, climbs at 1.2 m/s, not 1.4, and creeps over the last 0.5 m",
                      0.40),
    "takeoff (truth): 95 %": ("as above", 0.40),
    "offboard (truth): climb": ("PX4 climbs 0.31-0.40 m (0.18 m/s at thrust 0.5), the mock 0.52 m (0.25 m/s)",
                                1.0),
}
# Rows where PX4's own spread over repeated runs (docs/mock.md, five runs) is wider than TOLERANCE: its range.
ROW_TOLERANCE = {
    "land: descent 0.25-0.5": 0.70,  # PX4 0.22-0.37 m/s (the crawl as its estimate sees the ground)
}
# Rows judged by an absolute bound (s): PX4's land detection after the true touchdown spreads over a range
# that does not scale with the value, so a relative bound about one PX4 run refuses a mock at the range's
# centre whenever PX4 falls at its low end. Measured on 2026-12-18 (this build, 2 shared cores): touchdown ->
# ON_GROUND 2.4-3.8 s (five runs, docs/mock.md), then 1.66, 2.15, 2.20, 2.42, 3.73 s and once 17.8 s;
# touchdown -> disarmed seen 5.2-6.6 s, then 3.66-5.72 s and once 20.0 s; the mock 2.99-3.14 s and 5.39-5.67 s.
# Each bound is the mock's largest distance from PX4's range (1.48 s, 2.01 s) plus 0.1 s: the 17.8 s outlier
# (the trace is kept beside a failed run) still fails.
ROW_ABS_TOLERANCE_S = {
    "land: touchdown -> ON_GROUND": 1.6,
    "land: touchdown -> disarmed": 2.1,
}
PARAMS: dict[str, float] = {"MIS_TAKEOFF_ALT": 5.0, "COM_OBL_RC_ACT": 4}
KEY_MESSAGES = ("ATTITUDE", "ATTITUDE_QUATERNION", "HIGHRES_IMU", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
                "EXTENDED_SYS_STATE", "HEARTBEAT", "SYS_STATUS", "GPS_RAW_INT", "VFR_HUD")
GCS_SYSID, GCS_COMPID = 255, 190
# Named timings (s) of the script.
RATE_WINDOW_S = 8.0
HOLD_S = 5.0
STALE_BURST_S = 0.5
STALE_GAP_S = 2.0
OFFBOARD_S = 3.0
SETPOINT_PERIOD_S = 0.05  # MAVSDK's offboard re-send period
HOVER_THRUST = 0.5
CUT_PHASE_S = 0.5  # the stream stops this long after a heartbeat
ACK_TIMEOUT_S = 3.0
CONNECT_TIMEOUT_S = 15.0
STEP_TIMEOUT_S = 40.0

# PX4 custom_mode: main mode in bits 16-23, sub mode (AUTO's) in bits 24-31.
MAIN_NAMES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED", 8: "RATTITUDE"}
AUTO_NAMES = {1: "READY", 2: "TAKEOFF", 3: "HOLD", 4: "MISSION", 5: "RTL", 6: "LAND", 8: "FOLLOW", 9: "PRECLAND"}
MAIN_AUTO, MAIN_POSCTL, MAIN_OFFBOARD = 4, 3, 6
ON_GROUND = 1  # MAV_LANDED_STATE_ON_GROUND


def mode_name(custom_mode: int) -> str:
    """PX4's name of a HEARTBEAT custom_mode."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    if main == MAIN_AUTO:
        return AUTO_NAMES.get(sub, f"AUTO.{sub}")
    return MAIN_NAMES.get(main, f"MAIN.{main}")


@dataclass(frozen=True)
class Endpoint:
    """Where the script's socket binds and, if known, where it sends first."""

    bind: tuple[str, int]
    peer: tuple[str, int] | None  # None: answer whoever sends first (PX4's offboard link sends to us)

    @staticmethod
    def px4(instance: int) -> Endpoint:
        return Endpoint(("0.0.0.0", 14540 + instance), None)

    @staticmethod
    def mock(port: int) -> Endpoint:
        return Endpoint(("127.0.0.1", 0), ("127.0.0.1", port))


@dataclass
class Trace:
    """What one run recorded. Times: host monotonic s."""

    label: str
    modes: list[tuple[float, str, bool]] = field(default_factory=list)  # each change: (t, mode, armed)
    heartbeats: list[float] = field(default_factory=list)
    acks: dict[str, int] = field(default_factory=dict)  # step label -> MAV_RESULT (-1: no ACK)
    counts: Counter[str] = field(default_factory=Counter)  # message types over the rate window
    window_s: float = 0.0
    all_types: set[str] = field(default_factory=set)
    local: list[tuple[float, float, float]] = field(default_factory=list)  # (t, z_m down, vz_m_s down)
    truth: list[tuple[float, float, float]] = field(default_factory=list)  # HIL_STATE_QUATERNION (t, alt_m, vz_m_s)
    landed: list[tuple[float, int]] = field(default_factory=list)  # changes of EXTENDED_SYS_STATE.landed_state
    texts: list[tuple[float, str]] = field(default_factory=list)
    events: dict[str, float] = field(default_factory=dict)  # named instants of the script

    def mode_at(self, t: float) -> str:
        """The last mode seen at or before ``t``."""
        name = ""
        for tm, m, _ in self.modes:
            if tm <= t:
                name = m
        return name

    def first_mode_after(self, mode: str, t: float) -> float | None:
        """When ``mode`` was first seen (a heartbeat) after ``t``."""
        for tm, m, _ in self.modes:
            if tm > t and m == mode:
                return tm
        return None


class Pilot:
    """The script's side of the link: one socket, the codec, the recorder."""

    def __init__(self, endpoint: Endpoint, trace: Trace) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(endpoint.bind)
        self.sock.settimeout(0.005)
        self.peer = endpoint.peer
        self.trace = trace
        self.mav = mavlink2.MAVLink(None, GCS_SYSID, GCS_COMPID)
        self.parser = mavlink2.MAVLink(None, 0, 0)
        self.parser.robust_parsing = True
        self.sysid: int | None = None
        self.mode = ""
        self.armed = False
        self.counting = False
        self.z_m = math.nan
        self.vz_m_s = math.nan
        self.landed_state = -1
        self.last_heartbeat = -math.inf
        self._next_gcs_heartbeat = 0.0
        self._stream_until = -math.inf
        self._next_setpoint = 0.0
        self.last_setpoint = -math.inf
        self._ack: dict[int, int] = {}

    def close(self) -> None:
        self.sock.close()

    def send(self, msg: Any) -> None:
        if self.peer is not None:
            self.sock.sendto(msg.pack(self.mav), self.peer)

    # ------------------------------------------------------------------ receive
    def _on(self, m: Any, t: float) -> None:
        name = m.get_type()
        tr = self.trace
        tr.all_types.add(name)
        if self.counting:
            tr.counts[name] += 1
        if name == "HEARTBEAT" and m.get_srcComponent() == 1 and m.type != mavlink2.MAV_TYPE_GCS:
            if self.sysid is None:
                self.sysid = m.get_srcSystem()
            mode = mode_name(m.custom_mode)
            armed = bool(m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
            tr.heartbeats.append(t)
            self.last_heartbeat = t
            if (mode, armed) != (self.mode, self.armed) or not tr.modes:
                tr.modes.append((t, mode, armed))
            self.mode, self.armed = mode, armed
        elif name == "LOCAL_POSITION_NED":
            self.z_m, self.vz_m_s = m.z, m.vz
            tr.local.append((t, m.z, m.vz))
        elif name == "HIL_STATE_QUATERNION":  # SIH's (the mock's) ground truth: alt mm AMSL, vz cm/s down
            tr.truth.append((t, m.alt * 1e-3, m.vz * 1e-2))
        elif name == "EXTENDED_SYS_STATE":
            if m.landed_state != self.landed_state:
                tr.landed.append((t, m.landed_state))
            self.landed_state = m.landed_state
        elif name == "COMMAND_ACK":
            if m.get_srcComponent() == 1 and m.result != mavlink2.MAV_RESULT_IN_PROGRESS:
                self._ack[m.command] = m.result
        elif name == "STATUSTEXT":
            tr.texts.append((t, m.text))

    def pump(self, seconds: float, until: Callable[[], bool] | None = None) -> bool:
        """Receive (and keep the GCS heartbeat and any setpoint stream going) for ``seconds`` or until
        ``until()``; whether ``until`` held."""
        end = time.monotonic() + seconds
        while True:
            now = time.monotonic()
            if until is not None and until():
                return True
            if now >= end:
                return False
            if now >= self._next_gcs_heartbeat and self.peer is not None:
                self._next_gcs_heartbeat = now + 1.0
                self.send(self.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                                                    mavlink2.MAV_STATE_ACTIVE))
            if now < self._stream_until and now >= self._next_setpoint:
                self._next_setpoint = now + SETPOINT_PERIOD_S
                self._setpoint(now)
            try:
                data, addr = self.sock.recvfrom(65536)
            except (TimeoutError, BlockingIOError):
                continue
            if self.peer is None:
                self.peer = addr
            t = time.monotonic()
            for m in self.parser.parse_buffer(data) or []:
                self._on(m, t)

    # ------------------------------------------------------------------ send
    def _setpoint(self, now: float) -> None:
        if self.sysid is None:
            return
        ignore_rates = 0b0000_0111  # body roll/pitch/yaw rate ignored: attitude + thrust
        self.send(self.mav.set_attitude_target_encode(int(now * 1000) & 0xFFFFFFFF, self.sysid, 1, ignore_rates,
                                                      [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, HOVER_THRUST))
        self.last_setpoint = now

    def stream(self, seconds: float) -> None:
        """Send level attitude setpoints at thrust HOVER_THRUST every SETPOINT_PERIOD_S for ``seconds`` (while
        pumping)."""
        self._stream_until = time.monotonic() + seconds
        self._next_setpoint = 0.0

    def stop_stream(self) -> None:
        self._stream_until = -math.inf

    def command(self, label: str, command: int, *params: float) -> int:
        """COMMAND_LONG (param1..7, NaN-padded) and its final ACK (-1 if none within ACK_TIMEOUT_S)."""
        assert self.sysid is not None
        p = list(params) + [math.nan] * (7 - len(params))
        self._ack.pop(command, None)
        self.trace.events[label] = time.monotonic()
        self.send(self.mav.command_long_encode(self.sysid, 1, command, 0, *p))
        self.pump(ACK_TIMEOUT_S, lambda: command in self._ack)
        result = self._ack.get(command, -1)
        self.trace.acks[label] = result
        return result

    def set_mode(self, label: str, main: int, sub: int = 0) -> int:
        return self.command(label, mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            main, sub)

    def wait(self, what: str, ok: Callable[[], bool], timeout_s: float = STEP_TIMEOUT_S) -> float:
        if not self.pump(timeout_s, ok):
            raise TimeoutError(f"{self.trace.label}: {what} not within {timeout_s} s (mode {self.mode}, "
                               f"armed {self.armed}, z {self.z_m:.2f})")
        t = time.monotonic()
        self.trace.events[what] = t
        return t


def fly(endpoint: Endpoint, label: str) -> Trace:
    """The scripted flight (module docstring) against the autopilot at ``endpoint``; its trace."""
    trace = Trace(label)
    p = Pilot(endpoint, trace)
    try:
        p.wait("connected", lambda: p.sysid is not None and p.mode != "", CONNECT_TIMEOUT_S)
        p.pump(1.0)
        p.counting = True
        t0 = time.monotonic()
        p.pump(RATE_WINDOW_S)
        trace.window_s = time.monotonic() - t0
        p.counting = False
        z_ground = p.z_m
        # The true vertical profile for the landing figures (after the rate window: it is not counted).
        p.command("HIL_STATE_QUATERNION at 50 Hz", mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                  mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 20_000.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        trace.events["z_ground"] = z_ground
        for _ in range(10):  # PX4 may still refuse for a moment after "Ready for takeoff"
            if p.command("arm", mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mavlink2.MAV_RESULT_ACCEPTED:
                break
            p.pump(1.0)
        p.command("takeoff", mavlink2.MAV_CMD_NAV_TAKEOFF, 0.0)
        p.wait("climb started", lambda: z_ground - p.z_m > 0.2)
        p.wait("95 % height", lambda: z_ground - p.z_m > 0.95 * PARAMS["MIS_TAKEOFF_ALT"])
        p.wait("hold after takeoff", lambda: p.mode == "HOLD")
        p.pump(HOLD_S)
        trace.events["hold end"] = time.monotonic()
        # Offboard with a stale stream: a short burst, silence, then the request.
        p.stream(STALE_BURST_S)
        p.pump(STALE_BURST_S)
        p.pump(STALE_GAP_S)
        p.set_mode("offboard stale", MAIN_OFFBOARD)
        p.pump(1.5)
        trace.events["mode after stale offboard"] = time.monotonic()
        p.command("disarm in the air", mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
        p.set_mode("position without RC", MAIN_POSCTL)
        p.pump(1.5)
        trace.events["mode after position"] = time.monotonic()
        # Attitude offboard for OFFBOARD_S from the request, then the stream stops.
        p.stream(1e9)
        p.pump(0.5)
        p.set_mode("offboard", MAIN_OFFBOARD)
        t_on = time.monotonic()  # both switch when they ACK; the heartbeat shows it up to 1 s later
        p.wait("offboard seen", lambda: p.mode == "OFFBOARD", 5.0)
        p.pump(max(0.0, t_on + OFFBOARD_S - time.monotonic()))
        trace.events["offboard end"] = time.monotonic()
        # The cut falls half-way between two heartbeats, so that a switch COM_OF_LOSS_T + 0…0.1 s later is
        # seen at the same heartbeat on both sides (right after one, PX4's came 50 ms after the next one).
        hb = p.last_heartbeat
        p.pump(1.5, lambda: p.last_heartbeat > hb)
        p.pump(CUT_PHASE_S)
        p.stop_stream()
        trace.events["last setpoint"] = p.last_setpoint
        p.wait("land seen", lambda: p.mode == "LAND", 10.0)
        p.wait("on ground", lambda: p.landed_state == ON_GROUND, 60.0)
        p.wait("disarmed", lambda: not p.armed, 20.0)
        p.pump(1.0)
    finally:
        p.close()
    return trace


# ---------------------------------------------------------------------- the mock side
@contextmanager
def run_mock(seed: int = 1) -> Iterator[int]:
    """The mock (default scenario, ground spawn, 1×, fidelity px4, PARAMS) in a thread of its own on an
    OS-chosen loopback port; yields the port, stops the mock on exit."""
    from sitl_mock.cli import default_scenario
    from sitl_mock.runtime import MockRuntime

    loop = asyncio.new_event_loop()
    started = threading.Event()
    box: dict[str, Any] = {}

    async def main() -> None:
        async with MockRuntime(default_scenario(), links=["udpin://127.0.0.1:0"], speed=1.0, fidelity="px4",
                               param_overrides=dict(PARAMS), seed=seed) as mock:
            box["port"] = mock.port
            box["stop"] = asyncio.Event()
            started.set()
            await box["stop"].wait()

    def runner() -> None:
        try:
            loop.run_until_complete(main())
        except BaseException as e:
            box["error"] = e
            started.set()

    thread = threading.Thread(target=runner, name="sitl-mock", daemon=True)
    thread.start()
    if not started.wait(20.0) or "error" in box:
        raise RuntimeError(f"the mock did not start: {box.get('error')}")
    try:
        yield int(box["port"])
    finally:
        loop.call_soon_threadsafe(box["stop"].set)
        thread.join(10.0)
        loop.close()


# ---------------------------------------------------------------------- figures
def abs_tolerance_s(name: str) -> float | None:
    """The absolute bound (s) of a row judged by one (ROW_ABS_TOLERANCE_S), else None."""
    return next((v for k, v in ROW_ABS_TOLERANCE_S.items() if name.startswith(k)), None)


def tolerance(name: str) -> float:
    """The relative bound of a judged row: a known difference's, PX4's own spread, or TOLERANCE."""
    for prefix, (_, bound) in KNOWN_DIFFERENCES.items():
        if name.startswith(prefix):
            return bound
    return next((v for k, v in ROW_TOLERANCE.items() if name.startswith(k)), TOLERANCE)


@dataclass(frozen=True)
class Row:
    """One compared item: ``kind`` "equal" (must match), "rel" (within ``tolerance(name)``), "known" (a
    documented difference, within its bound), "info" (not judged)."""

    name: str
    px4: Any
    mock: Any
    kind: str

    @property
    def ok(self) -> bool:
        if self.kind == "equal":
            return bool(self.px4 == self.mock)
        if self.kind in ("rel", "known"):
            if not isinstance(self.px4, float) or not isinstance(self.mock, float):
                return False
            if math.isnan(self.px4) or math.isnan(self.mock):
                return False
            abs_bound = abs_tolerance_s(self.name)
            if abs_bound is not None:
                return abs(self.mock - self.px4) <= abs_bound
            bound = tolerance(self.name)
            return abs(self.mock - self.px4) <= bound * abs(self.px4)
        return True


def _since(tr: Trace, a: str, b: str) -> float:
    return tr.events[b] - tr.events[a] if a in tr.events and b in tr.events else math.nan


def _landing(tr: Trace) -> tuple[list[tuple[float, float, float]], float]:
    """The true (HIL_STATE_QUATERNION) samples from the Land on, and the resting altitude at the end (m)."""
    t_land = tr.events.get("land seen", math.inf)
    after = [s for s in tr.truth if s[0] >= t_land]
    return after, (after[-1][1] if after else math.nan)


def touchdown_s(tr: Trace) -> float:
    """Touchdown in truth: the first sample of the Land within TOUCH_M of the final resting altitude after
    which the altitude stays there for TOUCH_HOLD_S."""
    after, rest = _landing(tr)
    for i, (t, _alt, _) in enumerate(after):
        window = [s for s in after[i:] if s[0] <= t + TOUCH_HOLD_S]
        if window[-1][0] >= t + 0.9 * TOUCH_HOLD_S and all(abs(s[1] - rest) < TOUCH_M for s in window):
            return t
    return math.nan


TOUCH_M, TOUCH_HOLD_S = 0.05, 0.5


def descent_speed(tr: Trace, lo_m: float, hi_m: float) -> float:
    """Median true descent rate (m/s) in the Land between lo_m and hi_m above the final rest."""
    after, rest = _landing(tr)
    v = [vz for _, alt, vz in after if lo_m <= alt - rest <= hi_m]
    return statistics.median(v) if v else math.nan


def _alt_at(tr: Trace, t0: float) -> float:
    """The true altitude (m AMSL) of the first HIL_STATE_QUATERNION at or after ``t0``."""
    return next((alt for t, alt, _ in tr.truth if t >= t0), math.nan)


def _text_after(tr: Trace, prefix: str, t0: float) -> float:
    return next((t for t, text in tr.texts if t > t0 and text.startswith(prefix)), math.nan)


def figures(tr: Trace) -> dict[str, Any]:
    """The compared figures of one trace (name -> value)."""
    f: dict[str, Any] = {}
    arm = tr.events.get("arm", math.nan)
    f["mode sequence from arming"] = " > ".join(
        f"{m}{'' if a else ' (disarmed)'}" for t, m, a in tr.modes if t >= arm - 0.01)
    for label, result in tr.acks.items():
        f[f"ACK {label}"] = mavlink2.enums["MAV_RESULT"][result].name if result >= 0 else "none"
    f["mode after stale offboard request"] = tr.mode_at(tr.events.get("mode after stale offboard", 0.0))
    f["mode after Position request"] = tr.mode_at(tr.events.get("mode after position", 0.0))
    f["takeoff: climb starts, s after takeoff command"] = _since(tr, "takeoff", "climb started")
    f["takeoff: 95 % of 5 m, s after takeoff command"] = _since(tr, "takeoff", "95 % height")
    t_tko = tr.events.get("takeoff", math.nan)
    rest = next((alt for t, alt, _ in tr.truth if t >= t_tko), math.nan)
    t_up = next((t for t, alt, _ in tr.truth if t >= t_tko and alt - rest > 0.2), math.nan)
    t_95 = next((t for t, alt, _ in tr.truth if t >= t_tko and alt - rest > 0.95 * PARAMS["MIS_TAKEOFF_ALT"]),
                math.nan)
    f["takeoff (truth): climb starts, s after takeoff command"] = t_up - t_tko
    f["takeoff (truth): 95 % of 5 m, s after takeoff command"] = t_95 - t_tko
    t_end = tr.events.get("hold end", math.nan)
    f["takeoff (truth): highest before the end of Hold (m above the ground)"] = max(
        (alt for t, alt, _ in tr.truth if t_tko <= t <= t_end), default=math.nan) - rest
    f["takeoff: Hold seen, s after takeoff command"] = _since(tr, "takeoff", "hold after takeoff")
    f["offboard: Offboard seen, s after the request"] = _since(tr, "offboard", "offboard seen")
    f[f"offboard (truth): climb in {OFFBOARD_S:.0f} s at thrust {HOVER_THRUST} from the ACK (m)"] = (
        _alt_at(tr, tr.events.get("offboard end", math.nan)) - _alt_at(tr, tr.events.get("offboard", math.nan)))
    cut = tr.events.get("last setpoint", math.nan)
    f["offboard loss: last setpoint -> 'Failsafe activated' text (s)"] = _text_after(tr, "Failsafe", cut) - cut
    f["offboard loss: last setpoint -> Land seen (s)"] = _since(tr, "last setpoint", "land seen")
    f["land: descent 1.5-4 m up (m/s)"] = descent_speed(tr, 1.5, 4.0)
    f["land: descent 0.25-0.5 m up (m/s)"] = descent_speed(tr, 0.25, 0.5)
    td = touchdown_s(tr)
    f["land: touchdown -> ON_GROUND (s)"] = tr.events.get("on ground", math.nan) - td
    f["land: touchdown -> disarmed seen (s)"] = tr.events.get("disarmed", math.nan) - td
    f["land: ON_GROUND -> disarmed seen (s)"] = _since(tr, "on ground", "disarmed")
    return f


REL_FIGURES = ("takeoff (truth): climb starts", "takeoff (truth): 95 %",
               "takeoff: climb starts", "takeoff: 95 %", "takeoff: Hold seen", "offboard loss",
               "land: descent 1.5-4", "land: descent 0.25", "land: touchdown -> disarmed",
               "land: touchdown -> ON_GROUND", "offboard (truth): climb")


def rates(tr: Trace) -> dict[str, float]:
    """Messages per second by type over the rate window."""
    return {k: v / tr.window_s for k, v in tr.counts.items()} if tr.window_s > 0 else {}


def compare(px4: Trace, mock: Trace) -> list[Row]:
    """Item-by-item rows (module docstring)."""
    fp, fm = figures(px4), figures(mock)
    rows: list[Row] = []
    for name in dict.fromkeys([*fp, *fm]):
        a, b = fp.get(name, "missing"), fm.get(name, "missing")
        if isinstance(a, float) or isinstance(b, float):
            kind = "rel" if name.startswith(REL_FIGURES) else "info"
            if kind == "rel" and name.startswith(tuple(KNOWN_DIFFERENCES)):
                kind = "known"
        else:
            kind = "equal"
        rows.append(Row(name, a, b, kind))
    rp, rm = rates(px4), rates(mock)
    for name in sorted(set(rp) | set(rm) | set(KEY_MESSAGES)):
        kind = "rel" if name in KEY_MESSAGES else "info"
        rows.append(Row(f"rate {name} (Hz)", rp.get(name, 0.0), rm.get(name, 0.0), kind))
    only_px4 = sorted(px4.all_types - mock.all_types)
    only_mock = sorted(mock.all_types - px4.all_types)
    rows.append(Row("message types seen in the whole run", len(px4.all_types), len(mock.all_types), "info"))
    rows.append(Row("types only PX4 sent", ", ".join(only_px4) or "-", "", "info"))
    rows.append(Row("types only the mock sent", "", ", ".join(only_mock) or "-", "info"))
    return rows


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.3g}" if abs(v) < 100 else f"{v:.0f}"
    return str(v)


def table(rows: list[Row]) -> str:
    """The side-by-side table, Markdown."""
    out = ["| item | PX4 SITL | mock (px4) | check |", "| --- | --- | --- | --- |"]
    for r in rows:
        abs_bound = abs_tolerance_s(r.name)
        rel = f"±{tolerance(r.name):.0%}" if abs_bound is None else f"±{abs_bound:g} s"
        check = {"equal": "same", "rel": rel, "known": f"known, {rel}", "info": "-"}[r.kind]
        if r.kind != "info":
            check += " ok" if r.ok else " **DIFFERS**"
        out.append(f"| {r.name} | {_fmt(r.px4)} | {_fmt(r.mock)} | {check} |")
    return "\n".join(out)


def trace_json(tr: Trace) -> dict[str, Any]:
    """A trace as a JSON-ready dict (to keep beside a failed run: the landed-state changes, the true and the
    estimated vertical profiles, the texts and the script's events)."""
    d = asdict(tr)
    d["counts"], d["all_types"] = dict(tr.counts), sorted(tr.all_types)
    d["touchdown_s"] = touchdown_s(tr)
    return d
