name: product
description: >
  The product's default: the paper's law with k = 2 m/s and a bearing gain three and a half times larger
  horizontally (lambda_xy = 2.5 /s) than vertically (lambda_z = 0.7 /s), so the path turns vertical near the
  ground and touches down on the point. Chosen by measurement on the full vehicle model with the ideal
  measurements and their default noise (tools/tune_law.py, 72 starts 2-18 m high, up to 17 m out, from rest
  and moving): every start landed, worst touchdown error 6 mm, worst vertical speed 0.11 m/s, against 2.7 m
  and 0.29 m/s for the paper's gains. Obstacle damping k_D = 3k: the paper's k_D = k stops a law that
  accelerates at k*lambda_xy = 5 m/s2 too late (configs/ideal/cluttered: 6/6 collide with k_D = 1, 6/6
  land with k_D = 6, 0.29 m clearance). Before the target's first sight it climbs on the flow for up to
  30 s to look over what hides it and see it less obliquely; if it is still unseen, or is lost later, it
  searches in an expanding square on the flow (at most 60 s), then holds. A bounded wind integral keeps a hover
  and the search from drifting downwind (k_I = 3 m/s2 holding, climbing and across the search's legs) and
  takes most of the wind's lag out of the final approach (k_I = 0.25 m/s2 while tracking); it learns nothing
  along an obstacle's bearing.
gains:
  k_m_s: 2.0
  lambda_xy_1_s: 2.5
  lambda_z_1_s: 0.7
  k_d_m_s: 6.0
  k_r_m_s2: 0.1
  use_damping: true
  use_repulsion: true
  lost_target: hold
  lost_descent_fraction: 0.3
  unseen_target: climb          # before the first sight of the target: hold, or climb to look for it
  acquire_climb_1_s: 0.1         # climb rate over height (h grows by 10 %/s)
  acquire_climb_s: 30.0          # at most this long, then hold
  acquire_climb_max_ratio: 3.0   # ... and at most to this multiple of the starting height (from the flow)
  search: expanding_square       # pad unseen after the climb, or lost: none (hold at once) or expanding_square
  search_speed_1_s: 0.4          # search ground speed over height (0.4 h m/s)
  search_leg_h: 1.5              # the square's step: legs of 1, 1, 2, 2, ... x 1.5 heights
  search_s: 60.0                 # search time over the whole flight, then lost_target (the give-up)
  k_i_m_s2: 3.0                  # wind integral gain holding, climbing, searching: a_I = -k_I * integral of the error (0: off)
  k_i_track_m_s2: 0.25           # its gain while tracking (0: held)
  integral_max_m_s2: 3.0         # |a_I| bound (anti-windup)
  integral_error_max_1_s: 0.5    # the integrand's clamp, 1/s
  integral_settle_s: 1.0         # the integral holds this long after a mode change
limits:
  min_thrust: 0.08
  max_thrust: 0.95
  max_tilt_deg: 35.0
