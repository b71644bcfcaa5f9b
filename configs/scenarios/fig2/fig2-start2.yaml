# Rosa et al. 2014, fig. 2 (cluttered): five spheres clear of the ground (the same set in every fig2 file),
# start 2 at rest; the straight line from it to the target passes through or near sphere 2.
name: fig2-start2
vehicle:
  position_ned_m: [8.0, 8.0, -10.0]
  velocity_ned_m_s: [0.0, 0.0, 0.0]
  yaw_deg: 0.0
target:
  position_ned_m: [0.0, 0.0, 0.0]
obstacles:
  - center_ned_m: [-5.0, 0.0, -4.0]
    radius_m: 1.2
  - center_ned_m: [4.0, 4.0, -5.0]
    radius_m: 1.0
  - center_ned_m: [0.5, -5.0, -6.0]
    radius_m: 1.5
  - center_ned_m: [-3.0, 6.0, -3.5]
    radius_m: 0.8
  - center_ned_m: [6.0, -3.0, -2.5]
    radius_m: 0.7
