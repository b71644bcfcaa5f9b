# Rosa et al. 2014, fig. 1 (obstacle-free): start -2 m north, 14 m up,
# moving with the caption's v2 = (-1, 0, -1) in the figure's (x, y, h) axes, i.e. (-1, 0, +1) NED:
# 1 m/s south and 1 m/s down (red in the paper's fig. 1).
name: fig1-v2-x-2-h14
vehicle:
  position_ned_m: [-2.0, 0.0, -14.0]
  velocity_ned_m_s: [-1.0, 0.0, 1.0]
  yaw_deg: 0.0
target:
  position_ned_m: [0.0, 0.0, 0.0]
obstacles: []
