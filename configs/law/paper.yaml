name: paper
description: >
  The law exactly as Rosa et al. (2014) simulate it: k = 1, lambda = 1 s^-1 on every axis, k_D = 1, k_R = 0.1
  (no search, no wind integral: the product's additions are off).
gains:
  k_m_s: 1.0
  lambda_xy_1_s: 1.0
  lambda_z_1_s: 1.0
  k_d_m_s: 1.0
  k_r_m_s2: 0.1
  use_damping: true
  use_repulsion: true
  lost_target: hold
  lost_descent_fraction: 0.3
  unseen_target: hold          # before the first sight of the target: hold, or climb to look for it
  acquire_climb_1_s: 0.1         # climb rate over height (h grows by 10 %/s)
  acquire_climb_s: 15.0          # at most this long, then hold
  acquire_climb_max_ratio: 3.0   # ... and at most to this multiple of the starting height (from the flow)
  search: none                   # the paper has no search: hold when the target is not seen
  search_speed_1_s: 0.4          # (unused without a search)
  search_leg_h: 1.5
  search_s: 60.0
  k_i_m_s2: 0.0                  # the paper's law has no integral term (the product's wind integral is off)
  k_i_track_m_s2: 0.0            # (unused without the integral)
  integral_max_m_s2: 3.0
  integral_error_max_1_s: 0.5
  integral_settle_s: 1.0
limits:
  min_thrust: 0.08
  max_thrust: 0.95
  max_tilt_deg: 35.0
