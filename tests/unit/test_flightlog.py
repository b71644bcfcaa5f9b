"""The per-tick flight log (offboard/flightlog.py): round trip, NaN, awkward strings, bad files."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from offboard.config import load_law
from offboard.flightlog import COLUMNS, MAGIC, FlightLogError, FlightLogWriter, TickRecord, read_flight_log, tick_record
from offboard.hover import HoverThrustEstimator
from offboard.measurements import Measurements
from offboard.pipeline import Pipeline, PipelineConfig


def _record(i: int, **kw) -> TickRecord:
    base = dict(time_s=10.0 + 0.02 * i, wall_time_s=1.7e9 + 0.02 * i + 1e-6, phase="fly", law_mode="track",
                target_n=0.1, target_e=-0.2, target_d=math.sqrt(0.95), target_source="detected",
                target_age_s=0.0, w_n=0.01 * i, w_e=1.0 / 3.0, w_d=0.7, n_obstacles=i % 3, est_status="",
                est_tracks=120 + i, accel_cmd_n=0.5, accel_cmd_e=-0.25, accel_cmd_d=1.25e-7, thrust=0.4999,
                q_w=0.99, q_x=0.01, q_y=-0.02, q_z=0.1, roll_deg=1.5, pitch_deg=-2.5, yaw_deg=30.0,
                saturated=i % 2 == 1, hover_thrust=0.55, hover_thrust_var=1.5e-5, hover_valid=True,
                drag_beta_m_s=7.25, drag_valid=i % 3 == 0,
                frame_latency_ms=12.5, frame_age_ms=40.25)
    base.update(kw)
    return TickRecord(**base)


def test_a_log_round_trips_exactly_with_types_per_column(tmp_path):
    path = tmp_path / "f.csv"
    records = [_record(i) for i in range(120)]
    with FlightLogWriter(path, flush_every=7) as w:
        for r in records:
            w.write(r)
    assert w.rows == 120
    cols = read_flight_log(path)
    assert tuple(cols) == COLUMNS
    for name in COLUMNS:
        assert len(cols[name]) == 120
    assert cols["time_s"].dtype == np.float64 and cols["n_obstacles"].dtype == np.int64
    assert cols["saturated"].dtype == bool and cols["phase"].dtype.kind == "U"
    for i, r in enumerate(records):  # floats exactly (repr round-trips), ints, bools, strings
        assert tuple(cols[name][i].item() for name in COLUMNS) == tuple(getattr(r, n) for n in COLUMNS)


def test_nan_and_missing_values_come_back_as_nan(tmp_path):
    path = tmp_path / "f.csv"
    with FlightLogWriter(path) as w:
        w.write(TickRecord(time_s=1.0, wall_time_s=2.0, phase="cut", law_mode=""))
        w.write(_record(1, w_n=math.nan, thrust=math.inf, hover_thrust=-math.inf))
    cols = read_flight_log(path)
    assert math.isnan(cols["target_n"][0]) and math.isnan(cols["frame_age_ms"][0])
    assert cols["law_mode"][0] == "" and cols["target_source"][0] == ""
    assert math.isnan(cols["w_n"][1]) and cols["thrust"][1] == math.inf and cols["hover_thrust"][1] == -math.inf


def test_strings_with_commas_quotes_and_line_breaks_survive(tmp_path):
    path = tmp_path / "f.csv"
    nasty = 'ground fit: 3 inliers, need 8; "rank" low\nsecond line'
    with FlightLogWriter(path) as w:
        w.write(_record(0, est_status=nasty, target_source="a,b"))
        w.write(_record(1))
    cols = read_flight_log(path)
    assert cols["est_status"][0] == nasty and cols["target_source"][0] == "a,b"
    assert cols["est_status"][1] == "" and cols["time_s"][1] == pytest.approx(10.02)


def test_the_file_is_plain_csv_with_a_version_line(tmp_path):
    path = tmp_path / "f.csv"
    with FlightLogWriter(path) as w:
        for i in range(3):
            w.write(_record(i))
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines[0].startswith(MAGIC)
    assert lines[1].split(",") == list(COLUMNS)
    rows = list(csv.reader(lines[2:]))
    assert len(rows) == 3 and all(len(r) == len(COLUMNS) for r in rows)
    # numpy's own reader takes the numeric columns as they are
    a = np.genfromtxt(path, delimiter=",", skip_header=1, names=True, usecols=("time_s", "thrust", "saturated"))
    assert a["time_s"].tolist() == pytest.approx([10.0, 10.02, 10.04]) and a["saturated"].tolist() == [0, 1, 0]


def test_rows_are_flushed_every_n_and_a_cut_off_last_row_is_dropped(tmp_path):
    path = tmp_path / "f.csv"
    w = FlightLogWriter(path, flush_every=5)
    for i in range(12):
        w.write(_record(i))
    assert len(read_flight_log(path)["time_s"]) == 10  # two flushes of 5; two rows still buffered
    w.close()
    w.write(_record(99))
    assert w.dropped == 1 and len(read_flight_log(path)["time_s"]) == 12
    text = path.read_text(encoding="utf-8")
    path.write_text(text + text.splitlines()[-1][:40], encoding="utf-8")  # a crash in the middle of a row
    assert len(read_flight_log(path)["time_s"]) == 12


def test_files_that_are_not_flight_logs_are_refused_with_the_reason(tmp_path):
    path = tmp_path / "f.csv"
    path.write_text("a,b\n1,2\n", encoding="utf-8")
    with pytest.raises(FlightLogError, match="line 1: not a flight log"):
        read_flight_log(path)
    path.write_text("# oflow-flightlog v9\na\n1\n", encoding="utf-8")
    with pytest.raises(FlightLogError, match="version 'v9'"):
        read_flight_log(path)
    path.write_text(f"{MAGIC}\ntime_s,phase\n1.0,fly\n2.0,fly,extra\n3.0,fly\n", encoding="utf-8")
    with pytest.raises(FlightLogError, match="row 2: 3 cells"):
        read_flight_log(path)
    path.write_text(f"{MAGIC}\ntime_s,n_obstacles\n1.0,two\n", encoding="utf-8")
    with pytest.raises(FlightLogError, match="n_obstacles"):
        read_flight_log(path)
    with pytest.raises(FlightLogError, match="cannot read"):
        read_flight_log(tmp_path / "missing.csv")


def test_unknown_columns_are_kept(tmp_path):
    path = tmp_path / "f.csv"
    path.write_text(f"{MAGIC}\ntime_s,battery_v,note\n1.0,15.2,ok\n2.0,nan,low\n", encoding="utf-8")
    cols = read_flight_log(path)
    assert cols["battery_v"].dtype == np.float64 and math.isnan(cols["battery_v"][1])
    assert cols["note"].tolist() == ["ok", "low"]


def test_a_write_error_stops_the_writer_without_raising(tmp_path):
    path = tmp_path / "f.csv"
    w = FlightLogWriter(path, flush_every=1)

    class Broken:
        def writerow(self, row):
            raise OSError(28, "No space left on device")

    w._csv = Broken()  # type: ignore[assignment]
    w.write(_record(0))
    assert w.failed and w.dropped == 1
    w.write(_record(1))
    w.close()
    assert w.dropped == 2


def test_a_pipeline_tick_becomes_a_record():
    est = HoverThrustEstimator(0.5)
    p = Pipeline(PipelineConfig(load_law("product"), 0.5, 30.0), hover=est)
    tick = p.control(Measurements(3.0, (0.6, 0.0, 0.8), (0.1, 0.0, 0.2)))
    r = tick_record(tick, wall_time_s=5.0, frame_latency_ms=8.0, frame_age_ms=30.0, hover=est)
    assert (r.time_s, r.phase, r.law_mode) == (3.0, "fly", "track")
    assert (r.target_n, r.target_d, r.w_d) == (0.6, 0.8, 0.2)
    assert tick.law is not None and r.accel_cmd_d == tick.law.accel_ned_m_s2[2]
    assert r.thrust == tick.setpoint.thrust and r.yaw_deg == pytest.approx(30.0)
    assert r.hover_thrust == 0.5 and r.hover_thrust_var == est.variance and not r.hover_valid
    assert r.est_status == "" and r.est_tracks == 0 and math.isnan(r.target_age_s)  # no vision diagnostics
    blind = tick_record(p.control(Measurements(3.02, None, None)), wall_time_s=5.02)
    assert math.isnan(blind.target_n) and math.isnan(blind.w_n) and blind.law_mode == "blind"
    assert math.isnan(blind.hover_thrust_var)
