"""The deterministic lockstep simulator: one scenario flown by the law on the full vehicle model.

Time advances in physics steps (``physics_rate_hz``, 250 Hz default, PX4 SIH's rate); measurements are taken
at ``measurement_rate_hz`` and the controller runs at ``control_rate_hz`` (50 Hz default) on the latest
measurement, its setpoint held between runs (zero-order hold, as a real offboard stream). The same law,
setpoint conversion and vehicle model as the MAVLink loop; only the clock is simulated. A flight ends
landed, collided, diverged or timed out (sitl_mock.result.LandingMonitor decides).

With ``imu_rate_hz`` the simulated accelerometer (sitl_mock.sensors, its own random stream) feeds the
pipeline's ``add_imu`` at that rate, and with ``estimate_hover`` the pipeline learns the hover thrust from it
(offboard/hover.py), seeded with the believed one; both are off by default, so that the flights of the
tables measured before them stay bit for bit the same.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol, cast

from offboard.config import LawConfig, with_gain_overrides
from offboard.drag import DragConfig
from offboard.flightlog import FlightLogWriter, tick_record
from offboard.hover import HoverConfig, HoverThrustEstimator
from offboard.law import LawMode
from offboard.measurements import Measurements
from offboard.pipeline import Phase, Pipeline, PipelineConfig, Tick
from offboard.setpoint import AttitudeSetpoint, SetpointError, compile_kernel
from offboard.sim.ideal import NormalStream
from offboard.vec import Vec3
from sitl_mock.config import ConfigError
from sitl_mock.jit import jit
from sitl_mock.result import EndReason, LandingMonitor, LandingResult
from sitl_mock.scenario import Scenario
from sitl_mock.sensors import accel_body_frd_m_s2, gyro_from_normals
from sitl_mock.vehicle import VehicleCommand, VehicleState, airborne_state, initial_state, step
from sitl_mock.vehicle_kernel import (
    CHECK,
    DIVERGENCE_CHECK_FRACTION,
    RAN,
    advance,
    flight_constants,
    load_state,
    obstacle_rows,
    state_fields,
    thrust_setpoint_n,
    work_array,
)


class MeasurementSource(Protocol):
    """Turns the vehicle's true state into what the client's sensors would report."""

    name: str

    def measure(self, state: VehicleState, gyro_body_rad_s: Vec3) -> Measurements:
        """Measurements at ``state.time_s``; the gyro sample is the one the IMU gives at that instant.

        A source with an attribute ``uses_gyro`` False declares that it ignores the sample: it is then given
        the true body rate and the gyro's noise is not drawn (its random stream is the gyro's alone, so
        nothing else changes).
        """
        ...


@dataclass(frozen=True)
class SimConfig:
    """Rates and bounds of a lockstep flight."""

    physics_rate_hz: float = 250.0
    control_rate_hz: float = 50.0
    measurement_rate_hz: float = 50.0
    divergence_margin_m: float = 50.0  # diverged once this much farther from the target than at the start
    record_every_s: float | None = 0.1  # trajectory sample period, None to record nothing
    # The hover thrust the controller believes (PX4's MPC_THR_HOVER); None: the vehicle's true one.
    assumed_hover_thrust: float | None = None
    # IMU samples (the accelerometer model, sitl_mock/sensors.py) fed to the pipeline; None: no IMU.
    imu_rate_hz: float | None = None
    # Learn the hover thrust in flight from the IMU (offboard/hover.py), seeded with the believed one.
    estimate_hover: bool = False
    hover_config: HoverConfig = field(default_factory=HoverConfig)
    # With estimate_hover: the drag filter that keeps drag out of the hover-thrust estimate (offboard/drag.py);
    # None: the estimator sees the raw specific force, drag included.
    drag_config: DragConfig | None = field(default_factory=DragConfig)
    # Write the client's per-tick flight log (offboard/flightlog.py) here; wall_time_s and frame_latency_ms
    # are NaN (no wall clock in lockstep), frame_age_ms is the control tick's time less the frame's.
    flight_log: Path | None = None


@dataclass(frozen=True)
class TrajectorySample:
    """One recorded instant: time (s), camera position (NED m), velocity (NED m/s), law mode."""

    time_s: float
    position_ned_m: Vec3
    velocity_ned_m_s: Vec3
    thrust: float
    mode: str


@dataclass(frozen=True)
class Flight:
    """A finished flight: its result and, if recorded, its trajectory."""

    result: LandingResult
    trajectory: tuple[TrajectorySample, ...] = field(default_factory=tuple)


SourceFactory = Callable[[Scenario], MeasurementSource]
INF = math.inf

# False: every physics step through ``step`` and ``observe`` (the reference the tests compare the kernel with).
FAST_PHYSICS = True
# The setpoint conversion's arithmetic compiled like the vehicle kernel, for every pipeline in this process
# (offboard/setpoint.py: compile_kernel; the same setpoints, in a fraction of the time).
SETPOINT_COMPILED = compile_kernel(jit)


def fly(scenario: Scenario, law: LawConfig, make_source: SourceFactory, config: SimConfig | None = None) -> Flight:
    """Fly one scenario to its end."""
    cfg = config or SimConfig()
    law = with_gain_overrides(law, scenario.gains, scenario.source)
    params = scenario.vehicle
    hover = params.hover_thrust if cfg.assumed_hover_thrust is None else cfg.assumed_hover_thrust
    source = make_source(scenario)
    start = scenario.start
    if cfg.estimate_hover and cfg.imu_rate_hz is None:
        raise ValueError("SimConfig.estimate_hover needs imu_rate_hz (the estimator learns from the IMU)")
    hover_estimator = HoverThrustEstimator(hover, cfg.hover_config) if cfg.estimate_hover else None
    try:
        # The same control path as the live client: law → touchdown detector → setpoint (offboard/pipeline.py).
        # A camera source brings its estimator and attitude history, so that they are the pipeline's too.
        pipeline = Pipeline(PipelineConfig(law, hover, start.yaw_deg, params.gravity_m_s2, drag=cfg.drag_config),
                            estimator=getattr(source, "estimator", None), hover=hover_estimator,
                            history=getattr(source, "history", None))
    except ValueError as exc:
        raise ConfigError(f"{scenario.source}: vehicle_params.hover_thrust: {hover} does not fit the law "
                          f"{law.name!r}'s thrust limits: {exc}") from None
    rng = NormalStream(scenario.noise.seed + 1)  # random.Random(seed + 1)'s normals, drawn in blocks
    imu_rng = random.Random(scenario.noise.seed + 2)  # its own stream: the gyro's draws stay as they were
    state = initial_state(params, start.position_ned_m, start.velocity_ned_m_s, math.radians(start.yaw_deg))
    dist0 = math.dist(start.position_ned_m, scenario.target_ned_m)
    monitor = LandingMonitor(scenario.name, scenario.target_ned_m, scenario.obstacles, params.radius_m,
                             dist0 + cfg.divergence_margin_m)
    dt = 1.0 / cfg.physics_rate_hz
    n_steps = math.ceil(scenario.time_limit_s * cfg.physics_rate_hz)
    # Steps between control runs / measurements / samples, rounded to whole physics steps.
    ctrl_every = max(1, round(cfg.physics_rate_hz / cfg.control_rate_hz))
    meas_every = max(1, round(cfg.physics_rate_hz / cfg.measurement_rate_hz))
    imu_every = None if cfg.imu_rate_hz is None else max(1, round(cfg.physics_rate_hz / cfg.imu_rate_hz))
    rec_every = None if cfg.record_every_s is None else max(1, round(cfg.record_every_s * cfg.physics_rate_hz))
    trajectory: list[TrajectorySample] = []
    latest: Measurements | None = None
    first_command = VehicleCommand(thrust=hover, attitude_q=state.attitude_q)
    command: VehicleCommand | None = first_command
    sp: AttitudeSetpoint | None = None
    result: LandingResult | None = None
    writer = FlightLogWriter(cfg.flight_log) if cfg.flight_log is not None else None
    # The loop runs ~1,100 times a flight: names bound once, the wind looked up only when it has gusts.
    measure, control, observe, step_fn = source.measure, pipeline.control, monitor.observe, step
    wind_model = scenario.wind
    steady_wind = wind_model.velocity_ned_m_s if wind_model.gust_amplitude_m_s == 0.0 else None
    diagnostics: Callable[[], Any] | None = ((lambda: getattr(source, "last_diagnostics", None))
                                            if writer is not None else None)
    # Physics between two events (measurement, control tick, IMU sample, trajectory sample) runs in the
    # vehicle kernel (sitl_mock/vehicle_kernel.py) when it can: several airborne steps in one call, with the
    # monitor's tests; ``step`` and ``observe`` take the steps it hands back (ground contact, a possible end).
    # The kernel keeps the state in its work array ``work``; ``state`` (the VehicleState) is built from it only
    # when something needs one (``fresh`` False: ``state`` is behind the work array; ``synced`` False: the work
    # array is behind ``state``), and a source that measures from the work array (the ideal one) needs none.
    everies = [e for e in (ctrl_every, meas_every, imu_every, rec_every) if e is not None]
    fast = FAST_PHYSICS
    consts = flight_constants(params, dt, wind_model, scenario.target_ned_m,
                              monitor.divergence_radius_m * DIVERGENCE_CHECK_FRACTION)
    obstacles = obstacle_rows(scenario.obstacles)
    thrust_sp_n, q_sp = thrust_setpoint_n(params, first_command.thrust), state.attitude_q
    max_thrust_n = params.max_thrust_n
    work = work_array()
    # kernel: the next steps go to the vehicle kernel (in the air); fresh: ``state`` is the current state
    # (else the work array holds a newer one); synced: the work array holds the current state.
    fresh, synced, kernel = True, False, fast and not state.on_ground
    measure_work = source.kernel_measure() if fast and hasattr(source, "kernel_measure") else None
    tick: Tick | None = None
    chunk = everies[0] if len(set(everies)) == 1 else None  # the usual case: every event at one rate
    take3 = rng.take
    uses_gyro = getattr(source, "uses_gyro", True)
    # The usual flight takes a short way through each tick: every event at one rate, the source measuring from
    # the work array, no IMU, log or trajectory (the general way's calls for that case, in the same order).
    lane = chunk is not None and measure_work is not None and imu_every is None and writer is None \
        and rec_every is None
    lane_measure, lane_chunk = cast("Callable[[Any], Measurements]", measure_work), cast(int, chunk)  # where lane
    # The short way needs no Tick but the last one's mode (for the trajectory's last sample): it asks for the
    # setpoint alone, and ``lane_ticked`` says that the pipeline's phase and law output are the last tick's.
    control_setpoint, lane_ticked = pipeline.control_setpoint, False
    pending = RAN  # not RAN: the status of a kernel call of the short way that the general way is to take
    # With numba, a source may take the physics and the next tick's measurement in one call (the ideal one
    # without obstacles: offboard/sim/ideal.py's advance_and_measure); ``next_m`` is that measurement.
    advance_measure = (source.kernel_advance_measure(consts, obstacles)
                       if lane and hasattr(source, "kernel_advance_measure") else None)
    next_m: Measurements | None = None
    i = 0
    while i < n_steps:
        if lane and synced:
            # The usual tick whole: measure, control, and the physics to the next tick in one kernel call.
            # (``synced``: the work array holds the state, so the vehicle is in the air and ``kernel`` is True.)
            latest = next_m if next_m is not None else lane_measure(work)
            try:
                sp = control_setpoint(latest)
            except SetpointError as exc:
                state, fresh = airborne_state(*state_fields(work)), True
                result = monitor.end_without_landing(state.time_s, EndReason.DIVERGED, f"setpoint: {exc}")
                break
            lane_ticked = True
            command = None
            thrust = sp.thrust
            thrust = thrust if thrust < 1.0 else 1.0
            thrust_sp_n, q_sp = (thrust if thrust > 0.0 else 0.0) * max_thrust_n, sp.q_wxyz
            next_event = i + lane_chunk
            next_event = next_event if next_event < n_steps else n_steps
            if advance_measure is not None:
                # the next tick's measurement only if there is a next tick (its normals drawn then only)
                status, taken, nearest, next_m = advance_measure(next_event - i, work, thrust_sp_n, q_sp,
                                                                 next_event < n_steps)
            else:
                status, taken, nearest = advance(next_event - i, work, thrust_sp_n, q_sp, consts, obstacles)
            if nearest != INF:
                monitor.note_clearance(nearest)
            if taken:
                i += taken
                fresh = False
            if status == RAN:
                continue  # i == next_event (and next_m, if any, measured there)
            # The kernel stopped short (a state to check, or the ground): the general way below takes it from here.
            pending = status
        else:
            if imu_every is not None and i % imu_every == 0:
                # The accelerometer at this instant (the thrust and drag of the step that led here), before the
                # control tick: the estimator pairs it with the setpoint that was acting.
                if not fresh:
                    state, fresh = airborne_state(*state_fields(work)), True
                wind = steady_wind if steady_wind is not None else wind_model.at(state.time_s)
                pipeline.add_imu(state.time_s, accel_body_frd_m_s2(params, state, imu_rng, wind), state.attitude_q)
            if i % meas_every == 0:
                if synced and measure_work is not None:
                    latest = measure_work(work)
                else:
                    if not fresh:
                        state, fresh = airborne_state(*state_fields(work)), True
                    if uses_gyro:
                        z0, z1, z2 = take3(3)
                        latest = measure(state, gyro_from_normals(params, state, z0, z1, z2))
                    else:
                        latest = measure(state, state.rate_body_rad_s)
            if i % ctrl_every == 0 and latest is not None:
                try:
                    tick = control(latest) if diagnostics is None else control(latest, diagnostics())
                except SetpointError as exc:
                    if not fresh:
                        state, fresh = airborne_state(*state_fields(work)), True
                    result = monitor.end_without_landing(state.time_s, EndReason.DIVERGED, f"setpoint: {exc}")
                    break
                lane_ticked = False
                if writer is not None:
                    if not fresh:
                        state, fresh = airborne_state(*state_fields(work)), True
                    writer.write(tick_record(tick, math.nan, math.nan, (state.time_s - latest.time_s) * 1e3,
                                             hover_estimator, pipeline.drag))
                sp = tick.setpoint
                command = None  # built when needed: ``step`` and the trajectory take it
                # thrust_setpoint_n, inline (max(0, min(1, thrust)), the same value)
                thrust = sp.thrust
                thrust = thrust if thrust < 1.0 else 1.0
                thrust_sp_n, q_sp = (thrust if thrust > 0.0 else 0.0) * max_thrust_n, sp.q_wxyz
            if rec_every is not None and i % rec_every == 0:
                if command is None and sp is not None:
                    command = VehicleCommand(thrust=sp.thrust, attitude_q=sp.q_wxyz)
                assert command is not None
                if not fresh:
                    state, fresh = airborne_state(*state_fields(work)), True
                trajectory.append(TrajectorySample(state.time_s, state.position_ned_m, state.velocity_ned_m_s,
                                                   command.thrust, _mode(tick).value))
            if chunk is not None:
                next_event = i + chunk
                next_event = next_event if next_event < n_steps else n_steps
            else:
                next_event = min(n_steps, min((i // e + 1) * e for e in everies))
        while i < next_event or pending != RAN:
            if kernel:
                if pending != RAN:
                    status, pending = pending, RAN  # the short way's kernel call, which stopped here
                else:
                    if not synced:
                        load_state(work, state.time_s, state.position_ned_m, state.velocity_ned_m_s,
                                   state.attitude_q, state.rate_body_rad_s, state.thrust_n)
                        synced = True
                    status, taken, nearest = advance(next_event - i, work, thrust_sp_n, q_sp, consts, obstacles)
                    if nearest != INF:
                        monitor.note_clearance(nearest)
                    if taken:
                        i += taken
                        fresh = False
                    if status == RAN:
                        continue
                if not fresh:
                    state, fresh = airborne_state(*state_fields(work)), True
                if status == CHECK:
                    result = observe(state, None)
                    if result is not None:
                        break
                    continue
                # NEEDS_STEP: the ground; ``step`` takes this one.
            if not fresh:
                state, fresh = airborne_state(*state_fields(work)), True
            wind = steady_wind if steady_wind is not None else wind_model.at(state.time_s)
            if command is None and sp is not None:
                command = VehicleCommand(thrust=sp.thrust, attitude_q=sp.q_wxyz)
            assert command is not None
            state, event = step_fn(params, state, command, dt, wind)
            synced, kernel = False, fast and not state.on_ground
            i += 1
            result = observe(state, event)
            if result is not None:
                break
        if result is not None:
            break
    if not fresh:
        state = airborne_state(*state_fields(work))
    if writer is not None:
        writer.close()
    if result is None:
        result = monitor.end_without_landing(state.time_s, EndReason.TIMED_OUT,
                                             f"still flying after {scenario.time_limit_s:g} s")
    thrust = command.thrust if command is not None else sp.thrust if sp is not None else hover
    last_mode = _pipeline_mode(pipeline) if lane_ticked else _mode(tick)
    trajectory.append(TrajectorySample(state.time_s, state.position_ned_m, state.velocity_ned_m_s, thrust,
                                       last_mode.value))
    result = replace(result, law=law.name, measurements=source.name, source=scenario.source)
    return Flight(result, tuple(trajectory))


def _mode(tick: Tick | None) -> LawMode | Phase:
    """What a trajectory sample records as the mode: the law's, or the pipeline's phase once it has none."""
    if tick is None:
        return LawMode.BLIND
    return tick.law.mode if tick.law is not None else tick.phase


def _pipeline_mode(pipeline: Pipeline) -> LawMode | Phase:
    """``_mode`` of the pipeline's last tick, from what ``Pipeline.control_setpoint`` leaves (no Tick built)."""
    out = pipeline.last_law_output
    return out.mode if out is not None else pipeline.last_phase
