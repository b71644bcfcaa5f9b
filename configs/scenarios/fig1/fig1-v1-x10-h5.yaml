# Rosa et al. 2014, fig. 1 (obstacle-free): start +10 m north, 5 m up,
# at rest (v1 = 0, black in the paper's fig. 1).
name: fig1-v1-x10-h5
vehicle:
  position_ned_m: [10.0, 0.0, -5.0]
  velocity_ned_m_s: [0.0, 0.0, 0.0]
  yaw_deg: 0.0
target:
  position_ned_m: [0.0, 0.0, 0.0]
obstacles: []
