"""Acceptance: the client lands over loopback UDP MAVLink on the bundled mock — two processes (the mock with its
camera stream, the client through MAVSDK) — and the mock's ground truth says how well.

CI flies a few scenarios (one among spheres); `python tools/live_sweep.py configs/scenarios` flies all of them
beside the lockstep simulator's result for the same scenarios.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
import yaml

from offboard.client_config import load_client_config
from offboard.demo import fly_against_mock
from offboard.landing import Outcome

pytestmark = [pytest.mark.integration, pytest.mark.slow]
REPO = Path(__file__).resolve().parents[2]
FLIGHT_TIMEOUT_S = 120.0


@pytest.mark.parametrize("scenario", ["fig1/fig1-v1-x-5-h7.yaml", "fig2/fig2-start4.yaml"])
def test_that_the_client_lands_on_the_pad_within_10_cm_and_disarms(scenario, tmp_path):
    cfg = load_client_config()
    result = asyncio.run(asyncio.wait_for(
        fly_against_mock(cfg, REPO / "configs" / "scenarios" / scenario, tmp_path / "report.json", None),
        FLIGHT_TIMEOUT_S))
    assert result.landing.outcome is Outcome.LANDED, result.landing
    truth = result.touchdown
    assert truth is not None and truth["landed"] and not truth["collided"], result.truth
    assert truth["touchdown_error_m"] < 0.10, truth
    assert abs(truth["touchdown_vertical_speed_m_s"]) < 0.3, truth
    assert result.landing.setpoints_refused == 0


@pytest.mark.parametrize("true_hover", [0.6, 0.4])
def test_that_a_vehicle_whose_hover_thrust_is_not_mpc_thr_hover_still_lands(true_hover, tmp_path):
    # MPC_THR_HOVER says 0.5; the vehicle needs 0.6 (or 0.4). The client estimates the hover thrust in flight
    # from the IMU (configs/client.yaml hover_estimation), seeded from MPC_THR_HOVER.
    doc = yaml.safe_load((REPO / "configs" / "scenarios" / "fig1" / "fig1-v1-x-5-h7.yaml").read_text())
    doc["name"] = f"hover-{true_hover}"
    doc["vehicle_params"] = {**doc.get("vehicle_params", {}), "hover_thrust": true_hover}
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump(doc))
    cfg = load_client_config()
    assert cfg.hover_estimation
    result = asyncio.run(asyncio.wait_for(
        fly_against_mock(cfg, scenario, tmp_path / "report.json", None, params={"MPC_THR_HOVER": 0.5}),
        FLIGHT_TIMEOUT_S))
    assert result.landing.outcome is Outcome.LANDED, result.landing
    truth = result.touchdown
    assert truth is not None and truth["landed"] and not truth["collided"], result.truth
    assert truth["touchdown_error_m"] < 0.10, truth
    assert abs(truth["touchdown_vertical_speed_m_s"]) < 0.3, truth
    assert result.landing.hover_thrust_final == pytest.approx(true_hover, abs=0.1)
