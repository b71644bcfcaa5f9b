"""The fast paths are the slow ones, bit for bit: the written-out vehicle step against the helper version,
the block-drawn normals against random.gauss, and whole flights flown both ways."""

from __future__ import annotations

import random
from dataclasses import replace
from pathlib import Path

import pytest

import offboard.sim.ideal as ideal
import offboard.sim.lockstep as lockstep
from offboard.config import load_law
from offboard.sim.ideal import NormalStream
from offboard.sim.lockstep import SimConfig, fly
from offboard.sim.sweep import source_factory
from sitl_mock.geometry import quat_from_euler
from sitl_mock.scenario import load_scenario, load_vehicle_params
from sitl_mock.vehicle import VehicleCommand, VehicleState, step, step_reference

REPO = Path(__file__).resolve().parents[2]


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
    monkeypatch.setattr(lockstep, "NormalStream", random.Random)
    monkeypatch.setattr(ideal, "NormalStream", random.Random)
    slow = [fly(s, law, make, cfg) for s in (scenario, gusty)]
    assert fast == slow
