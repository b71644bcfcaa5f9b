# sitl-mock: the mock autopilot's settings. Every key is required; unknown keys are errors.
# Where the local NED origin (the ground point at scenario coordinates 0, 0, 0) is on the Earth:
# PX4 SITL's default home (Zurich), altitude above mean sea level in metres.
origin:
  lat_deg: 47.397742
  lon_deg: 8.545594
  alt_amsl_m: 488.0
physics_rate_hz: 250.0          # vehicle-model steps per simulated second
# Telemetry streams and their rates in Hz of the mock's clock (SET_MESSAGE_INTERVAL changes them live).
telemetry_rates_hz:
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
  MPC_THR_HOVER: 0.5            # the default vehicle's true hover thrust (configs/vehicle.yaml)
  RTL_RETURN_ALT: 15.0          # PX4: 60 m; a landing field is small and tests should not climb for a minute
  RTL_DESCEND_ALT: 10.0
# Where the mock talks by default, like PX4 SITL: the offboard API on 14540 and a ground station on 14550.
links:
  - udpout://127.0.0.1:14540
  - udpout://127.0.0.1:14550
