"""Small campaigns for the scale tests: short landings (a few simulated seconds each)."""

from __future__ import annotations

from pathlib import Path

import yaml

from offboard.sim.results_store import RESULT_COLUMNS, read_rows


def write_sites(root: Path, n: int = 3) -> Path:
    """n scenario files 2–4 m up, 1–3 m out; returns their directory."""
    sites = root / "sites"
    sites.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        doc = {"name": f"site{i}", "vehicle": {"position_ned_m": [-1.0 - i, 0.5 * i, -2.0 - i]},
               "target": {"position_ned_m": [0.0, 0.0, 0.0]}, "time_limit_s": 40.0}
        (sites / f"site{i}.yaml").write_text(yaml.safe_dump(doc))
    return sites


def write_campaign(root: Path, seeds: int = 2, sites: int = 3, hover: tuple[float, ...] = (0.5, 0.52),
                   laws: tuple[str, ...] = ("product",)) -> Path:
    """A campaign spec over ``sites`` sites × len(hover) hover thrusts × seeds × laws."""
    write_sites(root, sites)
    spec = {"name": "test", "scenarios": ["sites"], "laws": list(laws), "seeds": seeds,
            "grid": {"vehicle_params.hover_thrust": list(hover), "assumed_hover_thrust": [0.5]}}
    path = root / "campaign.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def result_columns(path: Path) -> dict[str, tuple[object, ...]]:
    """flight key → the result fields (what must not depend on the executor)."""
    return {str(r["flight_key"]): tuple(r[c] for c in RESULT_COLUMNS) for r in read_rows(path)}
