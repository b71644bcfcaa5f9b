"""The client's per-tick flight log: one row per control tick, in a CSV that numpy and pandas read.

Format (version 1):
- line 1: ``# oflow-flightlog v1`` and a short description (a comment: skip it);
- line 2: the header, the column names of ``TickRecord`` in order (``COLUMNS``);
- one row per control tick, comma-separated, RFC 4180 quoting (a string with a comma, a quote or a line
  break is quoted, quotes doubled). Floats in SI units as Python's ``repr`` writes them (round-trip exact),
  ``nan`` for a missing value; booleans as 0/1; strings as they are ("" for none).

Reading: ``read_flight_log(path)`` gives a dict of numpy arrays (float64, int64, bool or str per column);
``pandas.read_csv(path, skiprows=1)`` gives the same table; ``numpy.genfromtxt(path, delimiter=",",
skip_header=1, names=True, usecols=(...))`` reads the numeric columns (numpy's reader does not unquote).

Times: ``time_s`` is the autopilot's boot clock at the frame the tick used (s); ``wall_time_s`` the client's
wall clock when the setpoint was handed over (s since the Unix epoch). Vectors are NED, body FRD, angles in
degrees as the names say. Writing never raises into the flight: an I/O error is logged once and the writer
stops (``failed``), rows after ``close`` are dropped (``dropped``).
"""

from __future__ import annotations

import contextlib
import csv
import io
import logging
import math
from dataclasses import astuple, dataclass, fields
from pathlib import Path
from types import TracebackType
from typing import Any, TextIO

import numpy as np
from numpy.typing import NDArray

from offboard.drag import DragEstimator
from offboard.hover import HoverThrustEstimator
from offboard.pipeline import Tick

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
MAGIC = f"# oflow-flightlog v{FORMAT_VERSION}"
FLUSH_EVERY_ROWS = 50
NAN = math.nan


class FlightLogError(ValueError):
    """A file that is not a flight log this reader understands (the message names the file and the line)."""


@dataclass(frozen=True, slots=True)
class TickRecord:
    """One control tick. NaN for a number that is missing (no target, no flow, no estimate)."""

    time_s: float  # autopilot boot clock of the frame (s)
    wall_time_s: float  # client wall clock at the setpoint's hand-over (s, Unix epoch)
    phase: str  # the pipeline's phase (fly, cut, landed)
    law_mode: str  # track, hold, descend, acquire, search, blind ("" while the thrust is cut)
    target_n: float = NAN  # target bearing b, NED unit vector
    target_e: float = NAN
    target_d: float = NAN
    target_source: str = ""  # where the bearing came from (detected, propagated, ...)
    target_age_s: float = NAN  # since the target was last decoded (s)
    w_n: float = NAN  # w = v/h, NED (1/s)
    w_e: float = NAN
    w_d: float = NAN
    n_obstacles: int = 0
    est_status: str = ""  # the estimator's status ("" normal, else why w is missing)
    est_tracks: int = 0  # feature tracks of the frame
    accel_cmd_n: float = NAN  # the law's acceleration (NED, m/s², gravity excluded)
    accel_cmd_e: float = NAN
    accel_cmd_d: float = NAN
    thrust: float = NAN  # normalized thrust sent (0..1)
    q_w: float = NAN  # attitude setpoint sent (FRD→NED)
    q_x: float = NAN
    q_y: float = NAN
    q_z: float = NAN
    roll_deg: float = NAN
    pitch_deg: float = NAN
    yaw_deg: float = NAN
    saturated: bool = False  # a thrust or tilt limit changed the law's request
    hover_thrust: float = NAN  # the hover thrust the setpoint used
    hover_thrust_var: float = NAN  # its estimator's variance (NaN without estimator)
    hover_valid: bool = False
    drag_beta_m_s: float = NAN  # the drag filter's β = (c/m)·h (m/s; NaN without it, offboard/drag.py)
    drag_valid: bool = False  # its vertical drag is being taken out of the hover-thrust estimator's samples
    frame_latency_ms: float = NAN  # frame arrival → setpoint handed over (client wall clock)
    frame_age_ms: float = NAN  # autopilot now − the frame's stamp (autopilot clock)


COLUMNS: tuple[str, ...] = tuple(f.name for f in fields(TickRecord))
_KINDS: dict[str, str] = {f.name: str(f.type) for f in fields(TickRecord)}


def tick_record(tick: Tick, wall_time_s: float, frame_latency_ms: float = NAN, frame_age_ms: float = NAN,
                hover: HoverThrustEstimator | None = None, drag: DragEstimator | None = None) -> TickRecord:
    """The log row of one pipeline tick; the client adds its clocks and, if it estimates, the hover-thrust
    estimator and the drag filter."""
    m, d, sp, out = tick.measurements, tick.diagnostics, tick.setpoint, tick.law
    b = m.target_bearing_ned if m.target_bearing_ned is not None else (NAN, NAN, NAN)
    w = m.w_ned_1_s if m.w_ned_1_s is not None else (NAN, NAN, NAN)
    a = out.accel_ned_m_s2 if out is not None else (NAN, NAN, NAN)
    return TickRecord(
        time_s=tick.time_s, wall_time_s=wall_time_s, phase=tick.phase.value,
        law_mode=out.mode.value if out is not None else "",
        target_n=b[0], target_e=b[1], target_d=b[2],
        target_source=d.target_source.value if d is not None else "",
        target_age_s=d.target_age_s if d is not None else NAN,
        w_n=w[0], w_e=w[1], w_d=w[2], n_obstacles=len(m.obstacles),
        est_status=d.status if d is not None else "", est_tracks=len(d.track_ids) if d is not None else 0,
        accel_cmd_n=a[0], accel_cmd_e=a[1], accel_cmd_d=a[2], thrust=sp.thrust,
        q_w=sp.q_wxyz[0], q_x=sp.q_wxyz[1], q_y=sp.q_wxyz[2], q_z=sp.q_wxyz[3],
        roll_deg=sp.roll_deg, pitch_deg=sp.pitch_deg, yaw_deg=sp.yaw_deg, saturated=sp.saturated,
        hover_thrust=tick.hover_thrust,
        hover_thrust_var=hover.variance if hover is not None else NAN,
        hover_valid=hover.valid if hover is not None else False,
        drag_beta_m_s=drag.beta_m_s if drag is not None else NAN,
        drag_valid=drag.valid if drag is not None else False,
        frame_latency_ms=frame_latency_ms, frame_age_ms=frame_age_ms,
    )


def _cell(value: Any) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if math.isnan(value) else repr(value))
    return str(value)


class FlightLogWriter:
    """Appends TickRecords to a CSV flight log (see the module docstring). Use as a context manager.

    ``flush_every``: rows between flushes, so that a crash loses at most that many.
    """

    def __init__(self, path: Path | str, flush_every: int = FLUSH_EVERY_ROWS) -> None:
        self.path = Path(path)
        self.flush_every = max(1, flush_every)
        self.rows = 0
        self.dropped = 0
        self.failed = False
        self._pending = 0
        self._file: TextIO | None = self.path.open("w", encoding="utf-8", newline="")
        self._csv = csv.writer(self._file, lineterminator="\n")
        self._file.write(f"{MAGIC} (CSV, one row per control tick, SI units; offboard/flightlog.py)\n")
        self._csv.writerow(COLUMNS)
        self._file.flush()

    def write(self, record: TickRecord) -> None:
        """One row; never raises for I/O (see ``failed``)."""
        if self._file is None:
            self.dropped += 1
            return
        try:
            self._csv.writerow([_cell(v) for v in astuple(record)])
            self.rows += 1
            self._pending += 1
            if self._pending >= self.flush_every:
                self._file.flush()
                self._pending = 0
        except OSError as exc:
            log.warning("flight log %s: writing failed (%s); no more rows are written", self.path, exc)
            self.failed = True
            self.dropped += 1
            self._close_quietly()

    def flush(self) -> None:
        """Push buffered rows to the file."""
        if self._file is not None:
            try:
                self._file.flush()
                self._pending = 0
            except OSError as exc:
                log.warning("flight log %s: flush failed (%s)", self.path, exc)
                self.failed = True
                self._close_quietly()

    def _close_quietly(self) -> None:
        f, self._file = self._file, None
        if f is not None:
            with contextlib.suppress(OSError):
                f.close()

    def close(self) -> None:
        """Flush and close; later rows are dropped."""
        self.flush()
        self._close_quietly()

    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def _column(name: str, cells: list[str], source: str) -> NDArray[Any]:
    kind = _KINDS.get(name)
    try:
        if kind == "float" or (kind is None and all(_is_number(c) for c in cells)):
            return np.array([float(c) if c != "" else NAN for c in cells], dtype=np.float64)
        if kind == "int":
            return np.array([int(c) for c in cells], dtype=np.int64)
        if kind == "bool":
            return np.array([c == "1" for c in cells], dtype=bool)
    except ValueError as exc:
        raise FlightLogError(f"{source}: column {name!r}: {exc}") from None
    return np.array(cells, dtype=str)


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def read_flight_log(path: Path | str) -> dict[str, NDArray[Any]]:
    """Every column of a flight log as a numpy array, in file order (the file may end mid-flight).

    Columns this version does not know are kept: float when every cell is a number, else str. A file
    without the version line or header, of another version, or with a row of the wrong width raises
    FlightLogError naming the file and the line.
    """
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise FlightLogError(f"{source}: cannot read: {exc}") from exc
    first, _, rest = text.partition("\n")
    if not first.startswith("# oflow-flightlog v"):
        raise FlightLogError(f"{source}: line 1: not a flight log (expected {MAGIC!r})")
    version = first.split()[2] if len(first.split()) > 2 else ""
    if version != f"v{FORMAT_VERSION}":
        raise FlightLogError(f"{source}: line 1: flight log version {version!r}, this reader knows v{FORMAT_VERSION}")
    rows = list(csv.reader(io.StringIO(rest)))
    if not rows:
        raise FlightLogError(f"{source}: line 2: no header")
    header, body = rows[0], rows[1:]
    if body and body[-1] == []:
        body.pop()
    if body and len(body[-1]) < len(header):
        # A log cut off mid-row (the client stopped between flushes): the rows before it stand.
        log.warning("%s: the last row is incomplete (%d of %d cells); dropped", source, len(body[-1]), len(header))
        body.pop()
    for i, row in enumerate(body):
        if len(row) != len(header):
            raise FlightLogError(f"{source}: row {i + 1}: {len(row)} cells, the header has {len(header)}")
    return {name: _column(name, [row[j] for row in body], source) for j, name in enumerate(header)}
