"""The boundaries of docs/architecture: which package may import what, and where the I/O libraries live."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
COMPOSITION_ROOTS = ("offboard/sim/", "offboard/cli.py")


def imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def modules(package: str) -> list[tuple[str, set[str]]]:
    return [(p.relative_to(REPO).as_posix(), imports(p)) for p in sorted((REPO / package).rglob("*.py"))]


def top(names: set[str]) -> set[str]:
    return {n.split(".")[0] for n in names}


def test_that_sitl_mock_never_imports_offboard():
    bad = [m for m, names in modules("sitl_mock") if "offboard" in top(names)]
    assert not bad, bad


def test_that_offboard_imports_sitl_mock_only_in_composition_roots():
    bad = [m for m, names in modules("offboard") if "sitl_mock" in top(names) and not m.startswith(COMPOSITION_ROOTS)]
    assert not bad, bad


def test_that_one_module_per_package_speaks_mavlink():
    mavsdk_users = [m for m, names in modules("offboard") if "mavsdk" in top(names)]
    assert len(mavsdk_users) <= 1, mavsdk_users
    pymavlink_users = [m for m, names in modules("sitl_mock") if "pymavlink" in top(names)]
    assert len(pymavlink_users) <= 1, pymavlink_users
    assert not [m for m, names in modules("offboard") if "pymavlink" in top(names)]
    assert not [m for m, names in modules("sitl_mock") if "mavsdk" in top(names)]


def test_that_the_pure_core_has_no_sockets_or_clocks():
    pure = ["offboard/law.py", "offboard/setpoint.py", "offboard/measurements.py", "offboard/camera_model.py",
            "offboard/pipeline.py", "offboard/clock.py", "offboard/client_config.py",
            "sitl_mock/vehicle.py", "sitl_mock/world.py", "sitl_mock/geometry.py", "sitl_mock/result.py",
            "sitl_mock/autopilot.py", "sitl_mock/autopilot_types.py", "sitl_mock/commander.py",
            "sitl_mock/navigator.py", "sitl_mock/flight_control.py", "sitl_mock/px4_enums.py",
            "sitl_mock/setpoints.py", "sitl_mock/land_detector.py",
            "sitl_mock/poscontrol.py", "sitl_mock/px4_params.py", "sitl_mock/telemetry.py", "sitl_mock/geodesy.py",
            "sitl_mock/render.py", "sitl_mock/camera_model.py", "sitl_mock/truth.py", "sitl_mock/pad_layout.py",
            "sitl_mock/auto_profiles.py", "sitl_mock/estimator_model.py", "sitl_mock/fidelity.py",
            "sitl_mock/mission.py", "sitl_mock/ftp.py"]
    pure += [p.relative_to(REPO).as_posix() for p in sorted((REPO / "sitl_mock").glob("render_*.py"))]
    pure += [p.relative_to(REPO).as_posix() for p in sorted((REPO / "offboard" / "vision").glob("*.py"))]
    for m in pure:
        names = top(imports(REPO / m))
        assert not names & {"socket", "asyncio", "time", "mavsdk", "pymavlink", "threading"}, (m, names)
