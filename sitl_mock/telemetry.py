"""Which telemetry the mock sends, how often, and what goes in each message (pure; no codec, no clock).

``TelemetrySchedule`` holds one interval per stream (in the mock's boot clock, so ``--speed`` scales the wall
rate with the simulation, as PX4 in lockstep does) and answers SET_MESSAGE_INTERVAL. ``build`` turns a
``Snapshot`` of the vehicle and the autopilot into an ``OutMsg`` — the MAVLink message name and its field
values in MAVLink units — which ``mavlink_io`` encodes. Sensor models that PX4 SITL gets from its simulator
(IMU with the vehicle's gyro noise and bias, barometer, magnetometer, a battery) are here too.

Frames and units follow MAVLink: local NED m and m/s, body FRD rad/s, degE7, mm, cm/s, cdeg; time stamps
are the mock's boot clock (``time_boot_ms`` and boot-µs ``time_usec``, as PX4 sends). The local frame
(LOCAL_POSITION_NED, ODOMETRY, HOME_POSITION x/y/z) has its origin at home — the camera's resting point on
the ground below the spawn — as PX4's EKF origin is where the vehicle booted, so a landed vehicle reads
z = 0 and relative_alt = 0 before its first flight.

Position telemetry (LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ODOMETRY's position and velocity, VFR_HUD,
ALTITUDE) carries the estimator model's error (``Snapshot.estimate``, ``sitl_mock.estimator_model``; zero
at ``Fidelity.IDEAL``); GPS_RAW_INT is the simulated receiver (``Snapshot.gps``). Attitude, rates and
HIL_STATE_QUATERNION (SIH's ground truth, sent only on request) are true. Two time stamps mirror the
reference PX4 build (main 02e73e3b6f with SIH) at ``Fidelity.PX4``: HIL_STATE_QUATERNION.time_usec is 0
(PX4's stream never fills it) and GPS_RAW_INT.time_usec is 0 (SIH's GPS has no UTC time, and PX4 then
sends its UTC time, 0); at ``Fidelity.IDEAL`` both carry the boot time.
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from sitl_mock.autopilot import Autopilot
from sitl_mock.estimator_model import ZERO_ERROR, EstimatorError, GpsFix, estimated
from sitl_mock.fidelity import Fidelity
from sitl_mock.geodesy import GeoOrigin
from sitl_mock.geometry import Vec3, euler_from_quat, rotate_inverse
from sitl_mock.px4_params import ParamSpec, ParamType
from sitl_mock.vehicle import VehicleCommand, VehicleParams, VehicleState

# MAVLink message ids (common.xml) of what the mock can stream or send on request.
MSG_IDS: dict[str, int] = {
    "HEARTBEAT": 0,
    "SYS_STATUS": 1,
    "SYSTEM_TIME": 2,
    "PING": 4,
    "GPS_RAW_INT": 24,
    "SCALED_PRESSURE": 29,
    "ATTITUDE": 30,
    "ATTITUDE_QUATERNION": 31,
    "LOCAL_POSITION_NED": 32,
    "GLOBAL_POSITION_INT": 33,
    "GPS_GLOBAL_ORIGIN": 49,
    "VFR_HUD": 74,
    "ATTITUDE_TARGET": 83,
    "HIGHRES_IMU": 105,
    "TIMESYNC": 111,
    "HIL_STATE_QUATERNION": 115,
    "SERVO_OUTPUT_RAW": 36,
    "DISTANCE_SENSOR": 132,
    "ALTITUDE": 141,
    "BATTERY_STATUS": 147,
    "AUTOPILOT_VERSION": 148,
    "ESTIMATOR_STATUS": 230,
    "VIBRATION": 241,
    "HOME_POSITION": 242,
    "EXTENDED_SYS_STATE": 245,
    "ODOMETRY": 331,
}
MSG_NAMES: dict[int, str] = {v: k for k, v in MSG_IDS.items()}

# PX4's default streams on the offboard-API link (mavlink_main.cpp, MAVLINK_MODE_ONBOARD, which PX4 SITL
# starts on the 14540 link), those of them SIH publishes and pymavlink 2.4.50's common dialect has (Hz).
# GPS_RAW_INT is "unlimited" there, i.e. every GPS sample: SIH's GPS runs at 8 Hz. Used at Fidelity.PX4;
# configs/mock.yaml holds the same table.
PX4_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "TIMESYNC": 10.0,
    "HIGHRES_IMU": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "ATTITUDE": 100.0,
    "ALTITUDE": 10.0,
    "DISTANCE_SENSOR": 10.0,
    "ODOMETRY": 30.0,
    "ATTITUDE_QUATERNION": 50.0,
    "ATTITUDE_TARGET": 10.0,
    "BATTERY_STATUS": 0.5,
    "ESTIMATOR_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 5.0,
    "GLOBAL_POSITION_INT": 50.0,
    "GPS_GLOBAL_ORIGIN": 1.0,
    "GPS_RAW_INT": 8.0,
    "HOME_POSITION": 0.5,
    "PING": 1.0,
    "SCALED_PRESSURE": 1.0,
    "SERVO_OUTPUT_RAW": 10.0,
    "SYS_STATUS": 5.0,
    "SYSTEM_TIME": 1.0,
    "VFR_HUD": 10.0,
    "VIBRATION": 0.5,
}

# The mock's original stream set (Fidelity.IDEAL); configs/mock.yaml overrides both tables.
DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 2.0,
    "SYSTEM_TIME": 1.0,
    "ATTITUDE": 100.0,
    "ATTITUDE_QUATERNION": 100.0,
    "LOCAL_POSITION_NED": 50.0,
    "GLOBAL_POSITION_INT": 10.0,
    "HIGHRES_IMU": 100.0,
    "BATTERY_STATUS": 1.0,
    "HOME_POSITION": 0.5,
    "EXTENDED_SYS_STATE": 5.0,
    "ODOMETRY": 30.0,
}

MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_PX4 = 12
PX4_VERSION = (1, 14, 0)  # reported in AUTOPILOT_VERSION; MAVSDK reads it, nothing depends on it

# SYS_STATUS sensor bits (MAV_SYS_STATUS_SENSOR): gyro, accel, mag, baro, GPS, rate/attitude/yaw/z/xy
# control, motor outputs, AHRS, battery, pre-arm check.
SENSOR_BITS = (1 | 2 | 4 | 8 | 32 | 1024 | 2048 | 4096 | 8192 | 16384 | 32768 | 0x200000 | 0x2000000
               | 0x10000000)
# MAV_PROTOCOL_CAPABILITY: MISSION_FLOAT, PARAM_FLOAT, MISSION_INT, COMMAND_INT, PARAM_ENCODE_BYTEWISE, FTP (32:
# PX4 sets it; the mock answers FTP as PX4 answers for files it does not have, sitl_mock/ftp.py),
# SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED, FLIGHT_TERMINATION, MAVLINK2.
CAPABILITIES = 1 | 2 | 4 | 8 | 16 | 32 | 64 | 128 | 2048 | 8192

_MAG_FIELD_NED_GAUSS: Vec3 = (0.21, 0.015, 0.43)  # roughly Zurich, where PX4 SITL's default home is
_SEA_LEVEL_PA = 101325.0
_ACCEL_NOISE_M_S2 = 0.05  # jMAVSim's accelerometer noise
_GPS_SATELLITES = 10  # SIM_GPS_USED
_GPS_HDOP, _GPS_VDOP, _GPS_EPH_M, _GPS_EPV_M, _GPS_SPEED_VAR = 0.7, 1.1, 0.9, 1.78, 0.4  # sensor_gps_sim's
# ESTIMATOR_STATUS flags of a healthy EKF2 with GPS: attitude, horizontal and vertical velocity, relative
# and absolute horizontal position, absolute vertical position, predicted horizontal position (rel, abs).
_EKF_FLAGS = 1 | 2 | 4 | 8 | 16 | 32 | 256 | 512
_EKF_POS_HORIZ_ACC_M, _EKF_POS_VERT_ACC_M = 0.5, 0.8


def pressure_pa(alt_amsl_m: float) -> float:
    """Static pressure (Pa) of the standard atmosphere at an altitude above mean sea level."""
    return float(_SEA_LEVEL_PA * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588)


class TelemetrySchedule:
    """Per-stream intervals (µs of the boot clock) and the next due time of each."""

    def __init__(self, rates_hz: Mapping[str, float]) -> None:
        unknown = sorted(set(rates_hz) - set(MSG_IDS))
        if unknown:
            raise ValueError(f"no telemetry stream named {unknown[0]!r}")
        self._default_us: dict[str, int] = {}
        for name, hz in rates_hz.items():
            if not math.isfinite(hz) or hz < 0.0:
                raise ValueError(f"rate of {name} must be >= 0 Hz, got {hz}")
            if hz > 0.0:
                self._default_us[name] = round(1e6 / hz)
        self._interval_us: dict[str, int] = dict(self._default_us)
        self._next_us: dict[str, int] = {}

    def interval_us(self, name: str) -> int | None:
        """The current interval of a stream, None when off."""
        return self._interval_us.get(name)

    def set_interval(self, message_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL: −1 stops, 0 restores the default, > 0 sets; False for unknown messages."""
        name = MSG_NAMES.get(message_id)
        if name is None or name == "AUTOPILOT_VERSION" or not math.isfinite(interval_us):
            return False
        if interval_us < 0.0:
            self._interval_us.pop(name, None)
        elif interval_us == 0.0:
            if name in self._default_us:
                self._interval_us[name] = self._default_us[name]
            else:
                self._interval_us.pop(name, None)
        else:
            self._interval_us[name] = max(1000, round(interval_us))  # at most 1 kHz
        self._next_us.pop(name, None)
        return True

    def due(self, now_us: int) -> list[str]:
        """The streams to send at ``now_us``; each is then scheduled one interval later (no bursts after a
        stall: a stream that fell behind by more than an interval restarts from now)."""
        out: list[str] = []
        for name, interval in self._interval_us.items():
            nxt = self._next_us.get(name, now_us)
            if now_us >= nxt:
                out.append(name)
                nxt += interval
                if nxt <= now_us:
                    nxt = now_us + interval
                self._next_us[name] = nxt
        return out


@dataclass(frozen=True)
class ImuSample:
    """One IMU reading, body FRD: specific force (m/s²), gyro (rad/s, with noise and bias), mag (gauss)."""

    accel_m_s2: Vec3
    gyro_rad_s: Vec3
    mag_gauss: Vec3
    pressure_hpa: float
    pressure_alt_m: float
    temperature_c: float


class ImuModel:
    """Makes IMU readings from the true state: gyro = rate + bias + N(0, σ) (the vehicle's σ and bias)."""

    def __init__(self, params: VehicleParams, rng: random.Random) -> None:
        self._params = params
        self._rng = rng
        self._last: tuple[float, Vec3] | None = None
        self._accel_ned: Vec3 = (0.0, 0.0, 0.0)

    def observe(self, state: VehicleState) -> None:
        """Feed every physics state, so the acceleration (a finite difference of velocity) is current."""
        if self._last is not None:
            t0, v0 = self._last
            dt = state.time_s - t0
            if dt > 0.0:
                v = state.velocity_ned_m_s
                self._accel_ned = ((v[0] - v0[0]) / dt, (v[1] - v0[1]) / dt, (v[2] - v0[2]) / dt)
        self._last = (state.time_s, state.velocity_ned_m_s)

    def sample(self, state: VehicleState, origin_alt_amsl_m: float) -> ImuSample:
        """A reading at the state's instant."""
        p, g = self._params, self._params.gravity_m_s2
        a = self._accel_ned
        f_body = rotate_inverse(state.attitude_q, (a[0], a[1], a[2] - g))
        n = self._rng.gauss
        accel = tuple(f + n(0.0, _ACCEL_NOISE_M_S2) for f in f_body)
        gyro = tuple(state.rate_body_rad_s[i] + p.gyro_bias_rad_s[i] + n(0.0, p.gyro_noise_rad_s)
                     for i in range(3))
        mag = rotate_inverse(state.attitude_q, _MAG_FIELD_NED_GAUSS)
        alt = origin_alt_amsl_m - state.position_ned_m[2]
        return ImuSample((accel[0], accel[1], accel[2]), (gyro[0], gyro[1], gyro[2]), mag,
                         pressure_pa(alt) / 100.0, alt, 25.0)

    @property
    def accel_ned_m_s2(self) -> Vec3:
        """The latest true acceleration (NED m/s², finite difference of the velocity)."""
        return self._accel_ned


class BatteryModel:
    """A 4S LiPo drained by the motors: current ≈ idle + k·thrust^1.5 (a hover draws ``hover_current_a``)."""

    CELLS = 4
    CAPACITY_MAH = 5000.0
    IDLE_CURRENT_A = 0.5
    HOVER_CURRENT_A = 12.0

    def __init__(self, hover_thrust: float) -> None:
        self._k = (self.HOVER_CURRENT_A - self.IDLE_CURRENT_A) / hover_thrust ** 1.5
        self.consumed_mah = 0.0
        self.current_a = 0.0

    def update(self, thrust: float, armed: bool, dt_s: float) -> None:
        """Integrate the draw over one tick (thrust normalized 0..1)."""
        self.current_a = (self.IDLE_CURRENT_A + self._k * max(0.0, thrust) ** 1.5) if armed else 0.1
        self.consumed_mah += self.current_a * dt_s / 3.6

    @property
    def remaining(self) -> float:
        """Charge left, 0..1."""
        return max(0.0, 1.0 - self.consumed_mah / self.CAPACITY_MAH)

    @property
    def cell_voltage_v(self) -> float:
        """Open-circuit cell voltage (3.5 V empty … 4.2 V full) minus a 15 mΩ-per-cell sag."""
        return 3.5 + 0.7 * self.remaining - 0.015 * self.current_a


@dataclass(frozen=True)
class Snapshot:
    """Everything a message can need at one instant (boot clock µs)."""

    time_us: int
    unix_time_us: int
    state: VehicleState
    autopilot: Autopilot
    origin: GeoOrigin
    home_ned_m: Vec3  # true (scenario-frame) NED of home, the origin of the local frame
    imu: ImuSample | None  # drawn only for HIGHRES_IMU (each draw consumes noise)
    battery: BatteryModel
    errors_comm: int
    estimate: EstimatorError = ZERO_ERROR  # the position estimate's error (zero: telemetry = truth)
    gps: GpsFix | None = None  # drawn only for GPS_RAW_INT
    command: VehicleCommand | None = None  # what the autopilot commanded at the last tick (ATTITUDE_TARGET)
    distance_m: float | None = None  # the downward distance sensor's reading (m), None without one
    accel_ned_m_s2: Vec3 = (0.0, 0.0, 0.0)  # true acceleration (HIL_STATE_QUATERNION)
    fidelity: Fidelity = Fidelity.IDEAL


@dataclass(frozen=True)
class OutMsg:
    """A message to encode: the MAVLink name and its encoder's keyword arguments."""

    name: str
    fields: dict[str, Any]


def heartbeat(ap: Autopilot) -> OutMsg:
    """HEARTBEAT: PX4 autopilot, quadrotor, base_mode and PX4 custom_mode."""
    return OutMsg("HEARTBEAT", {
        "type": MAV_TYPE_QUADROTOR, "autopilot": MAV_AUTOPILOT_PX4, "base_mode": ap.base_mode,
        "custom_mode": ap.mode.custom_mode, "system_status": ap.system_status, "mavlink_version": 3,
    })


def autopilot_version(uid: int) -> OutMsg:
    """AUTOPILOT_VERSION with the capability bits the mock honours (parameters encoded bytewise)."""
    major, minor, patch = PX4_VERSION
    return OutMsg("AUTOPILOT_VERSION", {
        "capabilities": CAPABILITIES, "flight_sw_version": (major << 24) | (minor << 16) | (patch << 8) | 255,
        "middleware_sw_version": 0, "os_sw_version": 0, "board_version": 0,
        "flight_custom_version": [0] * 8, "middleware_custom_version": [0] * 8, "os_custom_version": [0] * 8,
        "vendor_id": 0, "product_id": 0, "uid": uid,
    })


def param_value(s: ParamSpec, value: float | int, count: int, index: int) -> OutMsg:
    """PARAM_VALUE; INT32 values are put bytewise into the float field, as PX4 does."""
    wire = float(value)
    if s.type is ParamType.INT32:
        wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return OutMsg("PARAM_VALUE", {"param_id": s.name, "param_value": wire, "param_type": s.type.value,
                                  "param_count": count, "param_index": index})


def decode_param_wire(value: float, param_type: int) -> float:
    """The number a PARAM_SET carries: INT32 (and smaller ints) bytewise in the float, REAL32 as is."""
    if param_type in (1, 2, 3, 4, 5, 6):  # UINT8 … INT32
        raw = struct.pack("<f", value)
        return float(struct.unpack("<i", raw)[0] if param_type in (2, 4, 6) else struct.unpack("<I", raw)[0])
    return value


def build(name: str, s: Snapshot) -> OutMsg:
    """The streamed message ``name`` at the snapshot's instant."""
    st, ap = s.state, s.autopilot
    ms = s.time_us // 1000
    q = st.attitude_q
    w = st.rate_body_rad_s
    p_true = st.position_ned_m
    p, v = estimated(st.position_ned_m, st.velocity_ned_m_s, s.estimate)  # what the estimator reports
    h = s.home_ned_m
    local = (p[0] - h[0], p[1] - h[1], p[2] - h[2])  # position in the home-origin local frame
    if name == "HEARTBEAT":
        return heartbeat(ap)
    if name == "ATTITUDE":
        roll, pitch, yaw = euler_from_quat(q)
        return OutMsg(name, {"time_boot_ms": ms, "roll": roll, "pitch": pitch, "yaw": yaw,
                             "rollspeed": w[0], "pitchspeed": w[1], "yawspeed": w[2]})
    if name == "ATTITUDE_QUATERNION":
        return OutMsg(name, {"time_boot_ms": ms, "q1": q[0], "q2": q[1], "q3": q[2], "q4": q[3],
                             "rollspeed": w[0], "pitchspeed": w[1], "yawspeed": w[2]})
    if name == "LOCAL_POSITION_NED":
        return OutMsg(name, {"time_boot_ms": ms, "x": local[0], "y": local[1], "z": local[2],
                             "vx": v[0], "vy": v[1], "vz": v[2]})
    if name == "ODOMETRY":
        vb = rotate_inverse(q, v)
        cov = [0.0] * 21
        return OutMsg(name, {
            "time_usec": s.time_us, "frame_id": 1, "child_frame_id": 12,  # LOCAL_NED pose, BODY_FRD twist
            "x": local[0], "y": local[1], "z": local[2], "q": list(q), "vx": vb[0], "vy": vb[1], "vz": vb[2],
            "rollspeed": w[0], "pitchspeed": w[1], "yawspeed": w[2],
            "pose_covariance": cov, "velocity_covariance": cov, "reset_counter": 0, "estimator_type": 0,
            "quality": 100,
        })
    if name == "GLOBAL_POSITION_INT":
        lat, lon, alt = s.origin.to_global(p)
        hdg = math.degrees(euler_from_quat(q)[2]) % 360.0
        return OutMsg(name, {
            "time_boot_ms": ms, "lat": round(lat * 1e7), "lon": round(lon * 1e7), "alt": round(alt * 1000.0),
            "relative_alt": round((h[2] - p[2]) * 1000.0),
            "vx": round(v[0] * 100.0), "vy": round(v[1] * 100.0), "vz": round(v[2] * 100.0),
            "hdg": round(hdg * 100.0) % 36000,
        })
    if name == "HOME_POSITION":
        lat, lon, alt = s.origin.to_global(h)
        return OutMsg(name, {
            "latitude": round(lat * 1e7), "longitude": round(lon * 1e7), "altitude": round(alt * 1000.0),
            "x": 0.0, "y": 0.0, "z": 0.0, "q": [1.0, 0.0, 0.0, 0.0],  # home is the local frame's origin
            "approach_x": 0.0, "approach_y": 0.0, "approach_z": 0.0, "time_usec": s.time_us,
        })
    if name == "EXTENDED_SYS_STATE":
        return OutMsg(name, {"vtol_state": 0, "landed_state": int(ap.landed_state)})
    if name == "HIGHRES_IMU":
        imu = s.imu
        if imu is None:
            raise ValueError("HIGHRES_IMU needs an IMU sample in the snapshot")
        a, g, m = imu.accel_m_s2, imu.gyro_rad_s, imu.mag_gauss
        return OutMsg(name, {
            "time_usec": s.time_us, "xacc": a[0], "yacc": a[1], "zacc": a[2],
            "xgyro": g[0], "ygyro": g[1], "zgyro": g[2], "xmag": m[0], "ymag": m[1], "zmag": m[2],
            "abs_pressure": imu.pressure_hpa, "diff_pressure": 0.0, "pressure_alt": imu.pressure_alt_m,
            "temperature": imu.temperature_c, "fields_updated": 0x1FFF, "id": 0,
        })
    if name == "SYS_STATUS":
        b = s.battery
        return OutMsg(name, {
            "onboard_control_sensors_present": SENSOR_BITS, "onboard_control_sensors_enabled": SENSOR_BITS,
            "onboard_control_sensors_health": SENSOR_BITS, "load": 100,
            "voltage_battery": round(b.cell_voltage_v * b.CELLS * 1000.0),
            "current_battery": round(b.current_a * 100.0), "battery_remaining": round(b.remaining * 100.0),
            "drop_rate_comm": 0, "errors_comm": min(s.errors_comm, 65535), "errors_count1": 0,
            "errors_count2": 0, "errors_count3": 0, "errors_count4": 0,
        })
    if name == "BATTERY_STATUS":
        b = s.battery
        cell_mv = round(b.cell_voltage_v * 1000.0)
        return OutMsg(name, {
            "id": 0, "battery_function": 1, "type": 1, "temperature": 32767,
            "voltages": [cell_mv] * b.CELLS + [65535] * (10 - b.CELLS),
            "current_battery": round(b.current_a * 100.0), "current_consumed": round(b.consumed_mah),
            "energy_consumed": -1, "battery_remaining": round(b.remaining * 100.0),
        })
    if name == "SYSTEM_TIME":
        return OutMsg(name, {"time_unix_usec": s.unix_time_us, "time_boot_ms": ms})
    return _build_px4_streams(name, s, p_true, p, v, local)


def _build_px4_streams(name: str, s: Snapshot, p_true: Vec3, p: Vec3, v: Vec3, local: Vec3) -> OutMsg:
    """The streams PX4 sends on its offboard-API link beyond the mock's original set."""
    st, ap = s.state, s.autopilot
    ms = s.time_us // 1000
    q = st.attitude_q
    px4 = s.fidelity is Fidelity.PX4
    if name == "TIMESYNC":  # PX4 sends timesync requests on the onboard link (tc1 = 0, ts1 = its clock)
        return OutMsg(name, {"tc1": 0, "ts1": s.time_us * 1000})
    if name == "PING":  # a request to everyone (target 0/0), as PX4's PING stream
        return OutMsg(name, {"time_usec": s.time_us, "seq": (s.time_us // 1_000_000) % 2**32,
                             "target_system": 0, "target_component": 0})
    if name == "GPS_RAW_INT":
        fix = s.gps if s.gps is not None else GpsFix(p_true, st.velocity_ned_m_s)
        lat, lon, alt = s.origin.to_global(fix.position_ned_m)
        gv = fix.velocity_ned_m_s
        speed = math.hypot(gv[0], gv[1])
        cog = math.degrees(math.atan2(gv[1], gv[0])) % 360.0
        return OutMsg(name, {
            "time_usec": 0 if px4 else s.time_us, "fix_type": 3, "lat": round(lat * 1e7), "lon": round(lon * 1e7),
            "alt": round(alt * 1000.0), "eph": round(_GPS_HDOP * 100), "epv": round(_GPS_VDOP * 100),
            "vel": min(65534, round(speed * 100.0)), "cog": round(cog * 100.0) % 36000,
            "satellites_visible": _GPS_SATELLITES, "alt_ellipsoid": round(alt * 1000.0),
            "h_acc": round(_GPS_EPH_M * 1000), "v_acc": round(_GPS_EPV_M * 1000),
            "vel_acc": round(_GPS_SPEED_VAR * 1000), "hdg_acc": 0, "yaw": 0,
        })
    if name == "VFR_HUD":
        thrust = s.command.thrust if (s.command is not None and ap.armed) else 0.0
        return OutMsg(name, {
            "airspeed": math.nan,  # PX4 sends NaN without an airspeed sensor
            "groundspeed": math.hypot(v[0], v[1]), "heading": round(math.degrees(euler_from_quat(q)[2]) % 360.0),
            "throttle": round(100.0 * thrust), "alt": s.origin.alt_amsl_m - p[2], "climb": -v[2],
        })
    if name == "ALTITUDE":
        amsl = s.origin.alt_amsl_m - p[2]
        dist = s.distance_m
        return OutMsg(name, {
            "time_usec": s.time_us, "altitude_monotonic": s.origin.alt_amsl_m - p_true[2], "altitude_amsl": amsl,
            "altitude_local": -local[2], "altitude_relative": -local[2],
            "altitude_terrain": (-local[2] - dist) if dist is not None else math.nan,
            "bottom_clearance": dist if dist is not None else math.nan,
        })
    if name == "DISTANCE_SENSOR":
        reading = s.distance_m if s.distance_m is not None else 0.0
        return OutMsg(name, {
            "time_boot_ms": ms, "min_distance": 0, "max_distance": 10000, "current_distance": round(reading * 100.0),
            "type": 0, "id": 0, "orientation": 25, "covariance": 0,  # laser, pointing down (PITCH_270)
            "horizontal_fov": 0.0, "vertical_fov": 0.0, "quaternion": [0.0, 0.0, 0.0, 0.0], "signal_quality": 0,
        })
    if name == "ATTITUDE_TARGET":
        c = s.command
        q_sp = c.attitude_q if (c is not None and c.attitude_q is not None) else q
        r_sp = c.rate_body_rad_s if (c is not None and c.rate_body_rad_s is not None) else (0.0, 0.0, 0.0)
        return OutMsg(name, {"time_boot_ms": ms, "type_mask": 0, "q": list(q_sp), "body_roll_rate": r_sp[0],
                             "body_pitch_rate": r_sp[1], "body_yaw_rate": r_sp[2],
                             "thrust": c.thrust if c is not None else 0.0})
    if name == "ESTIMATOR_STATUS":  # a healthy EKF2: plausible constants (the model has no covariance)
        return OutMsg(name, {
            "time_usec": s.time_us, "flags": _EKF_FLAGS, "vel_ratio": 0.05, "pos_horiz_ratio": 0.05,
            "pos_vert_ratio": 0.05, "mag_ratio": 0.05, "hagl_ratio": 0.0, "tas_ratio": 0.0,
            "pos_horiz_accuracy": _EKF_POS_HORIZ_ACC_M, "pos_vert_accuracy": _EKF_POS_VERT_ACC_M,
        })
    if name == "VIBRATION":
        armed = ap.armed
        return OutMsg(name, {"time_usec": s.time_us, "vibration_x": 0.0005 if armed else 0.0,
                             "vibration_y": 0.002 if armed else 0.0002, "vibration_z": 0.05 if armed else 0.01,
                             "clipping_0": 0, "clipping_1": 0, "clipping_2": 0})
    if name == "GPS_GLOBAL_ORIGIN":
        lat, lon, alt = s.origin.to_global(s.home_ned_m)
        return OutMsg(name, {"latitude": round(lat * 1e7), "longitude": round(lon * 1e7),
                             "altitude": round(alt * 1000.0), "time_usec": 0})
    if name == "SCALED_PRESSURE":
        return OutMsg(name, {"time_boot_ms": ms, "press_abs": pressure_pa(s.origin.alt_amsl_m - p_true[2]) / 100.0,
                             "press_diff": 0.0, "temperature": 2500, "temperature_press_diff": 0})
    if name == "SERVO_OUTPUT_RAW":  # the four motors' PWM (PWM_MAIN_MIN/MAX 1000/2000, 900 disarmed)
        pwm = 900
        if s.command is not None and ap.armed:
            pwm = round(1000 + 1000 * max(0.0, min(1.0, s.command.thrust)))
        return OutMsg(name, {"time_usec": s.time_us & 0xFFFFFFFF, "port": 0,
                             **{f"servo{i}_raw": (pwm if i <= 4 else 0) for i in range(1, 17)}})
    if name == "HIL_STATE_QUATERNION":  # SIH's ground truth, true state
        lat, lon, alt = s.origin.to_global(p_true)
        tv, a, w = st.velocity_ned_m_s, s.accel_ned_m_s2, st.rate_body_rad_s
        return OutMsg(name, {
            "time_usec": 0 if px4 else s.time_us, "attitude_quaternion": list(q),
            "rollspeed": w[0], "pitchspeed": w[1], "yawspeed": w[2],
            "lat": round(lat * 1e7), "lon": round(lon * 1e7), "alt": round(alt * 1000.0),
            "vx": round(tv[0] * 100.0), "vy": round(tv[1] * 100.0), "vz": round(tv[2] * 100.0),
            "ind_airspeed": 0, "true_airspeed": 0,
            # PX4 copies the local position's acceleration (m/s², NED) into these milli-g fields.
            "xacc": round(a[0]), "yacc": round(a[1]), "zacc": round(a[2]),
        })
    raise KeyError(f"no builder for {name}")


__all__ = [
    "DEFAULT_RATES_HZ",
    "MSG_IDS",
    "PX4_RATES_HZ",
    "BatteryModel",
    "ImuModel",
    "ImuSample",
    "OutMsg",
    "Snapshot",
    "TelemetrySchedule",
    "autopilot_version",
    "build",
    "heartbeat",
    "param_value",
]
