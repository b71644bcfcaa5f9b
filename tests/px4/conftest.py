"""The ``px4_sitl`` fixture: one real PX4 SITL SIH instance per test (skipped without a build).

Set ``PX4_SITL_BUILD`` to a px4_sitl build directory (docs/px4-sitl.md). The instance runs in the test's own
temporary directory on a free instance number N ≥ 1 (ports 14540+N / 14580+N, ...; see tests/px4/sitl.py)
and is stopped (SIGTERM, then SIGKILL) at teardown. Parameters: ``@pytest.mark.px4_params(NAME=value, ...)``
on the test become ``PX4_PARAM_NAME`` in PX4's environment.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.px4 import sitl


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "px4_params(**params): PX4 parameters for the px4_sitl fixture")


@pytest.fixture
def px4_sitl(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[sitl.Px4Sitl]:
    """A running PX4 SITL (SIH quadrotor, ready for takeoff); yields its ``Px4Sitl`` (``mavsdk_url``,
    ``sidecar_url``, ``sysid``, ``log_text()``)."""
    build, why = sitl.find_build()
    if build is None:
        pytest.skip(why)
    marker = request.node.get_closest_marker("px4_params")
    params = dict(marker.kwargs) if marker is not None else {}
    with sitl.claim_instance() as n:
        px4 = sitl.start(build, tmp_path / "px4", n, params)
        try:
            yield px4
        finally:
            sitl.stop(px4)
