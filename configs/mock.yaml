# sitl-mock: the mock autopilot's settings. Every key is required; unknown keys are errors.
# Where the local NED origin (the ground point at scenario coordinates 0, 0, 0) is on the Earth:
# PX4 SITL's default home (Zurich), altitude above mean sea level in metres.
origin:
  lat_deg: 47.397742
  lon_deg: 8.545594
  alt_amsl_m: 488.0
physics_rate_hz: 250.0          # vehicle-model steps per simulated second
# px4: behave like PX4 SITL with SIH (estimator error on position telemetry, PX4's takeoff/land profiles,
# PX4's stream set); ideal: exact telemetry (the truth) and the mock's original instantaneous behaviour.
fidelity: px4
# The mock's vehicle: PX4 SIH's quadrotor, over configs/vehicle.yaml (a scenario's vehicle_params still win).
# Not in vehicle.yaml itself because the client's lockstep sweep flies that one (with SIH's drag the ideal
# sweep loses a landing; see docs/mock.md "Fidelity").
vehicle:
  drag_n_s_m: 1.0               # SIH_KDV: linear drag 1 N/(m/s) on the 1 kg SIH_MASS
  hover_thrust: 0.4873          # true hover thrust; PX4 SITL climbs ~1.0 m in 5 s at MPC_THR_HOVER 0.5
# Telemetry streams and their rates in Hz of the mock's clock (SET_MESSAGE_INTERVAL changes them live).
# fidelity px4: PX4's offboard-API link (MAVLINK_MODE_ONBOARD) defaults, as far as SIH publishes them.
telemetry_rates_hz:
  HEARTBEAT: 1.0
  TIMESYNC: 10.0
  HIGHRES_IMU: 50.0
  LOCAL_POSITION_NED: 30.0
  ATTITUDE: 100.0
  ALTITUDE: 10.0
  DISTANCE_SENSOR: 10.0
  ODOMETRY: 30.0
  ATTITUDE_QUATERNION: 50.0
  ATTITUDE_TARGET: 10.0
  BATTERY_STATUS: 0.5
  ESTIMATOR_STATUS: 1.0
  EXTENDED_SYS_STATE: 5.0
  GLOBAL_POSITION_INT: 50.0
  GPS_GLOBAL_ORIGIN: 1.0
  GPS_RAW_INT: 8.0              # "unlimited" in PX4: every sample of SIH's 8 Hz GPS
  HOME_POSITION: 0.5
  PING: 1.0
  SCALED_PRESSURE: 1.0
  SERVO_OUTPUT_RAW: 10.0
  SYS_STATUS: 5.0
  SYSTEM_TIME: 1.0
  VFR_HUD: 10.0
  VIBRATION: 0.5
# fidelity ideal: the mock's original set.
ideal_telemetry_rates_hz:
  HEARTBEAT: 1.0
  SYS_STATUS: 2.0
  SYSTEM_TIME: 1.0
  ATTITUDE: 100.0
  ATTITUDE_QUATERNION: 100.0
  HIGHRES_IMU: 100.0
  LOCAL_POSITION_NED: 50.0
  ODOMETRY: 30.0
  GLOBAL_POSITION_INT: 10.0
  EXTENDED_SYS_STATE: 5.0
  BATTERY_STATUS: 1.0
  HOME_POSITION: 0.5
# PX4 parameters that differ from PX4's own defaults (the table in sitl_mock/px4_params.py has the rest).
px4_params:
  MPC_THR_HOVER: 0.5            # what PX4 SITL believes (the true hover thrust is vehicle.hover_thrust)
  RTL_RETURN_ALT: 15.0          # PX4: 60 m; a landing field is small and tests should not climb for a minute
  RTL_DESCEND_ALT: 10.0
# Where the mock talks by default, like PX4 SITL: the offboard API on 14540 and a ground station on 14550.
links:
  - udpout://127.0.0.1:14540
  - udpout://127.0.0.1:14550
