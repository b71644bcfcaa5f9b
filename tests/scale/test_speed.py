"""The fast paths are the slow ones, bit for bit: the written-out vehicle step against the helper version,
the block-drawn normals against random.gauss, and whole flights flown both ways."""

from __future__ import annotations

import math
import random
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import offboard.pipeline as pipeline
import offboard.setpoint as setpoint
import offboard.sim.ideal as ideal
import offboard.sim.lockstep as lockstep
import offboard.vec as vec
from offboard.config import load_law
from offboard.setpoint import (
    SetpointError,
    ThrustLimits,
    acceleration_to_setpoint,
    acceleration_to_setpoint_reference,
)
from offboard.sim.ideal import NormalStream
from offboard.sim.lockstep import SimConfig, fly
from offboard.sim.sweep import source_factory
from sitl_mock import vehicle_kernel as vk
from sitl_mock.geometry import quat_from_euler
from sitl_mock.scenario import load_scenario, load_vehicle_params
from sitl_mock.vehicle import VehicleCommand, VehicleState, step, step_reference
from sitl_mock.world import Sphere, Wind, clearance_m

REPO = Path(__file__).resolve().parents[2]


class GaussOnly(random.Random):
    """NormalStream's interface on random.Random's own gauss, one call per normal (the reference)."""

    def __init__(self, seed: int) -> None:
        super().__init__(seed)
        self._ahead: list[float] = []  # peeked, not yet consumed

    def take(self, k: int) -> list[float]:
        return [self._ahead.pop(0) if self._ahead else super(GaussOnly, self).gauss() for _ in range(k)]

    def peek(self, k: int) -> list[float]:
        while len(self._ahead) < k:
            self._ahead.append(super().gauss())
        return self._ahead[:k]

    def ahead(self, k: int):
        block = self.peek(k)
        return (np.array(block) if ideal.TARGET_AND_FLOW_COMPILED else block), 0

    def skip(self, k: int) -> None:
        del self._ahead[:k]

    def gauss(self, mu: float = 0.0, sigma: float = 1.0) -> float:
        return mu + self.take(1)[0] * sigma


@pytest.mark.parametrize("seed", [0, 1, 7, 12345])
def test_that_the_block_normals_are_gauss_s_own(seed: int):
    ref, fast = random.Random(seed), NormalStream(seed)
    sigmas = [0.0, 1.0, 0.05, 3.0, 1e-3]
    for i in range(1000):
        s = sigmas[i % len(sigmas)]
        assert fast.gauss(0.0, s) == ref.gauss(0.0, s)
    assert fast.gauss() == ref.gauss()


def test_that_the_written_out_step_is_the_helper_step_bit_for_bit():
    p = load_vehicle_params()
    rng = random.Random(1)
    for _ in range(5000):
        q = quat_from_euler(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-3, 3))
        z = -p.gear_height_m if rng.random() < 0.2 else rng.uniform(-10, -0.1)
        st = VehicleState(rng.uniform(0, 10), (rng.uniform(-5, 5), rng.uniform(-5, 5), z),
                          tuple(rng.uniform(-3, 3) for _ in range(3)), q, tuple(rng.uniform(-5, 5) for _ in range(3)),
                          rng.uniform(0, 30), rng.random() < 0.1)
        kind = rng.random()
        if kind < 0.7:
            cmd = VehicleCommand(rng.uniform(-0.2, 1.2), attitude_q=quat_from_euler(
                rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-3, 3)))
        elif kind < 0.9:
            cmd = VehicleCommand(rng.uniform(0, 1), rate_body_rad_s=tuple(rng.uniform(-6, 6) for _ in range(3)))
        else:
            cmd = VehicleCommand(rng.uniform(0, 1))
        if rng.random() < 0.05:
            st, cmd = replace(st, rate_body_rad_s=(0.0, 0.0, 0.0)), VehicleCommand(0.5)
        params = replace(p, drag_n_s_m=rng.uniform(0, 1)) if rng.random() < 0.3 else p
        wind = tuple(rng.uniform(-3, 3) for _ in range(3))
        dt = rng.choice([0.004, 0.02, 0.001])
        assert step(params, st, cmd, dt, wind) == step_reference(params, st, cmd, dt, wind)


SCENARIOS = [
    "configs/scenarios/fig1/fig1-v1-x-10-h12.yaml",
    "configs/scenarios/fig2/fig2-start1.yaml",
    "configs/ideal/cluttered/cluttered-start1.yaml",
]


@pytest.mark.parametrize("path", SCENARIOS)
def test_that_whole_flights_are_the_same_with_the_slow_helpers(path: str, monkeypatch):
    scenario = load_scenario(REPO / path)
    gusty = replace(scenario, wind=replace(scenario.wind, velocity_ned_m_s=(2.0, 1.0, 0.0), gust_amplitude_m_s=0.5))
    law = load_law("product")
    make, rate = source_factory("ideal")
    cfg = SimConfig(measurement_rate_hz=rate)
    fast = [fly(s, law, make, cfg) for s in (scenario, gusty)]
    monkeypatch.setattr(lockstep, "step", step_reference)
    monkeypatch.setattr(lockstep, "FAST_PHYSICS", False)
    monkeypatch.setattr(lockstep, "NormalStream", GaussOnly)
    monkeypatch.setattr(ideal, "NormalStream", GaussOnly)
    monkeypatch.setattr(pipeline, "acceleration_to_setpoint", acceleration_to_setpoint_reference)
    slow = [fly(s, law, make, cfg) for s in (scenario, gusty)]
    assert fast == slow


def _random_airborne(rng: random.Random, p):
    q = quat_from_euler(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-3, 3))
    st = VehicleState(rng.uniform(0, 10), (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-10, -0.2)),
                      tuple(rng.uniform(-3, 3) for _ in range(3)), q, tuple(rng.uniform(-5, 5) for _ in range(3)),
                      rng.uniform(0, 30), False)
    cmd = VehicleCommand(rng.uniform(-0.2, 1.2), attitude_q=quat_from_euler(
        rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-3, 3)))
    return st, cmd


@pytest.mark.parametrize("kernel", ["python", "compiled"])
def test_that_the_vehicle_kernel_is_step_bit_for_bit(kernel: str):
    """advance's steps are step's, state by state, with steady and gusty wind, up to the ground."""
    fn = vk.advance_py if kernel == "python" else vk.advance
    if kernel == "compiled" and not vk.COMPILED:
        pytest.skip("numba not installed (the fast extra)")
    p = load_vehicle_params()
    rng = random.Random(3)
    for _ in range(300):
        params = replace(p, drag_n_s_m=rng.uniform(0, 1)) if rng.random() < 0.3 else p
        st, cmd = _random_airborne(rng, params)
        wind = Wind((rng.uniform(-3, 3), rng.uniform(-3, 3), 0.0), rng.choice([0.0, 0.0, 1.5]), rng.uniform(1, 5))
        dt = rng.choice([0.004, 0.02])
        n = rng.randint(1, 12)
        compiled = kernel == "compiled"
        work = vk.work_array(compiled)
        vk.load_state(work, st.time_s, st.position_ned_m, st.velocity_ned_m_s, st.attitude_q, st.rate_body_rad_s,
                      st.thrust_n)
        out = fn(n, work, vk.thrust_setpoint_n(params, cmd.thrust), cmd.attitude_q,
                 vk.flight_constants(params, dt, wind, (0.0, 0.0, 0.0), 1e6, compiled), vk.obstacle_rows((), compiled))
        status, taken = out[0], out[1]
        ref = st
        for _ in range(taken):
            ref, event = step(params, ref, cmd, dt, wind.at(ref.time_s))
            assert event is None and not ref.on_ground
        fields = vk.state_fields(work)
        assert fields == (ref.time_s, ref.position_ned_m, ref.velocity_ned_m_s, ref.attitude_q,
                          ref.rate_body_rad_s, ref.thrust_n)
        assert all(type(x) is float for x in (fields[0], *fields[1], *fields[2], *fields[3], *fields[4], fields[5]))
        if status == vk.NEEDS_STEP:
            nxt, _ = step(params, ref, cmd, dt, wind.at(ref.time_s))
            assert nxt.on_ground  # it stops exactly before the ground
        else:
            assert status == vk.RAN and taken == n


def test_that_the_compiled_kernel_is_the_python_one_with_obstacles():
    if not vk.COMPILED:
        pytest.skip("numba not installed (the fast extra)")
    p = load_vehicle_params()
    rng = random.Random(5)
    spheres = tuple(Sphere((rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-8, -2)), rng.uniform(0.3, 1.5))
                    for _ in range(4))
    for _ in range(300):
        st, cmd = _random_airborne(rng, p)
        wind = Wind((1.0, 0.5, 0.0), 0.7, 3.0)
        check_m = rng.uniform(1, 15)
        works = []
        for compiled in (False, True):
            work = vk.work_array(compiled)
            vk.load_state(work, st.time_s, st.position_ned_m, st.velocity_ned_m_s, st.attitude_q,
                          st.rate_body_rad_s, st.thrust_n)
            works.append(work)
        args = (vk.thrust_setpoint_n(p, cmd.thrust), cmd.attitude_q)
        a = vk.advance_py(8, works[0], *args, vk.flight_constants(p, 0.004, wind, (0.0, 0.0, 0.0), check_m, False),
                          vk.obstacle_rows(spheres, False))
        b = vk.advance(8, works[1], *args, vk.flight_constants(p, 0.004, wind, (0.0, 0.0, 0.0), check_m, True),
                       vk.obstacle_rows(spheres, True))
        assert a == b
        assert vk.state_fields(works[0]) == vk.state_fields(works[1])
        # The clearance is the monitor's, of the states taken.
        if a[1] and a[2] != math.inf:
            assert a[2] <= clearance_m(vk.state_fields(works[0])[1], spheres, p.radius_m)


def test_that_take_gives_gauss_s_normals():
    ref, fast = random.Random(9), NormalStream(9)
    for i in range(2000):
        k = (i * 7) % 13
        assert fast.take(k) == [ref.gauss() for _ in range(k)]
        assert fast.gauss(0.0, 0.3) == ref.gauss(0.0, 0.3)


@pytest.mark.parametrize("kernel", ["python", "compiled"])
def test_that_the_written_out_setpoint_is_the_helper_one_bit_for_bit(kernel: str, monkeypatch):
    if kernel == "compiled" and not lockstep.SETPOINT_COMPILED:
        pytest.skip("numba not installed (the fast extra)")
    if kernel == "python":
        monkeypatch.setattr(setpoint, "_attitude", setpoint.attitude_kernel)
    rng = random.Random(2)
    for _ in range(20000):
        lim = ThrustLimits(rng.uniform(0.2, 0.8), 0.08, 0.95, rng.choice([20.0, 35.0, 60.0]))
        accel = tuple(rng.uniform(-30, 30) if rng.random() < 0.5 else rng.uniform(-2, 2) for _ in range(3))
        yaw = rng.uniform(-360, 360)
        sp = acceleration_to_setpoint(accel, yaw, lim)
        assert sp == acceleration_to_setpoint_reference(accel, yaw, lim)
        assert type(sp.saturated) is bool and all(type(x) is float for x in (*sp.q_wxyz, sp.roll_deg, sp.thrust))
    # Body z within ~1e-9 of the heading's y axis, where the reference's hypot test picks the fallback x axis
    # (limits that validate but tilt to nearly 90° with almost no vertical thrust), and tiny and huge commands.
    fallback = 0
    for yaw in (0.0, 90.0, -37.0):
        r = math.radians(yaw)
        for k in range(60):  # |x| = |y_c × z| from ~5e-11 to ~5e-8
            lim = ThrustLimits(min_thrust=10.0 ** (-11.0 + k / 20.0), max_tilt_deg=90.0 - 1e-9)
            lim.validate()
            accel = (-math.sin(r) * 2.0, math.cos(r) * 2.0, lim.gravity_m_s2 + 5.0)  # along y_c, no up force
            assert acceleration_to_setpoint(accel, yaw, lim) == acceleration_to_setpoint_reference(accel, yaw, lim)
            f, _ = setpoint.specific_force(accel, lim)
            x = vec.cross((-math.sin(r), math.cos(r), 0.0), vec.unit((-f[0], -f[1], -f[2])))
            fallback += math.hypot(*x) < 1e-9
        assert 0 < fallback < 180  # both sides of the reference's threshold
        for accel in [(1e-300, -1e-300, 0.0), (1e300, 1e300, -1e300), (5e-324, 0.0, 3.0)]:
            lim = ThrustLimits()
            assert acceleration_to_setpoint(accel, yaw, lim) == acceleration_to_setpoint_reference(accel, yaw, lim)
    # Body z along the yaw's y axis (the fallback x axis), and inputs that are not finite.
    lim = ThrustLimits()
    with pytest.raises(SetpointError):
        acceleration_to_setpoint((math.nan, 0.0, 0.0), 0.0, lim)
    with pytest.raises(SetpointError):
        acceleration_to_setpoint((0.0, 0.0, 0.0), math.inf, lim)
    big = (1e308, 1e308, 0.0)  # the sum overflows, the values are finite
    assert acceleration_to_setpoint(big, 10.0, lim) == acceleration_to_setpoint_reference(big, 10.0, lim)


def test_that_the_compiled_ideal_measurement_is_the_python_one():
    if not ideal.BOX_MULLER_COMPILED:
        pytest.skip("numba not installed (the fast extra)")
    rng = random.Random(4)
    for _ in range(3000):
        q = quat_from_euler(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-3, 3))
        state = (rng.uniform(0, 30), rng.uniform(-9, 9), rng.uniform(-9, 9), rng.uniform(-20, -0.1),
                 *(rng.uniform(-3, 3) for _ in range(3)), *q, *(rng.uniform(-3, 3) for _ in range(3)), 12.0)
        c = (rng.uniform(-1, 1), 0.0, 0.0, rng.choice([-2.0, 0.5, 0.9]), rng.choice([0.0, 0.02]), 0.05, 0.01)
        z = [rng.gauss(0.0, 1.0) for _ in range(12)]
        zi = rng.randint(0, 3)
        compiled = ideal.target_and_flow(np.array(state), np.array(c), np.array(z), zi)
        assert compiled == ideal.target_and_flow_py(state, c, z, zi)
        assert type(compiled[2]) is float and type(compiled[5]) is float
    box = [rng.random() for _ in range(64)]
    a, b = [0.0] * 64, np.zeros(64)
    ideal.box_muller_py(box, a)
    ideal.box_muller(np.array(box), b)
    assert a == b.tolist()


def test_that_the_setpoint_keeps_the_sign_of_a_zero_heading():
    lim = ThrustLimits()
    for accel in [(0.0, 0.0, 0.0), (0.3, -0.2, 1.0), (-1.0, 0.0, -2.0)]:
        for yaw in (0.0, -0.0, 180.0, -180.0, 0.0):
            assert acceleration_to_setpoint(accel, yaw, lim) == acceleration_to_setpoint_reference(accel, yaw, lim)
            assert str(acceleration_to_setpoint(accel, yaw, lim)) == str(acceleration_to_setpoint_reference(
                accel, yaw, lim))


def test_that_a_kernel_numba_cannot_compile_stays_python():
    from sitl_mock import jit

    if not jit.ENABLED:
        pytest.skip("numba not installed (the fast extra)")

    def needs_objects(x: float) -> str:
        return f"{x}{object()}"

    fn, compiled = jit.jit(needs_objects, 1.0)
    assert fn is needs_objects and not compiled


def test_that_the_ideal_source_measures_the_work_array_as_it_measures_a_state():
    """The lockstep's ideal measurements from the vehicle kernel's work array are ``measure``'s, draw for draw
    (with obstacles in view, out of view, and a narrow field of view)."""
    for path in SCENARIOS:
        scenario = load_scenario(REPO / path)
        for noise in (scenario.noise, replace(scenario.noise, field_of_view_deg=40.0)):
            by_state, by_work = ideal.IdealSource(scenario, noise), ideal.IdealSource(scenario, noise)
            measure_work = by_work.kernel_measure()
            assert measure_work is not None
            rng = random.Random(6)
            work = vk.work_array()
            for _ in range(400):  # past a block of normals
                st, _ = _random_airborne(rng, load_vehicle_params())
                vk.load_state(work, st.time_s, st.position_ned_m, st.velocity_ned_m_s, st.attitude_q,
                              st.rate_body_rad_s, st.thrust_n)
                a, b = by_state.measure(st, st.rate_body_rad_s), measure_work(work)
                assert a == b and repr(a) == repr(b)


def test_that_the_control_tick_is_the_dataclass_s_own():
    """Pipeline.control builds its Tick without the dataclass's __init__: the same object, every field set."""
    from dataclasses import fields

    from offboard.measurements import Measurements
    from offboard.pipeline import Pipeline, PipelineConfig, Tick

    pipe = Pipeline(PipelineConfig(load_law("product"), 0.5, 30.0))
    for k in range(20):
        m = Measurements(0.02 * k, (0.1, 0.0, 0.99), (0.05, 0.0, -0.1 + 0.01 * k))
        tick = pipe.control(m)
        ref = Tick(*(getattr(tick, f.name) for f in fields(Tick)))
        assert tick == ref and repr(tick) == repr(ref)


@pytest.mark.parametrize("path", [*SCENARIOS, "configs/scenarios/pads/pad-beside-sphere.yaml"])
def test_that_the_short_way_through_a_tick_is_the_general_way(path: str, monkeypatch):
    """A flight that records nothing takes the lockstep's short way (measure, Pipeline.control_setpoint with no
    Tick, one kernel call a tick): the same flight as the general way with the reference helpers, the last
    trajectory sample's mode included, with steady and gusty wind and with obstacles (collisions among them)."""
    scenario = load_scenario(REPO / path)
    gusty = replace(scenario, wind=replace(scenario.wind, velocity_ned_m_s=(2.0, 1.0, 0.0), gust_amplitude_m_s=0.5))
    make, rate = source_factory("ideal")
    cfg = SimConfig(measurement_rate_hz=rate, record_every_s=None)
    flights = [(s, law) for s in (scenario, gusty) for law in (load_law("product"), load_law("paper"))]
    fast = [fly(s, law, make, cfg) for s, law in flights]
    monkeypatch.setattr(lockstep, "step", step_reference)
    monkeypatch.setattr(lockstep, "FAST_PHYSICS", False)  # no kernel: the general way every tick
    monkeypatch.setattr(lockstep, "NormalStream", GaussOnly)
    monkeypatch.setattr(ideal, "NormalStream", GaussOnly)
    monkeypatch.setattr(pipeline, "acceleration_to_setpoint", acceleration_to_setpoint_reference)
    slow = [fly(s, law, make, cfg) for s, law in flights]
    assert fast == slow
    assert all(len(f.trajectory) == 1 for f in fast)


def test_that_control_setpoint_is_control_s_setpoint():
    """Pipeline.control_setpoint changes the pipeline as control does and gives its Tick's setpoint; the phase
    and law output it leaves are the Tick's (through a touchdown's cut, with a hover estimator)."""
    from offboard.hover import HoverThrustEstimator
    from offboard.measurements import Measurements
    from offboard.pipeline import Pipeline, PipelineConfig, Tick

    def pipe(hover: bool) -> Pipeline:
        return Pipeline(PipelineConfig(load_law("product"), 0.5, 30.0),
                        hover=HoverThrustEstimator(0.5) if hover else None)

    for hover in (False, True):
        a, b = pipe(hover), pipe(hover)
        for k in range(200):
            t = 0.02 * k
            if hover:
                for p in (a, b):  # still on the ground: the touchdown detector cuts the thrust
                    p.add_imu(t, (0.0, 0.0, -9.80665), (1.0, 0.0, 0.0, 0.0))
            m = Measurements(t, (0.01, 0.0, 0.9999) if k % 50 else None, (0.0, 0.0, 0.05 - 0.002 * k))
            tick = a.control(m)
            sp = b.control_setpoint(m)
            assert isinstance(tick, Tick) and sp == tick.setpoint
            assert (b.last_phase, b.last_law_output) == (tick.phase, tick.law)
            assert b.phase is a.phase and b.law == a.law and b.last_setpoint == a.last_setpoint


def test_that_the_fused_physics_and_measurement_are_the_two_kernels():
    """advance_and_measure (the short way's one call a tick without obstacles) is vehicle_kernel.advance and then
    target_and_flow on the state it left, status, steps, clearance, measurement and work array alike, up to the
    ground; and the source's function measures (and draws) only when asked and when all the steps ran."""
    if ideal.advance_and_measure is None:
        pytest.skip("numba not installed (the fast extra)")
    p = load_vehicle_params()
    rng = random.Random(8)
    for _ in range(300):
        st, cmd = _random_airborne(rng, p)
        wind = Wind((rng.uniform(-3, 3), 0.5, 0.0), rng.choice([0.0, 1.5]), 3.0)
        consts = vk.flight_constants(p, 0.004, wind, (0.0, 0.0, 0.0), 1e6, True)
        obs = vk.obstacle_rows((), True)
        mc = np.array([rng.uniform(-1, 1), 0.0, 0.0, rng.choice([-2.0, 0.5]), rng.choice([0.0, 0.02]), 0.05, 0.01])
        z = np.array([rng.gauss(0.0, 1.0) for _ in range(12)])
        zi = rng.randint(0, 3)
        n = rng.randint(1, 12)
        works = [vk.work_array(True) for _ in range(2)]
        for w in works:
            vk.load_state(w, st.time_s, st.position_ned_m, st.velocity_ned_m_s, st.attitude_q, st.rate_body_rad_s,
                          st.thrust_n)
        args = (vk.thrust_setpoint_n(p, cmd.thrust), cmd.attitude_q, consts, obs)
        fused = ideal.advance_and_measure(n, works[0], *args, mc, z, zi)
        adv = vk.advance(n, works[1], *args)
        assert fused[:3] == adv and works[0].tolist() == works[1].tolist()
        if adv[0] == vk.RAN:
            assert fused[3:] == ideal.target_and_flow(works[1], mc, z, zi)
        else:
            assert fused[3:] == (0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    scenario = load_scenario(REPO / SCENARIOS[0])
    a, b = ideal.IdealSource(scenario, scenario.noise), ideal.IdealSource(scenario, scenario.noise)
    fn, measure = a.kernel_advance_measure(consts, obs), b.kernel_measure()
    assert fn is not None and measure is not None
    st, cmd = _random_airborne(random.Random(1), p)
    works = [vk.work_array(True) for _ in range(2)]
    for w in works:
        vk.load_state(w, st.time_s, st.position_ned_m, st.velocity_ned_m_s, st.attitude_q, st.rate_body_rad_s,
                      st.thrust_n)
    for k in range(300):  # past a block of normals; every third call asks for no measurement
        status, _, _, m = fn(1, works[0], 12.0, (1.0, 0.0, 0.0, 0.0), k % 3 != 0)
        vk.advance(1, works[1], 12.0, (1.0, 0.0, 0.0, 0.0), consts, obs)
        assert status == vk.RAN
        if k % 3:
            ref = measure(works[1])
            assert m == ref and repr(m) == repr(ref)
        else:
            assert m is None
