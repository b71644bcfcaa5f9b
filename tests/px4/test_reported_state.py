"""The PX4 side-car test's prediction (tests/px4/sidecar_flight.py), without PX4: PX4's reported height is its
global altitude estimate about its estimate at rest, so that PX4 moving home's altitude in flight (which steps
GLOBAL_POSITION_INT's ``relative_alt``) does not move the predicted pad."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

import pytest

from sitl_mock.camera_stream import camera_section, stream_renderer
from sitl_mock.geodesy import GeoOrigin
from tests.px4 import sidecar_flight
from tests.px4.sidecar_flight import RestingFix, pad_scenario, project_point, reported_state, resting_fix

REST = RestingFix(47.397743, 8.545593, 489.9)


@dataclass
class _Position:
    latitude_deg: float
    longitude_deg: float
    absolute_altitude_m: float
    relative_altitude_m: float


@dataclass
class _Quaternion:
    w: float = 1.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


class _Telemetry:
    """What reported_state reads of MAVSDK's TelemetryAsync, PX4's home altitude ``home_alt_m``."""

    def __init__(self, north_m: float, east_m: float, height_m: float, home_alt_m: float) -> None:
        lat, lon, _ = GeoOrigin(REST.latitude_deg, REST.longitude_deg, 0.0).to_global((north_m, east_m, 0.0))
        alt = REST.absolute_altitude_m + height_m
        self.pos = _Position(lat, lon, alt, alt - home_alt_m)

    async def position(self) -> _Position:
        return self.pos

    async def attitude_quaternion(self) -> _Quaternion:
        return _Quaternion()


@pytest.mark.parametrize("home_alt_m", [REST.absolute_altitude_m, REST.absolute_altitude_m - 1.08,
                                        REST.absolute_altitude_m + 1.2])
def test_that_a_moved_home_altitude_does_not_move_the_reported_state(home_alt_m: float) -> None:
    scenario = pad_scenario()
    state, shift_m = asyncio.run(reported_state(_Telemetry(0.2, -0.1, 2.6, home_alt_m), scenario, REST))
    gear = scenario.vehicle.gear_height_m
    assert state.position_ned_m == pytest.approx((0.2, -0.1, -gear - 2.6), abs=1e-3)
    assert shift_m == pytest.approx(REST.absolute_altitude_m - home_alt_m, abs=1e-3)
    # The pad's pixel does not depend on where PX4 has home's altitude.
    camera = stream_renderer(scenario, camera_section(scenario)).camera
    px = project_point(camera, state, scenario.target_ned_m)
    assert px is not None and px[1] < 120 - 30 and px[0] > 160 + 5


def test_that_the_resting_fix_is_the_median_of_its_samples(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sidecar_flight, "REST_POLL_S", 0.0)
    samples = iter([489.9, 489.9, 495.0] + [489.9] * 7)

    class _Noisy(_Telemetry):
        async def position(self) -> _Position:
            p = self.pos
            return _Position(p.latitude_deg, p.longitude_deg, next(samples), p.relative_altitude_m)

    fix = asyncio.run(resting_fix(_Noisy(0.0, 0.0, 0.0, REST.absolute_altitude_m)))
    assert fix.absolute_altitude_m == pytest.approx(489.9)
    assert fix.latitude_deg == pytest.approx(REST.latitude_deg)
