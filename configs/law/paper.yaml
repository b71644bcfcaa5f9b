name: paper
description: >
  The law exactly as Rosa et al. (2014) simulate it: k = 1, lambda = 1 s^-1 on every axis, k_D = 1, k_R = 0.1.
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
limits:
  min_thrust: 0.08
  max_thrust: 0.95
  max_tilt_deg: 35.0
