# The offboard client's own configuration (offboard/client_config.py). Strict: every key is required, unknown
# keys are errors, and the message names this file and the key. `offboard land --config FILE` takes another.
law: product                    # law preset: configs/law/NAME.yaml, or a path
camera: fisheye-320             # the camera model: configs/camera/NAME.yaml, or a path (its calibration)
camera_url: udp://0.0.0.0:5600  # frames: udp://HOST:PORT (the mock's / side-car's stream) or cv:INDEX|PATH|URL
connect_url: udpin://0.0.0.0:14540   # the autopilot (PX4 SITL's offboard-API port); udpout://, tcpout://, serial://
# The landing pads the client knows, by number (pad 1 first): a pad layout (configs/pads/NAME.yaml, or a path)
# printed with the layout's ids or with marker_ids of its own (one per marker, in the layout's order) — or a
# single ArUco marker, {dictionary: DICT_4X4_50, marker_id: 0}. Pad 1 is what the mock and the side-car print
# for a scenario's target by default; pads 2 and 3 use other ids of board-4m's (see configs/pads/board-4m.yaml).
pads:
  - {layout: board-4m}
  - {layout: board-4m, marker_ids: [130, 131, 6, 7, 8, 9, 10]}
  - {layout: board-4m, marker_ids: [59, 138, 11, 12, 13, 14, 15]}
setpoint_rate_hz: 50.0          # our own setpoint stream (PX4 needs >= 2 Hz; MAVSDK re-sends at 20 Hz besides)
hover_estimation: true          # estimate hover thrust in flight from the IMU (seeded from MPC_THR_HOVER)
# ... with the vertical drag taken out of its samples (offboard/drag.py learns the drag from the flow and the
# body-horizontal accelerometer): vertical drag per unit of horizontal drag. 1 is PX4 SIH's and the mock's
# isotropic drag; a real airframe's rotor drag is mostly in the rotor plane (fit it from a flight log); 0: off.
drag_vertical_ratio: 1.0
timeouts:
  connect_s: 10.0               # autopilot discovered and healthy within this
  frames_s: 1.0                 # no camera frame for this long while flying: stale, safe state
  telemetry_s: 1.0              # no attitude telemetry for this long while flying: stale, safe state
  watchdog_s: 1.0               # the control loop silent this long (blocked, dead): the watchdog exits offboard
  mode_confirm_s: 3.0           # a mode change not seen in the heartbeat within this failed (PX4 heartbeats at 1 Hz)
  acquire_s: 45.0               # the target never seen within this: give up
  lost_s: 30.0                  # the target lost for this long: give up
  landing_s: 150.0              # the whole visual landing
  disarm_s: 10.0                # from the thrust cut to the autopilot's disarm
# What the client does when it gives up, or the watchdog fires: land (PX4 AUTO.LAND) or hold (AUTO.LOITER).
failsafe_action: land
# COM_OBL_RC_ACT set before offboard starts: what PX4 does if our stream stops (4 = Land; PX4's default 0 means
# Position, which without RC or GPS falls back further).
offboard_loss_action: 4
