"""Both sides build an attitude from a thrust direction and a yaw (the client's setpoint conversion and the
mock's position controller) with their own code, across the package boundary; this pins them together."""

from __future__ import annotations

import math
import random

import pytest

from offboard.setpoint import attitude_from_body_z
from sitl_mock.geometry import body_z_ned, euler_from_quat
from sitl_mock.poscontrol import attitude_from_thrust_dir


def test_that_client_and_mock_build_the_same_attitude_from_thrust_direction_and_yaw():
    rng = random.Random(5)
    for _ in range(500):
        tilt, az, yaw = rng.uniform(0.0, 1.2), rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi)
        zb = (math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt))
        a = attitude_from_body_z(zb, yaw)
        b = attitude_from_thrust_dir(zb, yaw)
        same = all(abs(x - y) < 1e-9 for x, y in zip(a, b, strict=True))
        opposite = all(abs(x + y) < 1e-9 for x, y in zip(a, b, strict=True))
        assert same or opposite, (zb, yaw, a, b)
        assert body_z_ned(a) == pytest.approx(zb, abs=1e-9)
        if tilt < 1.0:
            d = euler_from_quat(a)[2] - yaw
            assert math.atan2(math.sin(d), math.cos(d)) == pytest.approx(0.0, abs=1e-6)
