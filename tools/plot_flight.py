"""Plot one flight from the client's flight log, with the truth from a tlog and the landing report.

  python tools/plot_flight.py LOG [--report REPORT.json] [--tlog FLIGHT.tlog] [--gear-height-m 0.15] --out OUT.png

LOG is the client's per-tick flight log (offboard/flightlog.py). With ``--tlog`` (the mock's or PX4's MAVLink
log) the vehicle's path is drawn: HIL_STATE_QUATERNION (the simulator's truth) when the log has it, else
LOCAL_POSITION_NED, labelled "autopilot estimate" (PX4's EKF; the mock sends its truth there). The height is
the camera's, ``−z + gear height`` (the local origin is the camera's resting point on the ground). Panels:
x–y and x–h paths with the touchdown marked, height and speed against time, w = v/h from the log against
v/h from the tlog, the commands (thrust, roll, pitch) with the hover-thrust estimate, and the target
bearing; every time panel is banded by the law's mode and the pipeline's phase. ``--report`` (the mock's
``--report`` JSON, or the sweep's) adds the touchdown error, speed and how the flight ended. Times are the
autopilot's boot clock (s), as both logs carry it.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Patch
from numpy.typing import NDArray

from offboard.flightlog import FlightLogError, read_flight_log

FloatArray = NDArray[np.float64]
EARTH_RADIUS_M = 6378137.0
MODE_COLOURS = {"track": "tab:green", "hold": "tab:orange", "descend": "tab:olive", "acquire": "tab:cyan",
                "search": "tab:blue", "blind": "tab:red", "cut": "tab:purple", "landed": "tab:grey"}


@dataclass(frozen=True)
class Truth:
    """A path from a tlog: boot-clock time (s), NED position relative to home (m), velocity (m/s)."""

    label: str
    time_s: FloatArray
    position_ned_m: FloatArray  # (N, 3)
    velocity_ned_m_s: FloatArray  # (N, 3)


def read_tlog(path: Path) -> Truth | None:
    """The path in a tlog (HIL_STATE_QUATERNION if any, else LOCAL_POSITION_NED), None if it has neither."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="common")
    hil: list[Any] = []
    local: list[Any] = []
    home: Any | None = None
    try:
        while True:
            msg = conn.recv_match(type=["HIL_STATE_QUATERNION", "LOCAL_POSITION_NED", "HOME_POSITION"],
                                  blocking=False)
            if msg is None:
                break
            kind = msg.get_type()
            if kind == "HIL_STATE_QUATERNION":
                hil.append(msg)
            elif kind == "LOCAL_POSITION_NED":
                local.append(msg)
            elif home is None:
                home = msg
    finally:
        conn.close()
    if hil:
        t = np.array([m.time_usec * 1e-6 for m in hil])
        lat = np.radians([m.lat * 1e-7 for m in hil])
        lon = np.radians([m.lon * 1e-7 for m in hil])
        alt = np.array([m.alt * 1e-3 for m in hil])
        if home is not None:
            lat0, lon0 = math.radians(home.latitude * 1e-7), math.radians(home.longitude * 1e-7)
            alt0 = home.altitude * 1e-3
        else:  # a landing ends on the ground: its lowest point is the ground
            lat0, lon0, alt0 = float(lat[0]), float(lon[0]), float(alt.min())
        pos = np.column_stack([(lat - lat0) * EARTH_RADIUS_M, (lon - lon0) * EARTH_RADIUS_M * math.cos(lat0),
                               -(alt - alt0)])
        vel = np.array([[m.vx * 0.01, m.vy * 0.01, m.vz * 0.01] for m in hil])
        return Truth("truth (HIL_STATE_QUATERNION)", t, pos, vel)
    if local:
        t = np.array([m.time_boot_ms * 1e-3 for m in local])
        pos = np.array([[m.x, m.y, m.z] for m in local])
        vel = np.array([[m.vx, m.vy, m.vz] for m in local])
        return Truth("autopilot estimate (LOCAL_POSITION_NED)", t, pos, vel)
    return None


def read_report(path: Path) -> dict[str, Any] | None:
    """The last landing result of a report (a JSON object or an array of them)."""
    data = json.loads(path.read_text(encoding="utf-8"))
    if isinstance(data, list):
        return data[-1] if data else None
    return data if isinstance(data, dict) else None


def _bands(ax: Any, t: FloatArray, labels: NDArray[Any]) -> None:
    """Shade the time axis by label (the law's mode, or the phase once the thrust is cut)."""
    if len(t) == 0:
        return
    start = 0
    for i in range(1, len(t) + 1):
        if i == len(t) or labels[i] != labels[start]:
            end = t[i] if i < len(t) else t[-1]
            colour = MODE_COLOURS.get(str(labels[start]), "white")
            ax.axvspan(t[start], end, color=colour, alpha=0.12, lw=0)
            start = i


def _mode_labels(log: dict[str, NDArray[Any]]) -> NDArray[Any]:
    mode = log["law_mode"].astype(str)
    phase = log["phase"].astype(str)
    return np.where(phase == "fly", mode, phase)


def plot_flight(log: dict[str, NDArray[Any]], out: Path, truth: Truth | None = None,
                report: dict[str, Any] | None = None, gear_height_m: float = 0.15, title: str = "") -> None:
    """Write the PNG (see the module docstring)."""
    t = log["time_s"]
    labels = _mode_labels(log)
    fig, axes = plt.subplots(3, 2, figsize=(14, 12))
    (ax_xy, ax_xh), (ax_hv, ax_w), (ax_cmd, ax_b) = axes

    touchdown: FloatArray | None = None
    if truth is not None and len(truth.time_s):
        p, v = truth.position_ned_m, truth.velocity_ned_m_s
        h = -p[:, 2] + gear_height_m
        ax_xy.plot(p[:, 1], p[:, 0], color="tab:blue", lw=1.2, label=truth.label)
        ax_xy.plot(p[0, 1], p[0, 0], "o", color="tab:blue", ms=5, label="start")
        ax_xh.plot(p[:, 0], h, color="tab:blue", lw=1.2)
        ax_xh.plot(p[0, 0], h[0], "o", color="tab:blue", ms=5)
        # Touchdown: the first sample at rest on the gear after the flight's lowest descent.
        on_ground = np.nonzero(h <= gear_height_m + 0.02)[0]
        after = on_ground[on_ground > int(np.argmax(h))] if len(on_ground) else on_ground
        k = int(after[0]) if len(after) else len(h) - 1
        touchdown = p[k]
        ax_hv.plot(truth.time_s, h, color="tab:blue", label="height (m)")
        ax_hv.plot(truth.time_s, np.linalg.norm(v, axis=1), color="tab:red", label="speed (m/s)")
        ax_hv.plot(truth.time_s, v[:, 2], color="tab:red", ls=":", label="v_d (m/s)")
        with np.errstate(divide="ignore", invalid="ignore"):
            w_true = v / h[:, None]
        for j, (name, colour) in enumerate((("n", "tab:blue"), ("e", "tab:orange"), ("d", "tab:green"))):
            ax_w.plot(truth.time_s, w_true[:, j], color=colour, lw=1.0, alpha=0.6, label=f"v_{name}/h (tlog)")
    else:
        for ax in (ax_xy, ax_xh, ax_hv):
            ax.text(0.5, 0.5, "no tlog: no path", ha="center", va="center", transform=ax.transAxes)
    if touchdown is not None:
        note = "touchdown"
        if report is not None:
            err, spd = report.get("touchdown_error_m"), report.get("touchdown_speed_m_s")
            note = (f"{report.get('reason', '?')}: " + (f"{err:.3f} m off" if err is not None else "—")
                    + (f", {spd:.2f} m/s" if spd is not None else ""))
        ax_xy.plot(touchdown[1], touchdown[0], "x", color="black", ms=10, mew=2, label=note)
        ax_xh.plot(touchdown[0], gear_height_m, "x", color="black", ms=10, mew=2)
    ax_xy.set_xlabel("y east (m)")
    ax_xy.set_ylabel("x north (m)")
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.grid(True, alpha=0.3)
    if ax_xy.get_legend_handles_labels()[0]:
        ax_xy.legend(fontsize=8, loc="best")
    ax_xy.set_title("path seen from above")
    ax_xh.set_xlabel("x north (m)")
    ax_xh.set_ylabel("camera height h (m)")
    ax_xh.axhline(0.0, color="saddlebrown", lw=1)
    ax_xh.grid(True, alpha=0.3)
    ax_xh.set_title("path, side view")

    ax_hv.set_title("height and speed")
    if ax_hv.get_legend_handles_labels()[0]:
        ax_hv.legend(fontsize=8, loc="upper right")
    for name, colour in (("n", "tab:blue"), ("e", "tab:orange"), ("d", "tab:green")):
        ax_w.plot(t, log[f"w_{name}"], ".", color=colour, ms=2.5, label=f"w_{name} (log)")
    ax_w.set_title("w = v/h: estimator (log) against the tlog")
    ax_w.set_ylabel("1/s")
    finite_w = np.concatenate([log[f"w_{c}"] for c in "ned"])
    finite_w = finite_w[np.isfinite(finite_w)]
    if len(finite_w):
        lim = max(0.5, float(np.percentile(np.abs(finite_w), 99)) * 1.5)
        ax_w.set_ylim(-lim, lim)
    ax_w.legend(fontsize=7, loc="upper right", ncol=2)

    ax_cmd.plot(t, log["thrust"], color="black", lw=1.0, label="thrust")
    ax_cmd.plot(t, log["hover_thrust"], color="tab:purple", lw=1.2, label="hover thrust used")
    sd = np.sqrt(np.maximum(0.0, log["hover_thrust_var"]))
    if np.isfinite(sd).any():
        ax_cmd.fill_between(t, log["hover_thrust"] - 2 * sd, log["hover_thrust"] + 2 * sd, color="tab:purple",
                            alpha=0.2, lw=0, label="±2σ estimate")
    valid = log["hover_valid"].astype(bool)
    if valid.any():
        ax_cmd.plot(t[valid], log["hover_thrust"][valid], "|", color="tab:purple", ms=4, label="estimate valid")
    sat = log["saturated"].astype(bool)
    if sat.any():
        ax_cmd.plot(t[sat], log["thrust"][sat], "v", color="tab:red", ms=3, label="saturated")
    ax_cmd.set_ylabel("normalized thrust")
    ax_cmd.set_ylim(0.0, 1.0)
    ax_ang = ax_cmd.twinx()
    ax_ang.plot(t, log["roll_deg"], color="tab:blue", lw=0.8, alpha=0.8, label="roll")
    ax_ang.plot(t, log["pitch_deg"], color="tab:orange", lw=0.8, alpha=0.8, label="pitch")
    ax_ang.set_ylabel("deg")
    lines = ax_cmd.get_legend_handles_labels()
    more = ax_ang.get_legend_handles_labels()
    ax_cmd.legend(lines[0] + more[0], lines[1] + more[1], fontsize=7, loc="upper right", ncol=2)
    ax_cmd.set_title("commands and hover thrust")
    ax_cmd.set_xlabel("autopilot time (s)")

    for c, colour in (("n", "tab:blue"), ("e", "tab:orange"), ("d", "tab:green")):
        ax_b.plot(t, log[f"target_{c}"], color=colour, lw=1.0, label=f"b_{c}")
    ax_b.set_ylim(-1.05, 1.05)
    ax_b.set_title("target bearing (NaN: not seen); bands: law mode / phase")
    ax_b.set_xlabel("autopilot time (s)")
    handles = [Patch(color=MODE_COLOURS.get(m, "white"), alpha=0.3, label=m)
               for m in dict.fromkeys(str(x) for x in labels)]
    ax_b.legend(handles=ax_b.get_legend_handles_labels()[0] + handles, fontsize=7, loc="lower right", ncol=2)

    for ax in (ax_hv, ax_w, ax_cmd, ax_b):
        _bands(ax, t, labels)
        ax.grid(True, alpha=0.3)
        if len(t):
            ax.set_xlim(float(t[0]), float(t[-1]))
    ax_hv.set_xlabel("autopilot time (s)")
    ax_w.set_xlabel("autopilot time (s)")
    latency = log["frame_latency_ms"]
    lat_ok = latency[np.isfinite(latency)]
    sub = f"{len(t)} ticks" + (f", frame latency median {np.median(lat_ok):.1f} ms" if len(lat_ok) else "")
    fig.suptitle((title + " — " if title else "") + sub)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """CLI entry point: 0 when the PNG is written, 2 when an input cannot be read."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    ap.add_argument("log", type=Path, help="the client's flight log (CSV)")
    ap.add_argument("--report", type=Path, help="landing report JSON (the mock's --report)")
    ap.add_argument("--tlog", type=Path, help="MAVLink telemetry log of the same flight")
    ap.add_argument("--gear-height-m", type=float, default=0.15, help="camera height when landed (m)")
    ap.add_argument("--out", type=Path, required=True, help="PNG to write")
    args = ap.parse_args(argv)
    try:
        log = read_flight_log(args.log)
        truth = read_tlog(args.tlog) if args.tlog else None
        report = read_report(args.report) if args.report else None
    except (FlightLogError, OSError, ValueError) as exc:
        print(f"plot_flight: {exc}", file=sys.stderr)
        return 2
    if args.tlog and truth is None:
        print(f"plot_flight: {args.tlog}: no HIL_STATE_QUATERNION or LOCAL_POSITION_NED; path not drawn",
              file=sys.stderr)
    plot_flight(log, args.out, truth, report, args.gear_height_m, title=args.log.name)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
