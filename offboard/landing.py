"""The visual landing task: from a vehicle hovering in the air to a vehicle disarmed on the pad.

``visual_landing(link, frames, config, pad)``:
1. preconditions — telemetry fresh, armed, in the air, camera frames arriving — else ``refused``;
2. reads MPC_THR_HOVER (the hover-thrust seed) and sets COM_OBL_RC_ACT to the configured offboard-loss action
   (PX4's default 0 would fall back to Position, which a vision-only vehicle may not have);
3. pre-streams a level hover setpoint, asks for OFFBOARD and confirms it by the heartbeat (PX4 ACKs OFFBOARD
   with a stale stream and stays in Hold; its 1 Hz heartbeat shows a change up to 1 s later);
4. per frame: attitude history and IMU from telemetry → ``Pipeline`` (estimator, law, touchdown, setpoint) →
   the setpoint stream; the watchdog is kicked; a status line and a per-tick log are written;
5. on contact the pipeline cuts the thrust, the autopilot's land detector declares the landing and disarms.

Every way out ends in a defined, logged, safe state (``Outcome``), never a hang:
- ``landed``: touched down and disarmed;
- ``gave_up``: the target never found (``timeouts.acquire_s``) or lost (``timeouts.lost_s``) — counted
  while the law is not climbing or searching for it (both bounded by the law preset: ``acquire_climb_s``,
  ``search_s``), so the client gives up when the law's own search is over or at the timeout, whichever is
  later —, or the landing took longer than ``timeouts.landing_s``, or no disarm after the cut → the failsafe
  action (Land or Hold, ``failsafe_action``);
- ``stale``: no frame for ``timeouts.frames_s`` or no attitude for ``timeouts.telemetry_s`` → failsafe action;
- ``takeover``: the mode left OFFBOARD by someone else's hand (pilot, ground station, PX4's own failsafe) →
  the client stops commanding at once and never switches back;
- ``watchdog``: the control loop was silent for ``timeouts.watchdog_s`` → the watchdog thread switched to the
  failsafe action through MAVSDK's blocking API, whatever the asyncio loop was doing;
- ``refused``: a precondition failed, or OFFBOARD was not confirmed → the stream stops (failsafe action if
  OFFBOARD was asked for);
- ``interrupted`` (Ctrl-C, task cancelled) and ``error`` (anything unexpected) → failsafe action.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import StrEnum
from pathlib import Path
from typing import Any

from offboard.camera_io import Frame, FrameSource, UdpFrameSource
from offboard.client_config import ClientConfig, FailsafeAction
from offboard.clock import ClockMap
from offboard.drag import DragConfig
from offboard.flightlog import FlightLogWriter, tick_record
from offboard.hover import HoverThrustEstimator
from offboard.law import LawMode
from offboard.link import AttitudeSample, CommandError, ImuSample, Link, LinkError
from offboard.pipeline import HoverEstimator, Phase, Pipeline, PipelineConfig, Tick, level_setpoint
from offboard.setpoint import SetpointError, euler_deg
from offboard.stream import SetpointRefusedError, SetpointStream, Watchdog
from offboard.vision.estimator import Estimator, EstimatorConfig

log = logging.getLogger(__name__)

PRESTREAM_S = 0.3  # level hover setpoints streamed before OFFBOARD is asked for
STATUS_PERIOD_S = 0.5
DISARM_POLL_S = 0.05
FRAME_WAIT_SLICE_S = 0.05  # the watchdog is kicked at least this often while waiting for a frame
HANG_MARGIN_S = 10.0  # beyond timeouts.landing_s + disarm_s the whole landing is cut short (a net, not a plan)


class Outcome(StrEnum):
    """How a visual landing ended (see the module doc)."""

    LANDED = "landed"
    GAVE_UP = "gave_up"
    STALE = "stale"
    TAKEOVER = "takeover"
    WATCHDOG = "watchdog"
    REFUSED = "refused"
    INTERRUPTED = "interrupted"
    ERROR = "error"


@dataclass(frozen=True)
class LandingReport:
    """What the client saw of one visual landing (the truth is the autopilot's side: the mock's report)."""

    outcome: Outcome
    detail: str
    pad: int
    duration_s: float = 0.0
    frames: int = 0
    setpoints_sent: int = 0
    setpoints_refused: int = 0
    setpoint_rate_hz: float = 0.0
    max_setpoint_gap_s: float = 0.0
    hover_thrust_seed: float = math.nan
    hover_thrust_final: float = math.nan
    final_mode: str = ""
    failsafe: str = ""  # the failsafe action taken and its result, if any
    latency_ms_median: float = math.nan  # frame complete on the host → its setpoint sent to the autopilot
    latency_ms_p99: float = math.nan
    # After a takeover: host seconds from the heartbeat that showed the new mode to our last setpoint (≤ 0:
    # none was sent after it).
    last_setpoint_after_takeover_s: float = math.nan
    latencies_ms: tuple[float, ...] = field(default=(), repr=False)  # per frame, for benchmarks (not in as_dict)

    @property
    def ok(self) -> bool:
        """True for a landing that touched down and disarmed."""
        return self.outcome is Outcome.LANDED

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "latencies_ms"}
        d["outcome"] = self.outcome.value
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


@dataclass(frozen=True)
class TickInfo:
    """What the landing task adds to a pipeline tick for the log: host times and latencies (ms)."""

    wall_time_s: float
    flight_mode: str
    frame_latency_ms: float  # frame complete on the host → setpoint handed to the stream
    frame_age_ms: float  # autopilot's now (from telemetry) − the frame's stamp


TickSink = Callable[[Tick, TickInfo], None]


class _StopError(Exception):
    """Internal: leave the control loop with an outcome."""

    def __init__(self, outcome: Outcome, detail: str) -> None:
        super().__init__(detail)
        self.outcome, self.detail = outcome, detail


@dataclass
class _State:
    frames: int = 0
    offboard_asked: bool = False
    offboard_confirmed: bool = False
    takeover_mode: str | None = None
    takeover_seen_s: float = math.nan
    first_target_s: float | None = None
    target_lost_since_s: float | None = None


def make_estimator(config: ClientConfig, pad: int) -> Estimator:
    """The vision estimator for the configuration's camera, looking for pad ``pad``."""
    base = EstimatorConfig()
    return Estimator(config.camera, replace(base, target=config.pad(pad).target(base.target)))


async def _failsafe(link: Link, action: FailsafeAction) -> str:
    try:
        if action is FailsafeAction.LAND:
            await link.land()
        else:
            await link.hold()
    except LinkError as exc:
        log.error("failsafe %s failed: %s", action.value, exc)
        return f"{action.value}: {exc}"
    log.warning("failsafe: switched to %s", action.value)
    return f"{action.value}: ok"


async def visual_landing(link: Link, frames: FrameSource, config: ClientConfig, pad: int = 1,
                         make_hover: Callable[[float], HoverEstimator] | None = None,
                         on_tick: TickSink | None = None, status: Callable[[str], None] | None = None,
                         block_hook: Callable[[Tick], None] | None = None,
                         log_path: Path | None = None) -> LandingReport:
    """Land on pad ``pad`` (1-based, configs/client.yaml ``pads``). Never raises for a flight outcome: the
    report says how it ended. ``make_hover(seed)`` builds the hover-thrust estimator (None: offboard/hover.py's
    when the configuration's ``hover_estimation`` is on, else the seed is used throughout); ``log_path``:
    write the per-tick flight log there (offboard/flightlog.py); ``block_hook`` is a test hook called on each
    tick inside the control loop."""
    t = config.timeouts
    clock = link.clock
    started = clock()
    st = _State()
    tel = link.telemetry
    fail = config.failsafe_action

    def report(outcome: Outcome, detail: str, stream: SetpointStream | None = None,
               pipeline: Pipeline | None = None, seed: float = math.nan, failsafe: str = "") -> LandingReport:
        s = stream.stats if stream is not None else None
        lat = sorted(1e3 * x for x in stream.latencies_s) if stream is not None else []
        p99 = lat[min(len(lat) - 1, math.ceil(0.99 * len(lat)) - 1)] if lat else math.nan
        rep = LandingReport(outcome, detail, pad, clock() - started, st.frames,
                            s.sent if s else 0, s.refused if s else 0, s.rate_hz if s else 0.0,
                            s.max_gap_s if s else 0.0, seed,
                            pipeline.hover_thrust if pipeline is not None else math.nan, tel.flight_mode, failsafe,
                            statistics.median(lat) if lat else math.nan, p99,
                            (s.last_send_s or math.nan) - st.takeover_seen_s if s else math.nan, tuple(lat))
        log.info("visual landing on pad %d: %s (%s)", pad, outcome.value, detail)
        return rep

    # 1. Preconditions.
    try:
        config.pad(pad)
    except ValueError as exc:
        return report(Outcome.REFUSED, str(exc))
    now = clock()
    if tel.age_s("attitude", now) > t.telemetry_s:
        return report(Outcome.REFUSED, f"no attitude telemetry in the last {t.telemetry_s:g} s")
    if tel.armed is not True:
        return report(Outcome.REFUSED, "the vehicle is not armed")
    if tel.landed_state != "IN_AIR":
        return report(Outcome.REFUSED, f"the vehicle is not in the air (landed state {tel.landed_state})")
    first = await frames.read(t.frames_s)
    if first is None:
        return report(Outcome.REFUSED, f"no camera frame within {t.frames_s:g} s")

    # 2. Parameters.
    try:
        seed = await link.param_float("MPC_THR_HOVER")
        await link.set_param_int("COM_OBL_RC_ACT", config.offboard_loss_action)
    except CommandError as exc:
        return report(Outcome.REFUSED, f"parameters: {exc}")
    att = tel.attitude
    assert att is not None
    yaw_deg = euler_deg(att.q_wxyz)[2]
    try:
        if make_hover is None and config.hover_estimation:
            make_hover = HoverThrustEstimator
        drag = DragConfig(vertical_ratio=config.drag_vertical_ratio) if config.drag_vertical_ratio > 0.0 else None
        pipeline = Pipeline(PipelineConfig(config.law, seed, yaw_deg, drag=drag), make_estimator(config, pad),
                            make_hover(seed) if make_hover is not None else None)
    except ValueError as exc:
        return report(Outcome.REFUSED, f"MPC_THR_HOVER = {seed:g} does not fit the law's thrust limits: {exc}")

    clock_map = ClockMap()
    autopilot_stamped = isinstance(frames, UdpFrameSource)

    def on_attitude(s: AttitudeSample) -> None:
        pipeline.add_attitude(s.time_s, s.q_wxyz, s.rate_body_rad_s)
        clock_map.add(s.time_s, s.arrival_s)

    def on_imu(s: ImuSample) -> None:
        q = pipeline.history.at(s.time_s) or (tel.attitude.q_wxyz if tel.attitude else None)
        if q is not None:
            pipeline.add_imu(s.time_s, s.accel_body_frd_m_s2, q)

    stream = SetpointStream(link.set_attitude, config.setpoint_rate_hz, config.law.max_tilt_deg, clock)

    def on_mode(mode: str) -> None:
        # Called from the telemetry pump the moment the heartbeat shows a new mode.
        if st.offboard_confirmed and mode != "OFFBOARD" and st.takeover_mode is None:
            st.takeover_mode = mode
            st.takeover_seen_s = clock()
            stream.halt()  # stop commanding now, not at the next frame

    removers = [link.on_attitude(on_attitude), link.on_imu(on_imu), link.on_mode(on_mode)]
    flight_log = FlightLogWriter(log_path) if log_path is not None else None
    hover = pipeline.hover if isinstance(pipeline.hover, HoverThrustEstimator) else None
    watchdog = Watchdog(t.watchdog_s, lambda reason: log.error("watchdog: %s → %s",
                                                                reason, link.exit_offboard_blocking(fail.value)),
                        clock)

    # 3. Pre-stream, OFFBOARD, confirmation by the heartbeat.
    failsafe_note = ""
    try:
        async with asyncio.timeout(t.landing_s + t.disarm_s + HANG_MARGIN_S):
            stream.set(level_setpoint(yaw_deg, seed))
            stream.start()
            await asyncio.sleep(PRESTREAM_S)
            st.offboard_asked = True
            await link.start_offboard()
            watchdog.start()
            mode_deadline = clock() + t.mode_confirm_s
            last_status = 0.0
            # The precondition frame waited through the parameter reads and the pre-stream: start on a fresh one.
            frame: Frame | None = await _next_frame(frames, t.frames_s, watchdog)
            while True:
                watchdog.kick("the checks of a frame")
                if frame is None:
                    raise _StopError(Outcome.STALE, f"no camera frame for {t.frames_s:g} s")
                now = clock()
                if watchdog.fired:
                    raise _StopError(Outcome.WATCHDOG, watchdog.fired_reason or "watchdog")
                if st.takeover_mode is not None:
                    raise _StopError(Outcome.TAKEOVER, f"flight mode changed to {st.takeover_mode} by someone else")
                if not st.offboard_confirmed:
                    if tel.flight_mode == "OFFBOARD":
                        st.offboard_confirmed = True
                        log.info("OFFBOARD confirmed by the heartbeat %.2f s after the request",
                                 t.mode_confirm_s - (mode_deadline - now))
                    elif now > mode_deadline:
                        raise _StopError(Outcome.REFUSED, f"OFFBOARD not confirmed by the heartbeat within "
                                                     f"{t.mode_confirm_s:g} s (mode {tel.flight_mode})")
                if tel.age_s("attitude", now) > t.telemetry_s:
                    raise _StopError(Outcome.STALE, f"no attitude telemetry for {tel.age_s('attitude', now):.2f} s")
                if now - started > t.landing_s:
                    raise _StopError(Outcome.GAVE_UP, f"not landed within {t.landing_s:g} s")
                # 4. One frame through the pipeline.
                frame_time = frame.timestamp_s if autopilot_stamped else clock_map.to_autopilot(frame.arrival_s)
                if frame_time is not None:
                    watchdog.kick("the pipeline")
                    tick = pipeline.on_frame(frame.pixels, frame_time)
                    stream.set(tick.setpoint, frame.arrival_s)
                    handed = clock()
                    st.frames += 1
                    latency_ms = (handed - frame.arrival_s) * 1e3 if math.isfinite(frame.arrival_s) else math.nan
                    ap_now = clock_map.to_autopilot(handed)
                    age_ms = (ap_now - frame_time) * 1e3 if ap_now is not None else math.nan
                    watchdog.kick("the log and the status")
                    info = TickInfo(time.time(), tel.flight_mode, latency_ms, age_ms)
                    if flight_log is not None:
                        flight_log.write(tick_record(tick, info.wall_time_s, latency_ms, age_ms, hover, pipeline.drag))
                    if on_tick is not None:
                        on_tick(tick, info)
                    _watch_target(st, tick, t.acquire_s, t.lost_s)
                    if block_hook is not None:
                        block_hook(tick)
                    if status is not None and handed - last_status >= STATUS_PERIOD_S:
                        last_status = handed
                        status(_status_line(tel.flight_mode, tick, st.frames / max(1e-9, handed - started),
                                            tel.age_s("attitude", handed)))
                    if tick.phase is Phase.LANDED:
                        break
                frame = await _next_frame(frames, t.frames_s, watchdog)
            # 5. Thrust is cut: wait for the autopilot's land detector to disarm.
            deadline = clock() + t.disarm_s
            while tel.armed is not False:
                watchdog.kick("waiting for the disarm")
                if st.takeover_mode is not None:
                    raise _StopError(Outcome.TAKEOVER, f"mode changed to {st.takeover_mode} after the thrust cut")
                if clock() > deadline:
                    raise _StopError(Outcome.GAVE_UP, f"still armed {t.disarm_s:g} s after the thrust cut")
                await asyncio.sleep(DISARM_POLL_S)
            await stream.stop()
            return report(Outcome.LANDED, "touched down and disarmed", stream, pipeline, seed)
    except _StopError as stop:
        await stream.stop()
        watchdog.stop()
        if stop.outcome not in (Outcome.TAKEOVER, Outcome.WATCHDOG) and st.offboard_asked:
            failsafe_note = await _failsafe(link, fail)
        return report(stop.outcome, stop.detail, stream, pipeline, seed, failsafe_note)
    except (SetpointRefusedError, SetpointError) as exc:
        await stream.stop()
        watchdog.stop()
        failsafe_note = await _failsafe(link, fail)
        return report(Outcome.ERROR, f"setpoint refused: {exc}", stream, pipeline, seed, failsafe_note)
    except LinkError as exc:
        await stream.stop()
        watchdog.stop()
        failsafe_note = await _failsafe(link, fail) if st.offboard_asked else ""
        return report(Outcome.ERROR, f"link: {exc}", stream, pipeline, seed, failsafe_note)
    except TimeoutError:
        # Every wait inside is bounded; this is the net under them: an await that never returned.
        await stream.stop()
        watchdog.stop()
        failsafe_note = await _failsafe(link, fail)
        limit = t.landing_s + t.disarm_s + HANG_MARGIN_S
        return report(Outcome.ERROR, f"the landing task made no progress within {limit:g} s", stream, pipeline,
                      seed, failsafe_note)
    except asyncio.CancelledError:
        await stream.stop()
        watchdog.stop()
        with contextlib.suppress(Exception):
            await asyncio.shield(_failsafe(link, fail))
        log.warning("visual landing interrupted: %s", fail.value)
        raise
    finally:
        watchdog.stop()
        await stream.stop()
        for remove in removers:
            remove()
        if flight_log is not None:
            flight_log.close()


async def _next_frame(frames: FrameSource, timeout_s: float, watchdog: Watchdog) -> Frame | None:
    """The next frame within ``timeout_s``, kicking the watchdog while waiting: a loop that waits for frames
    is alive (the frame timeout handles a stalled camera); only a loop that cannot run lets the watchdog fire."""
    deadline = time.monotonic() + timeout_s
    while True:
        watchdog.kick("waiting for a frame")
        left = deadline - time.monotonic()
        if left <= 0.0:
            return None
        frame = await frames.read(min(left, FRAME_WAIT_SLICE_S))
        if frame is not None:
            return frames.newest(frame) if isinstance(frames, UdpFrameSource) else frame


def _watch_target(st: _State, tick: Tick, acquire_s: float, lost_s: float) -> None:
    m = tick.measurements
    if m.target_bearing_ned is not None:
        if st.first_target_s is None:
            st.first_target_s = m.time_s
        st.target_lost_since_s = None
        return
    if tick.phase is not Phase.FLY:
        return
    if st.target_lost_since_s is None:
        st.target_lost_since_s = m.time_s
    if tick.law is not None and tick.law.mode in (LawMode.ACQUIRE, LawMode.SEARCH):
        return  # the law is still looking for the pad (its climb and its search are bounded): no give-up yet
    if st.first_target_s is None:
        if m.time_s - st.target_lost_since_s > acquire_s:
            raise _StopError(Outcome.GAVE_UP, f"the pad was never seen in {m.time_s - st.target_lost_since_s:.0f} s "
                                              f"(acquire_s {acquire_s:g} s; the law no longer looking)")
        return
    if m.time_s - st.target_lost_since_s > lost_s:
        raise _StopError(Outcome.GAVE_UP, f"the pad was lost for {m.time_s - st.target_lost_since_s:.0f} s "
                                          f"(lost_s {lost_s:g} s; the law no longer looking)")


def _status_line(mode: str, tick: Tick, fps: float, attitude_age_s: float) -> str:
    law = tick.law.mode.value if tick.law is not None else "-"
    w = tick.measurements.w_ned_1_s
    wz = f"{w[2]:+.2f}" if w is not None else "  -  "
    b = tick.measurements.target_bearing_ned
    off = f"{math.degrees(math.acos(max(-1.0, min(1.0, b[2])))):4.1f}°" if b is not None else "  -  "
    link = "ok" if attitude_age_s < 0.2 else f"{attitude_age_s:.1f}s"
    return (f"t={tick.time_s:7.2f}s  {mode:<8} {tick.phase.value:<6} law={law:<7} pad {off}  w_z={wz}/s  "
            f"thrust={tick.setpoint.thrust:.2f} hover={tick.hover_thrust:.3f}  {fps:4.1f} fps  link {link}")
