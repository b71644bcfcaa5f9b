"""Regenerate the paper's two simulation figures (Rosa et al. 2014, figs. 1 and 2) as PNG.

  python tools/paper_figures.py [--out docs] [--no-vehicle]

Fig. 1 (docs/fig1.png): the obstacle-free scenarios of configs/scenarios/fig1 flown by the paper's law (k = 1,
λ = 1) on the paper's own model — a point mass with perfect attitude, eq. (2), noise-free measurements
(offboard.sim.pointmass) — drawn as the paper does, in 3-D (x, y, h): black from rest (v1 = 0), red from the
caption's v2. Fig. 2 (docs/fig2.png): the cluttered scenarios of configs/scenarios/fig2 with the three
controller variants in the paper's colours: u_L+u_D green, u_L+u_R red, u_L+u_D+u_R black (k = 1, k_D = 1,
k_R = 0.1); a cross marks where a variant touched a sphere. Unless --no-vehicle, each figure has a second
panel with the same starts flown by the full vehicle model (attitude and thrust lag, drag, ground contact at
the gear height; offboard.sim.lockstep, ideal measurements without noise): the paper's law, and the
product's law in blue. The paper's point only tends to the ground; the point-mass flights here stop at 1 cm.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import logging
import math
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from offboard.config import LawConfig, config_dir, load_law
from offboard.sim.ideal import NO_NOISE, IdealSource
from offboard.sim.lockstep import SimConfig, fly
from offboard.sim.pointmass import PointMassConfig, PointMassEnd, PointMassFlight, fly_scenario
from sitl_mock.scenario import Scenario, load_scenario, scenario_files
from sitl_mock.world import Sphere

log = logging.getLogger("paper_figures")

POINT_MASS = PointMassConfig(stop_height_m=0.01, time_limit_s=300.0, record_every_s=0.02)
VARIANTS = (  # (label, use_damping, use_repulsion, colour) as in the paper's fig. 2
    ("$u_L+u_D$", True, False, "green"),
    ("$u_L+u_R$", False, True, "red"),
    ("$u_L+u_D+u_R$", True, True, "black"),
)
PRODUCT_COLOUR = "tab:blue"


def _xyh(points: Sequence[tuple[float, float, float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a = np.asarray(points, dtype=float)
    return a[:, 0], a[:, 1], -a[:, 2]


def _point_mass_path(f: PointMassFlight) -> list[tuple[float, float, float]]:
    return [s.position_ned_m for s in f.trajectory]


def _vehicle_path(sc: Scenario, law: LawConfig) -> list[tuple[float, float, float]]:
    flight = fly(sc, law, lambda s: IdealSource(s, NO_NOISE), SimConfig(record_every_s=0.05))
    log.info("vehicle %-18s %-8s %s", sc.name, law.name, flight.result.reason.value)
    return [t.position_ned_m for t in flight.trajectory]


def _sphere(ax: Any, s: Sphere, n: int = 24) -> None:
    u, v = np.meshgrid(np.linspace(0.0, 2.0 * math.pi, n), np.linspace(0.0, math.pi, n))
    c = s.center_ned_m
    ax.plot_surface(c[0] + s.radius_m * np.cos(u) * np.sin(v), c[1] + s.radius_m * np.sin(u) * np.sin(v),
                    -c[2] + s.radius_m * np.cos(v), color="lightsteelblue", alpha=0.55, linewidth=0,
                    shade=True)


def _style(ax: Any, title: str, hmax: float, ymax: float) -> None:
    ax.set_ylim(-ymax, ymax)
    x0, x1 = ax.get_xlim()
    ax.set_box_aspect((x1 - x0, 2.0 * ymax, hmax))  # equal scales: spheres look round, slopes true
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("h (m)")
    ax.set_zlim(0.0, hmax)
    ax.set_title(title, fontsize=10)
    ax.plot([0.0], [0.0], [0.0], marker="*", color="goldenrod", ms=12, ls="none")
    ax.view_init(elev=20, azim=-62)


def _path(ax: Any, path: Sequence[tuple[float, float, float]], colour: str, lw: float = 1.2,
          ls: str = "-") -> None:
    x, y, h = _xyh(path)
    ax.plot(x, y, h, color=colour, lw=lw, ls=ls)
    ax.plot(x[:1], y[:1], h[:1], marker="o", color="dimgrey", ms=3.5)


def figure1(scenarios: list[Scenario], out: Path, with_vehicle: bool) -> None:
    """The paper's fig. 1: obstacle-free landings from rest (black) and from v2 (red)."""
    paper = load_law("paper")
    fig = plt.figure(figsize=(13.0, 5.8) if with_vehicle else (7.5, 6.0))
    ax = fig.add_subplot(1, 2 if with_vehicle else 1, 1, projection="3d")
    hmax = max(-s.start.position_ned_m[2] for s in scenarios) * 1.05
    for sc in scenarios:
        colour = "black" if sc.start.velocity_ned_m_s == (0.0, 0.0, 0.0) else "red"
        _path(ax, _point_mass_path(fly_scenario(sc, paper, POINT_MASS)), colour)
    _style(ax, "point mass, eq. (2), k = 1 (the paper's model)", hmax, 6.0)
    ax.plot([], [], color="black", label="$v_1(0) = 0$")
    ax.plot([], [], color="red", label="$v_2(0) = (-1, 0, -1)$ in (x, y, h)")
    ax.legend(loc="upper left", fontsize=8)
    if with_vehicle:
        bx = fig.add_subplot(1, 2, 2, projection="3d")
        product = load_law("product")
        for sc in scenarios:
            at_rest = sc.start.velocity_ned_m_s == (0.0, 0.0, 0.0)
            _path(bx, _vehicle_path(sc, paper), "black" if at_rest else "red")
            if at_rest:
                _path(bx, _vehicle_path(sc, product), PRODUCT_COLOUR, lw=0.9, ls="--")
        _style(bx, "full vehicle model: paper's law (black/red),\nproduct's law from rest (blue, dashed)", hmax,
               6.0)
    fig.suptitle("Fig. 1 — trajectories in the 3-D space (x–y–h), obstacle-free environment", fontsize=11)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def figure2(scenarios: list[Scenario], out: Path, with_vehicle: bool) -> None:
    """The paper's fig. 2: cluttered landings with u_L+u_D, u_L+u_R and u_L+u_D+u_R."""
    paper = load_law("paper")
    spheres = {(o.center_ned_m, o.radius_m): o for sc in scenarios for o in sc.obstacles}.values()
    fig = plt.figure(figsize=(13.0, 5.8) if with_vehicle else (7.5, 6.0))
    ax = fig.add_subplot(1, 2 if with_vehicle else 1, 1, projection="3d")
    hmax = max(-s.start.position_ned_m[2] for s in scenarios) * 1.05
    ymax = max(abs(s.start.position_ned_m[1]) for s in scenarios) * 1.1
    for s in spheres:
        _sphere(ax, s)
    for sc in scenarios:
        for _, damping, repulsion, colour in VARIANTS:
            law = replace(paper, gains=replace(paper.gains, use_damping=damping, use_repulsion=repulsion))
            f = fly_scenario(sc, law, POINT_MASS)
            log.info("point mass %-18s %-5s %s", sc.name, colour, f.end.value)
            path = _point_mass_path(f)
            _path(ax, path, colour, lw=1.0)
            if f.end is PointMassEnd.COLLIDED:
                x, y, h = _xyh(path[-1:])
                ax.plot(x, y, h, marker="x", color=colour, ms=7, mew=2)
    for label, _, _, colour in VARIANTS:
        ax.plot([], [], color=colour, label=label)
    ax.legend(loc="upper left", fontsize=8)
    _style(ax, "point mass, eq. (2): k = 1, $k_D$ = 1, $k_R$ = 0.1 (× = touched a sphere;\n"
           "paths end at h = 1 cm)", hmax, ymax)
    if with_vehicle:
        bx = fig.add_subplot(1, 2, 2, projection="3d")
        product = load_law("product")
        for s in spheres:
            _sphere(bx, s)
        for sc in scenarios:
            _path(bx, _vehicle_path(sc, paper), "black", lw=1.0)
            _path(bx, _vehicle_path(sc, product), PRODUCT_COLOUR, lw=1.0)
        bx.plot([], [], color="black", label="paper's law, $u_L+u_D+u_R$")
        bx.plot([], [], color=PRODUCT_COLOUR, label="product's law")
        bx.legend(loc="upper left", fontsize=8)
        _style(bx, "full vehicle model", hmax, ymax)
    fig.suptitle("Fig. 2 — trajectories in the 3-D space (x–y–h): comparison of the obstacle-avoidance terms",
                 fontsize=11)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Write fig1.png and fig2.png; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--out", type=Path, default=Path("docs"), help="output directory (default docs/)")
    parser.add_argument("--no-vehicle", action="store_true", help="only the point-mass panel (faster)")
    parser.add_argument("-v", "--verbose", action="store_true", help="log every flight")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(message)s")
    root = config_dir() / "scenarios"
    args.out.mkdir(parents=True, exist_ok=True)
    for name, draw in (("fig1", figure1), ("fig2", figure2)):
        scenarios = [load_scenario(p) for p in scenario_files([root / name])]
        if not scenarios:
            print(f"no scenarios in {root / name}", file=sys.stderr)
            return 1
        path = args.out / f"{name}.png"
        draw(scenarios, path, not args.no_vehicle)
        print(f"wrote {path} ({len(scenarios)} scenarios)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
