"""Trajectory plots of a sweep: a 3-D view (x, y, h) and the x–h plane, obstacles drawn."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle

from offboard.sim.lockstep import Flight
from sitl_mock.world import Sphere

LAW_COLOURS = {"product": "tab:blue", "paper": "black"}


def _sphere_mesh(s: Sphere, n: int = 16) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u, v = np.meshgrid(np.linspace(0, 2 * math.pi, n), np.linspace(0, math.pi, n))
    c = s.center_ned_m
    x = c[0] + s.radius_m * np.cos(u) * np.sin(v)
    y = c[1] + s.radius_m * np.sin(u) * np.sin(v)
    h = -c[2] + s.radius_m * np.cos(v)
    return x, y, h


def plot_flights(flights: Sequence[Flight], obstacles: Sequence[Sphere], out: Path, title: str = "") -> None:
    """Write a PNG with every recorded trajectory (colour by law), the targets and the obstacles."""
    fig = plt.figure(figsize=(12, 5.5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    for s in {(o.center_ned_m, o.radius_m): o for o in obstacles}.values():
        ax3.plot_surface(*_sphere_mesh(s), color="grey", alpha=0.35, linewidth=0)
        ax2.add_patch(Circle((s.center_ned_m[0], -s.center_ned_m[2]), s.radius_m, color="grey", alpha=0.4))
    seen: set[str] = set()
    for f in flights:
        if not f.trajectory:
            continue
        p = np.array([t.position_ned_m for t in f.trajectory])
        colour = LAW_COLOURS.get(f.result.law)
        label = f.result.law if f.result.law not in seen else None
        seen.add(f.result.law)
        style = "-" if f.result.landed and not f.result.collided else ":"
        ax3.plot(p[:, 0], p[:, 1], -p[:, 2], style, color=colour, lw=0.9, label=label)
        ax2.plot(p[:, 0], -p[:, 2], style, color=colour, lw=0.9, label=label)
        ax2.plot(p[0, 0], -p[0, 2], "o", color=colour, ms=3)
    ax3.set_xlabel("x north (m)")
    ax3.set_ylabel("y east (m)")
    ax3.set_zlabel("h (m)")
    ax2.set_xlabel("x north (m)")
    ax2.set_ylabel("h (m)")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.axhline(0.0, color="saddlebrown", lw=1)
    ax2.grid(True, alpha=0.3)
    if seen:
        ax2.legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
