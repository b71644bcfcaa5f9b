"""A campaign's results broken down by condition and by a generated set's tags, and its failures listed.

A flight *succeeds* when it landed without collision within MAX_ERROR_M of the target and below
MAX_VERTICAL_SPEED_M_S vertically (the project's acceptance; the README's demo uses the same bounds). Every
other flight is a *failure* with one reason: its end reason (``timed_out``, ``diverged``, ``collided``,
``refused``, ``aborted``) or, for a landing outside the bounds, ``landed_off`` / ``landed_hard``.

Groups: all flights; each condition (law and grid point) when there are several; each value of a
categorical tag (``t:obstacle_class``, ``t:pad_layout``, ``t:pad_hidden_at_start``, …) and quartile bins of
a numeric one (``t:start_height_m``, ``t:wind_speed_m_s``, …; constant ones are left out), plus
``hover_error`` (true hover thrust / believed − 1) when a belief was set. Per group: flights, successes and
the rate with its 95 % Wilson interval, landed, collided, touchdown error p50/p90/max, vertical and total
touchdown speed p90/max (landed flights), failures by reason.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from offboard.sim.results_store import conditions, json_clean, wilson_interval

MAX_ERROR_M = 0.10
MAX_VERTICAL_SPEED_M_S = 0.3
NUMERIC_BINS = 4
KEY_GROUPINGS = ("all", "condition", "obstacle_class", "pad_hidden_at_start", "pad_layout", "start_height_m",
                 "start_distance_m", "wind_speed_m_s", "gust_amplitude_m_s", "hover_error")
"""The groupings printed (the others, every tag, are in breakdown.txt/json), in this order first."""
MAX_CATEGORIES = 6  # an integer tag (a count) with at most this many values is grouped by value, not binned


def failure_reason(row: dict[str, Any]) -> str | None:
    """None for a success, else why (module docstring)."""
    if row.get("collided"):
        return "collided"
    if not row.get("landed"):
        return str(row.get("reason") or "unknown")
    err, vz = row.get("touchdown_error_m"), row.get("touchdown_vertical_speed_m_s")
    if err is None or err > MAX_ERROR_M:
        return "landed_off"
    if vz is None or abs(vz) >= MAX_VERTICAL_SPEED_M_S:
        return "landed_hard"
    return None


def _pct(values: Sequence[float], q: float) -> float:
    import numpy as np

    return float(np.percentile(np.asarray(values, dtype=float), q)) if values else math.nan


@dataclass(frozen=True)
class GroupStats:
    """One group's statistics (module docstring)."""

    by: str
    group: str
    flights: int
    succeeded: int
    rate: float
    ci95: tuple[float, float]
    landed: int
    collided: int
    error_m: dict[str, float]
    vertical_speed_m_s: dict[str, float]
    speed_m_s: dict[str, float]
    failures: dict[str, int]

    def to_json(self) -> dict[str, Any]:
        """JSON-ready (NaN → null)."""
        return {k: json_clean(getattr(self, k)) for k in self.__dataclass_fields__}


def group_stats(by: str, group: str, rows: Sequence[dict[str, Any]]) -> GroupStats:
    """Statistics of one group of rows."""
    reasons = [failure_reason(r) for r in rows]
    failures: dict[str, int] = {}
    for f in reasons:
        if f is not None:
            failures[f] = failures.get(f, 0) + 1
    ok = sum(f is None for f in reasons)
    landed = [r for r in rows if r.get("landed")]

    def stats(col: str, absolute: bool = False) -> dict[str, float]:
        vals = [abs(r[col]) if absolute else r[col] for r in landed if r.get(col) is not None]
        return {"p50": _pct(vals, 50), "p90": _pct(vals, 90), "max": max(vals) if vals else math.nan}

    n = len(rows)
    return GroupStats(by, group, n, ok, ok / n if n else math.nan, wilson_interval(ok, n), len(landed),
                      sum(bool(r.get("collided")) for r in rows), stats("touchdown_error_m"),
                      stats("touchdown_vertical_speed_m_s", absolute=True), stats("touchdown_speed_m_s"), failures)


def hover_error(row: dict[str, Any]) -> float | None:
    """True hover thrust / believed − 1 (None without a belief)."""
    h, a = row.get("hover_thrust"), row.get("assumed_hover_thrust")
    return None if h is None or not a else float(h) / float(a) - 1.0


def _value_groups(rows: Sequence[dict[str, Any]], value: Callable[[dict[str, Any]], Any]
                  ) -> list[tuple[str, list[dict[str, Any]]]]:
    """Rows grouped by a value: by value when categorical or a few integers, else in quantile bins; [] when
    constant."""
    vals = [value(r) for r in rows]
    distinct = {json.dumps(v, sort_keys=True) for v in vals}
    if len(distinct) <= 1:
        return []
    present = [v for v in vals if v is not None]
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in present)
    integers = numeric and all(float(v).is_integer() for v in present)
    if not numeric or (integers and len(distinct) <= MAX_CATEGORIES):
        groups: dict[str, list[dict[str, Any]]] = {}
        for v, r in zip(vals, rows, strict=True):
            label = v if isinstance(v, str) else json.dumps(int(v) if integers and v is not None else v)
            groups.setdefault(label, []).append(r)
        return sorted(groups.items())
    nums = [float(v) for v in present]
    edges = [_pct(nums, 100.0 * k / NUMERIC_BINS) for k in range(NUMERIC_BINS + 1)]
    out: list[tuple[str, list[dict[str, Any]]]] = []
    for k in range(NUMERIC_BINS):
        lo, hi = edges[k], edges[k + 1]
        members = [r for v, r in zip(vals, rows, strict=True) if v is not None
                   and (lo <= float(v) < hi or (k == NUMERIC_BINS - 1 and float(v) == hi))]
        if members:
            out.append((f"[{lo:.3g}, {hi:.3g}{']' if k == NUMERIC_BINS - 1 else ')'}", members))
    missing = [r for v, r in zip(vals, rows, strict=True) if v is None]
    if missing:
        out.append(("none", missing))
    return out


def breakdown(rows: Sequence[dict[str, Any]]) -> list[GroupStats]:
    """All flights, each condition (when several), each tag's groups, hover error (module docstring)."""
    out = [group_stats("all", "all flights", rows)]
    by_condition = conditions(rows)
    if len(by_condition) > 1:
        out.extend(group_stats("condition", c, rs) for c, rs in by_condition.items())
    names = {k[2:] for r in rows for k in r if k.startswith("t:")}
    tags = ["t:" + n for n in sorted(names, key=lambda n: (KEY_GROUPINGS.index(n) if n in KEY_GROUPINGS
                                                             else len(KEY_GROUPINGS), n))]
    for tag in tags:
        def value(r: dict[str, Any], t: str = tag) -> Any:
            return r.get(t)

        out.extend(group_stats(tag[2:], g, rs) for g, rs in _value_groups(rows, value))
    out.extend(group_stats("hover_error", g, rs) for g, rs in _value_groups(rows, hover_error))
    return out


def failures(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every failed flight (campaign order): scenario, file, condition, failure, end reason, detail, the
    touchdown figures and the tags."""
    out = []
    for r in sorted(rows, key=lambda r: int(r.get("index") or 0)):
        f = failure_reason(r)
        if f is None:
            continue
        out.append({"scenario": r.get("scenario"), "source": r.get("source"), "condition": r.get("condition"),
                    "seed": r.get("seed"), "failure": f, "reason": r.get("reason"), "detail": r.get("detail"),
                    "time_s": r.get("time_s"), "touchdown_error_m": r.get("touchdown_error_m"),
                    "touchdown_vertical_speed_m_s": r.get("touchdown_vertical_speed_m_s"),
                    "min_clearance_m": r.get("min_clearance_m"),
                    **{k: v for k, v in r.items() if k.startswith("t:")}})
    return out


def _f(x: float, digits: int = 3) -> str:
    return "-" if not math.isfinite(x) else f"{x:.{digits}f}"


def breakdown_table(groups: Sequence[GroupStats]) -> str:
    """Fixed-width text, one block per grouping."""
    w = max([12] + [len(g.group) for g in groups])
    head = (f"{'group':<{w}} {'flights':>7} {'ok':>5} {'rate':>6} {'95% CI':>13} {'landed':>6} {'coll':>4} "
            f"{'err p50':>7} {'p90':>6} {'max':>6} {'vz p90':>6} {'max':>6} {'v p90':>6} {'max':>6}  failures")
    lines = [f"success: landed, no collision, error <= {MAX_ERROR_M:g} m, vertical speed < "
             f"{MAX_VERTICAL_SPEED_M_S:g} m/s"]
    current = None
    for g in groups:
        if g.by != current:
            current = g.by
            lines += ["", f"by {g.by}", head, "-" * len(head)]
        lo, hi = g.ci95
        fails = ", ".join(f"{k} {v}" for k, v in sorted(g.failures.items())) or "-"
        lines.append(f"{g.group:<{w}} {g.flights:>7} {g.succeeded:>5} {_f(g.rate):>6} [{lo:5.3f},{hi:5.3f}] "
                     f"{g.landed:>6} {g.collided:>4} {_f(g.error_m['p50']):>7} {_f(g.error_m['p90']):>6} "
                     f"{_f(g.error_m['max']):>6} {_f(g.vertical_speed_m_s['p90']):>6} "
                     f"{_f(g.vertical_speed_m_s['max']):>6} {_f(g.speed_m_s['p90']):>6} "
                     f"{_f(g.speed_m_s['max']):>6}  {fails}")
    return "\n".join(lines)


def failures_table(items: Sequence[dict[str, Any]]) -> str:
    """One line per failure: scenario, failure, how it ended, its obstacle class, file."""
    if not items:
        return "failures: none"
    lines = [f"failures ({len(items)}):"]
    for f in items:
        err = f.get("touchdown_error_m")
        vz = f.get("touchdown_vertical_speed_m_s")
        how = (f"error {err:.3f} m, vz {abs(vz):.2f} m/s" if err is not None and vz is not None
               else str(f.get("detail") or ""))
        cls = f.get("t:obstacle_class")
        lines.append(f"  {f['scenario']}  {f['failure']}  after {f.get('time_s') or 0:.1f} s: {how}"
                     f"{f'  [{cls}]' if cls else ''}  {f['source']}  {f.get('condition')}")
    return "\n".join(lines)


def plot_breakdown(groups: Sequence[GroupStats], path: Path) -> Path:
    """Success rate with its 95 % interval per group, one panel per grouping."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    bys = list(dict.fromkeys(g.by for g in groups))
    sizes = [sum(g.by == b for g in groups) for b in bys]
    fig, axes = plt.subplots(len(bys), 1, figsize=(8, 0.3 * sum(sizes) + 0.9 * len(bys) + 0.5), squeeze=False,
                             gridspec_kw={"height_ratios": [s + 1.5 for s in sizes]})
    for ax, b in zip(axes[:, 0], bys, strict=True):
        gs = [g for g in groups if g.by == b]
        y = np.arange(len(gs))
        rates = np.array([g.rate for g in gs])
        # clipped at 0: at a rate of 0 or 1 the interval's end can differ from the rate by a rounding
        err = np.clip(np.array([[g.rate - g.ci95[0] for g in gs], [g.ci95[1] - g.rate for g in gs]]), 0.0, None)
        ax.barh(y, rates, xerr=err, color="tab:green", alpha=0.7, capsize=3)
        ax.set_yticks(y, [f"{g.group[:40]} (n={g.flights})" for g in gs], fontsize=7)
        ax.set_xlim(0, 1.02)
        ax.invert_yaxis()
        ax.set_title(f"by {b}", fontsize=8)
        ax.tick_params(axis="x", labelsize=7)
    axes[-1, 0].set_xlabel(f"success (landed, no collision, ≤ {MAX_ERROR_M:g} m, < {MAX_VERTICAL_SPEED_M_S:g} m/s); "
                           "95 % Wilson interval", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_breakdown(rows: Sequence[dict[str, Any]], out_dir: Path, plots: bool = True) -> str:
    """Write breakdown.txt/json (every grouping), failures.csv (and by_tag.png, the KEY_GROUPINGS); return
    the text to print (the KEY_GROUPINGS and the failures)."""
    groups = breakdown(rows)
    key = [g for g in groups if g.by in KEY_GROUPINGS]
    fails = failures(rows)
    (out_dir / "breakdown.txt").write_text(breakdown_table(groups) + "\n\n" + failures_table(fails) + "\n",
                                           encoding="utf-8")
    (out_dir / "breakdown.json").write_text(json.dumps({"groups": [g.to_json() for g in groups],
                                                        "failures": fails}, indent=1) + "\n", encoding="utf-8")
    names = list(dict.fromkeys(k for f in fails for k in f)) or ["scenario", "source", "failure"]
    with (out_dir / "failures.csv").open("w", encoding="utf-8", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=names)
        w.writeheader()
        w.writerows(fails)
    if plots and rows:
        plot_breakdown(key, out_dir / "by_tag.png")
    return breakdown_table(key) + "\n\n" + failures_table(fails)
