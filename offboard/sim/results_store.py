"""Campaign results at scale: one row per flight, written as the flights arrive, and read back.

Two formats, chosen by the path:
- ``*.csv``: one file, a header and one line per flight, flushed after every batch. Needs nothing beyond the
  standard library. A line cut short by a kill is dropped when the file is reopened.
- anything else (``results.parquet``): a Parquet dataset, a directory of part files (pyarrow, the
  ``cluster`` extra), each written to a hidden temporary name and renamed into place, so the directory
  always holds whole files; ``pyarrow.parquet.read_table(dir)``, pandas or DuckDB read it as one table.
  Parquet keeps types (floats stay floats) and is several times smaller; CSV needs no dependency.

Columns: the flight's key, index and condition; the scenario's name, file and parameters (start, wind,
hover thrust, obstacle count); the law preset, measurements, seed and assumed hover thrust; every field of
the landing result; the wall and CPU time, the real-time factor and the worker (host:pid) that flew it; and one
``p:AXIS`` column per grid axis (numbers as numbers, other values as JSON text).
Reopening a results path resumes it: ``done_keys`` are the flights already there.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from offboard.sim.campaign import FlightSpec, Outcome

PARQUET_FLUSH_ROWS = 2000  # rows buffered before a Parquet part is written (and at every close)
PARQUET_FLUSH_S = 10.0  # or this long after the last part


# (column, kind): kind is "str", "int", "float" or "bool"; every column may be empty (None).
BASE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("flight_key", "str"), ("index", "int"), ("condition", "str"),
    ("scenario", "str"), ("source", "str"), ("law", "str"), ("measurements", "str"), ("seed", "int"),
    ("assumed_hover_thrust", "float"),
    ("start_north_m", "float"), ("start_east_m", "float"), ("start_height_m", "float"),
    ("start_speed_m_s", "float"), ("wind_north_m_s", "float"), ("wind_east_m_s", "float"),
    ("wind_down_m_s", "float"), ("gust_amplitude_m_s", "float"), ("hover_thrust", "float"),
    ("n_obstacles", "int"),
    ("landed", "bool"), ("collided", "bool"), ("touchdown_error_m", "float"), ("touchdown_speed_m_s", "float"),
    ("touchdown_vertical_speed_m_s", "float"), ("time_s", "float"), ("min_clearance_m", "float"),
    ("reason", "str"), ("detail", "str"),
    ("wall_s", "float"), ("cpu_s", "float"), ("realtime_factor", "float"), ("worker", "str"),
)
RESULT_COLUMNS = ("scenario", "landed", "collided", "touchdown_error_m", "touchdown_speed_m_s",
                  "touchdown_vertical_speed_m_s", "time_s", "min_clearance_m", "reason", "detail", "law",
                  "measurements")
"""The columns that must be identical whatever executor flew a flight (timing and worker are not)."""


def param_kinds(specs: Sequence[FlightSpec]) -> list[tuple[str, str]]:
    """A ``p:AXIS`` column per grid axis and a ``t:TAG`` column per tag of a generated set: float when every
    value is a number (or null), else JSON text."""
    axes: dict[str, set[str]] = {}
    for s in specs:
        for prefix, items in (("p:", s.params), ("t:", s.tags)):
            for k, v in items:
                kinds = axes.setdefault(prefix + k, set())
                if v is None:
                    continue
                kinds.add("float" if isinstance(v, int | float) and not isinstance(v, bool) else "json")
    cols = [(k, "float" if kinds <= {"float"} else "json") for k, kinds in axes.items()]
    return [c for c in cols if c[0].startswith("p:")] + [c for c in cols if c[0].startswith("t:")]


def make_row(spec: FlightSpec, outcome: Outcome, scenario_cols: dict[str, Any],
             params: Sequence[tuple[str, str]]) -> dict[str, Any]:
    """The results row of one flown flight."""
    r = outcome.flight.result
    row: dict[str, Any] = {
        "flight_key": spec.key, "index": spec.index, "condition": spec.condition, "scenario": r.scenario,
        "source": spec.source, "law": spec.law.name, "measurements": spec.measurements, "seed": spec.seed,
        "assumed_hover_thrust": spec.assumed_hover_thrust,
        "landed": r.landed, "collided": r.collided, "touchdown_error_m": r.touchdown_error_m,
        "touchdown_speed_m_s": r.touchdown_speed_m_s,
        "touchdown_vertical_speed_m_s": r.touchdown_vertical_speed_m_s, "time_s": r.time_s,
        "min_clearance_m": r.min_clearance_m, "reason": r.reason.value, "detail": r.detail,
        "wall_s": outcome.wall_s, "cpu_s": outcome.cpu_s,
        "realtime_factor": (r.time_s / outcome.wall_s) if outcome.wall_s > 0 else None,
        "worker": outcome.worker,
    }
    row.update(scenario_cols)
    values = {**{f"p:{k}": v for k, v in spec.params}, **{f"t:{k}": v for k, v in spec.tags}}
    for col, kind in params:
        v = values.get(col)
        row[col] = v if (kind == "float" or v is None) else json.dumps(v, separators=(",", ":"))
    for k, v in row.items():
        if isinstance(v, float) and not math.isfinite(v):
            row[k] = None
    return row


class ResultsStore:
    """Append-only results file (CSV) or dataset (Parquet), resumable."""

    def __init__(self, path: Path, params: Sequence[tuple[str, str]], resume: bool = True) -> None:
        self.path = path
        self.columns = list(BASE_COLUMNS) + list(params)
        self.names = [c for c, _ in self.columns]
        self.kind = "csv" if path.suffix == ".csv" else "parquet"
        self._buffer: list[dict[str, Any]] = []
        self._done: set[str] = set()
        self._last_flush = _now()
        if self.kind == "parquet":
            self._pa, self._pq = _pyarrow()
            self._schema = self._pa.schema([(c, _arrow_type(self._pa, k)) for c, k in self.columns])
        if path.exists() and not resume:
            _remove(path)
        if path.exists():
            self._done = {str(r["flight_key"]) for r in read_rows(path, check_names=self.names)}
        if self.kind == "csv":
            self._open_csv()
        else:
            path.mkdir(parents=True, exist_ok=True)
            self._part = 1 + max((int(p.stem.split("-")[1]) for p in path.glob("part-*.parquet")), default=-1)

    @property
    def done_keys(self) -> set[str]:
        """Keys of the flights already in the file when it was opened."""
        return set(self._done)

    def _open_csv(self) -> None:
        new = not self.path.exists() or self.path.stat().st_size == 0
        if not new:
            _truncate_partial_line(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = self.path.open("a", encoding="utf-8", newline="")
        self._csv = csv.writer(self._fh)
        if new:
            self._csv.writerow(self.names)
            self._fh.flush()

    def append(self, rows: Iterable[dict[str, Any]]) -> None:
        """Add rows; CSV lines are flushed at once, Parquet parts every few thousand rows or seconds."""
        rows = list(rows)
        if self.kind == "csv":
            for row in rows:
                self._csv.writerow([_csv_cell(row.get(c), k) for c, k in self.columns])
            self._fh.flush()
            return
        self._buffer.extend(rows)
        if len(self._buffer) >= PARQUET_FLUSH_ROWS or _now() - self._last_flush >= PARQUET_FLUSH_S:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows (Parquet: as one new part file, atomically)."""
        if self.kind == "csv":
            self._fh.flush()
            return
        self._last_flush = _now()
        if not self._buffer:
            return
        cols = {c: [r.get(c) for r in self._buffer] for c in self.names}
        table = self._pa.table(cols, schema=self._schema)
        final = self.path / f"part-{self._part:06d}.parquet"
        tmp = self.path / f".{final.name}.tmp"
        self._pq.write_table(table, tmp)
        os.replace(tmp, final)
        self._part += 1
        self._buffer = []

    def close(self) -> None:
        """Flush and close."""
        self.flush()
        if self.kind == "csv":
            self._fh.close()


def _now() -> float:
    import time

    return time.monotonic()


def _pyarrow() -> tuple[Any, Any]:
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError:
        raise RuntimeError("Parquet results need pyarrow (pip install 'oflow-landing[cluster]'); "
                           "or give a .csv path") from None
    return pyarrow, pyarrow.parquet


def _arrow_type(pa: Any, kind: str) -> Any:
    return {"str": pa.string(), "json": pa.string(), "int": pa.int64(), "float": pa.float64(),
            "bool": pa.bool_()}[kind]


def _csv_cell(v: Any, kind: str) -> str:
    if v is None:
        return ""
    if kind == "bool":
        return "true" if v else "false"
    if kind == "float":
        return repr(float(v))
    return str(v)


def _from_csv(text: str, kind: str) -> Any:
    if text == "":
        return None if kind != "str" else ""
    if kind == "bool":
        return text == "true"
    if kind == "int":
        return int(text)
    if kind == "float":
        return float(text)
    return text


def _truncate_partial_line(path: Path) -> None:
    """Drop a last line without its newline (a write cut short by a kill)."""
    with path.open("rb+") as fh:
        fh.seek(0, os.SEEK_END)
        size = fh.tell()
        if size == 0:
            return
        fh.seek(size - 1)
        if fh.read(1) == b"\n":
            return
        data = path.read_bytes()
        fh.truncate(data.rfind(b"\n") + 1)


def _remove(path: Path) -> None:
    if path.is_dir():
        for p in path.iterdir():
            p.unlink()
        path.rmdir()
    else:
        path.unlink()


def read_rows(path: Path, check_names: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """Every row of a results file (CSV) or dataset (Parquet), with typed values, in file order.

    ``check_names``: the columns a campaign writes; a file with other columns is refused (it belongs to
    another campaign) rather than resumed.
    """
    kinds = dict(BASE_COLUMNS)
    if path.suffix == ".csv":
        with path.open(encoding="utf-8", newline="") as fh:
            lines = fh.read()
        if lines and not lines.endswith("\n"):
            lines = lines[: lines.rfind("\n") + 1]
        reader = csv.reader(lines.splitlines())
        header = next(reader, None)
        if header is None:
            return []
        _check(path, header, check_names)
        rows = []
        for cells in reader:
            if len(cells) != len(header):
                continue
            row: dict[str, Any] = {}
            for name, text in zip(header, cells, strict=True):
                if name.startswith(("p:", "t:")):
                    row[name] = json.loads(text) if text else None
                else:
                    row[name] = _from_csv(text, kinds.get(name, "str"))
            rows.append(row)
        return rows
    _, pq = _pyarrow()
    parts = sorted(path.glob("part-*.parquet"))
    rows = []
    for part in parts:
        table = pq.read_table(part)
        _check(path, table.column_names, check_names)
        rows.extend(table.to_pylist())
    for row in rows:
        for k, v in row.items():
            if k.startswith(("p:", "t:")) and isinstance(v, str):
                row[k] = json.loads(v)
    return rows


def _check(path: Path, names: Sequence[str], expected: Sequence[str] | None) -> None:
    if expected is not None and list(names) != list(expected):
        raise ValueError(f"{path}: holds the results of another campaign (its columns differ: "
                         f"{sorted(set(names) ^ set(expected))}); give another --out or --fresh")


def json_clean(x: Any) -> Any:
    """A value made JSON-ready: non-finite floats → None, tuples → lists, recursively."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: json_clean(v) for k, v in x.items()}
    if isinstance(x, tuple | list):
        return [json_clean(v) for v in x]
    return x


@dataclass(frozen=True)
class ConditionSummary:
    """Statistics of one condition's flights. Percentiles over the landed flights; NaN when none landed."""

    condition: str
    law: str
    params: dict[str, Any]
    flights: int
    landed: int
    success_rate: float
    success_ci95: tuple[float, float]
    collided: int
    reasons: dict[str, int]
    error_m: dict[str, float]
    speed_m_s: dict[str, float]
    vertical_speed_m_s: dict[str, float]
    mean_time_s: float
    mean_wall_s: float

    def to_json(self) -> dict[str, Any]:
        """JSON-ready (NaN → null)."""
        return {k: json_clean(getattr(self, k)) for k in self.__dataclass_fields__}


PERCENTILES = (50, 90, 99)


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default); (0, 1) for n = 0."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def percentiles(values: Sequence[float]) -> dict[str, float]:
    """p50, p90, p99 and max of values (NaN each when empty)."""
    import numpy as np

    if not values:
        return {**{f"p{q}": math.nan for q in PERCENTILES}, "max": math.nan}
    arr = np.asarray(values, dtype=float)
    out = {f"p{q}": float(np.percentile(arr, q)) for q in PERCENTILES}
    out["max"] = float(arr.max())
    return out


def conditions(rows: Sequence[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Rows grouped by condition, conditions in order of their first flight's index."""
    ordered = sorted(rows, key=lambda r: int(r.get("index") or 0))
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in ordered:
        groups.setdefault(str(r.get("condition") or r.get("law")), []).append(r)
    return groups


def summarize(rows: Sequence[dict[str, Any]]) -> list[ConditionSummary]:
    """One summary per condition."""
    out = []
    for cond, rs in conditions(rows).items():
        landed = [r for r in rs if r["landed"]]
        reasons: dict[str, int] = {}
        for r in rs:
            reasons[str(r["reason"])] = reasons.get(str(r["reason"]), 0) + 1
        params = {k[2:]: v for k, v in rs[0].items() if k.startswith("p:")}
        walls = [r["wall_s"] for r in rs if r.get("wall_s")]
        out.append(ConditionSummary(
            cond, str(rs[0]["law"]), params, len(rs), len(landed), len(landed) / len(rs),
            wilson_interval(len(landed), len(rs)), sum(bool(r["collided"]) for r in rs), reasons,
            percentiles([r["touchdown_error_m"] for r in landed]),
            percentiles([r["touchdown_speed_m_s"] for r in landed]),
            percentiles([r["touchdown_vertical_speed_m_s"] for r in landed]),
            sum(r["time_s"] for r in rs) / len(rs), sum(walls) / len(walls) if walls else math.nan))
    return out


def summary_table(summaries: Sequence[ConditionSummary]) -> str:
    """A fixed-width table, one line per condition."""
    w = max([9] + [len(s.condition) for s in summaries])
    head = (f"{'condition':<{w}} {'flights':>7} {'landed':>7} {'rate':>6} {'95% CI':>13} {'coll':>4} "
            f"{'err p50':>8} {'p90':>7} {'p99':>7} {'v p50':>6} {'p90':>6} {'p99':>6}")
    lines = [head, "-" * len(head)]
    for s in summaries:
        lo, hi = s.success_ci95
        lines.append(
            f"{s.condition:<{w}} {s.flights:>7} {s.landed:>7} {s.success_rate:6.3f} [{lo:5.3f},{hi:5.3f}] "
            f"{s.collided:>4} {s.error_m['p50']:8.3f} {s.error_m['p90']:7.3f} {s.error_m['p99']:7.3f} "
            f"{s.speed_m_s['p50']:6.3f} {s.speed_m_s['p90']:6.3f} {s.speed_m_s['p99']:6.3f}")
    return "\n".join(lines)


def plot_summary(rows: Sequence[dict[str, Any]], out_dir: Path, title: str = "") -> list[Path]:
    """Per condition: success rate with its 95 % interval, and histograms of touchdown error and speed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    out_dir.mkdir(parents=True, exist_ok=True)
    sums = summarize(rows)
    groups = conditions(rows)
    n = len(sums)
    fig, ax = plt.subplots(figsize=(8, 0.35 * n + 1.5))
    y = np.arange(n)
    rates = [s.success_rate for s in sums]
    err = np.array([[s.success_rate - s.success_ci95[0] for s in sums],
                    [s.success_ci95[1] - s.success_rate for s in sums]])
    ax.barh(y, rates, xerr=err, color="tab:green", alpha=0.7, capsize=3)
    ax.set_yticks(y, [s.condition[:60] for s in sums], fontsize=7)
    ax.set_xlim(0, 1.02)
    ax.invert_yaxis()
    ax.set_xlabel("landed (fraction, 95 % Wilson interval)")
    ax.set_title(title or "success rate per condition")
    fig.tight_layout()
    rate_png = out_dir / "success_rate.png"
    fig.savefig(rate_png, dpi=110)
    plt.close(fig)

    shown = list(groups.items())[:24]
    fig, axes = plt.subplots(len(shown), 2, figsize=(9, 1.6 * len(shown) + 0.8), squeeze=False)
    for k, (cond, rs) in enumerate(shown):
        landed = [r for r in rs if r["landed"]]
        for j, (col, label) in enumerate((("touchdown_error_m", "touchdown error (m)"),
                                          ("touchdown_speed_m_s", "touchdown speed (m/s)"))):
            a = axes[k][j]
            vals = [r[col] for r in landed if r[col] is not None]
            if vals:
                a.hist(vals, bins=30, color="tab:blue" if j == 0 else "tab:orange")
            a.set_title(f"{cond[:50]} ({len(landed)}/{len(rs)} landed)", fontsize=7)
            a.tick_params(labelsize=6)
            if k == len(shown) - 1:
                a.set_xlabel(label, fontsize=8)
    fig.tight_layout()
    hist_png = out_dir / "histograms.png"
    fig.savefig(hist_png, dpi=100)
    plt.close(fig)
    return [rate_png, hist_png]


# ---- comparing two campaigns --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Difference:
    """B − A for one statistic, with a 95 % interval."""

    statistic: str
    a: float
    b: float
    diff: float
    ci95: tuple[float, float]

    @property
    def significant(self) -> bool:
        """The interval excludes 0."""
        return self.ci95[0] > 0.0 or self.ci95[1] < 0.0


def newcombe_interval(s_a: int, n_a: int, s_b: int, n_b: int) -> tuple[float, float]:
    """95 % interval of p_b − p_a from the two Wilson intervals (Newcombe's hybrid score method)."""
    pa, pb = s_a / n_a, s_b / n_b
    la, ua = wilson_interval(s_a, n_a)
    lb, ub = wilson_interval(s_b, n_b)
    d = pb - pa
    lo = d - math.sqrt((pb - lb) ** 2 + (ua - pa) ** 2)
    hi = d + math.sqrt((ub - pb) ** 2 + (pa - la) ** 2)
    return (lo, hi)


def bootstrap_difference(a: Sequence[float], b: Sequence[float], q: float, resamples: int = 2000,
                         seed: int = 0) -> tuple[float, tuple[float, float]]:
    """Difference of the q-th percentiles (B − A) and its 95 % percentile-bootstrap interval (seeded)."""
    import numpy as np

    if not a or not b:
        return math.nan, (math.nan, math.nan)
    xa, xb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    rng = np.random.default_rng(seed)
    ia = rng.integers(0, len(xa), size=(resamples, len(xa)))
    ib = rng.integers(0, len(xb), size=(resamples, len(xb)))
    diffs = np.percentile(xb[ib], q, axis=1) - np.percentile(xa[ia], q, axis=1)
    d = float(np.percentile(xb, q) - np.percentile(xa, q))
    return d, (float(np.percentile(diffs, 2.5)), float(np.percentile(diffs, 97.5)))


def compare_rows(a: Sequence[dict[str, Any]], b: Sequence[dict[str, Any]]) -> list[Difference]:
    """Success rate, median touchdown error and p90 touchdown speed, B − A, with 95 % intervals."""
    out = []
    sa, sb = sum(bool(r["landed"]) for r in a), sum(bool(r["landed"]) for r in b)
    if a and b:
        out.append(Difference("success rate", sa / len(a), sb / len(b), sb / len(b) - sa / len(a),
                              newcombe_interval(sa, len(a), sb, len(b))))
    for col, q, label in (("touchdown_error_m", 50, "error p50 (m)"), ("touchdown_error_m", 90, "error p90 (m)"),
                          ("touchdown_speed_m_s", 90, "speed p90 (m/s)")):
        va = [r[col] for r in a if r["landed"] and r[col] is not None]
        vb = [r[col] for r in b if r["landed"] and r[col] is not None]
        d, ci = bootstrap_difference(va, vb, q)
        import numpy as np

        pa = float(np.percentile(va, q)) if va else math.nan
        pb = float(np.percentile(vb, q)) if vb else math.nan
        out.append(Difference(label, pa, pb, d, ci))
    return out


def match_key(row: dict[str, Any]) -> tuple[tuple[str, str], ...]:
    """What two campaigns' conditions are matched on: the grid values, not the law."""
    return tuple(sorted((k, json.dumps(v, sort_keys=True)) for k, v in row.items() if k.startswith("p:")))


def compare_campaigns(a: Sequence[dict[str, Any]], b: Sequence[dict[str, Any]]
                      ) -> list[tuple[str, int, int, list[Difference]]]:
    """(label, flights A, flights B, differences) overall and for each grid point both campaigns have."""
    out = [("all flights", len(a), len(b), compare_rows(a, b))]
    ga: dict[Any, list[dict[str, Any]]] = {}
    gb: dict[Any, list[dict[str, Any]]] = {}
    for r in a:
        ga.setdefault(match_key(r), []).append(r)
    for r in b:
        gb.setdefault(match_key(r), []).append(r)
    common = [k for k in ga if k in gb and k]
    if len(common) > 1 or (len(common) == 1 and (len(ga) > 1 or len(gb) > 1)):
        for k in common:
            label = " ".join(f"{name[2:]}={v}" for name, v in k)
            out.append((label, len(ga[k]), len(gb[k]), compare_rows(ga[k], gb[k])))
    return out


def comparison_table(name_a: str, name_b: str, comp: Sequence[tuple[str, int, int, list[Difference]]]) -> str:
    """The comparison as text; ``*`` marks a difference whose 95 % interval excludes 0."""
    lines = [f"A = {name_a}", f"B = {name_b}", ""]
    for label, na, nb, diffs in comp:
        lines.append(f"{label} (A {na} flights, B {nb})")
        for d in diffs:
            mark = "*" if d.significant else " "
            lines.append(f"  {d.statistic:<16} A {d.a:8.4f}  B {d.b:8.4f}  B-A {d.diff:+8.4f}  "
                         f"95% CI [{d.ci95[0]:+.4f}, {d.ci95[1]:+.4f}] {mark}")
    return "\n".join(lines)
