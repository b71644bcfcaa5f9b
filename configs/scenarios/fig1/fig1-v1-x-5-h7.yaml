# Rosa et al. 2014, fig. 1 (obstacle-free): start -5 m north, 7 m up,
# at rest (v1 = 0, black in the paper's fig. 1).
name: fig1-v1-x-5-h7
vehicle:
  position_ned_m: [-5.0, 0.0, -7.0]
  velocity_ned_m_s: [0.0, 0.0, 0.0]
  yaw_deg: 0.0
target:
  position_ned_m: [0.0, 0.0, 0.0]
obstacles: []
