# Cluttered landing for the ideal measurements, start 3 at rest (a fig. 2 start): six spheres clear of
# the ground (the same set in every file) on the product law's obstacle-free path (it flies into sphere
# 3), off every start's line of sight to the pad. Not a camera scenario: the spheres are near the
# vehicle's height, where a downward camera does not see them (see README, Scenario files).
name: cluttered-start3
vehicle:
  position_ned_m: [1.0, -10.0, -12.0]
  velocity_ned_m_s: [0.0, 0.0, 0.0]
  yaw_deg: 0.0
target:
  position_ned_m: [0.0, 0.0, 0.0]
obstacles:
  - center_ned_m: [-3.8, -0.1, -6.3]
    radius_m: 1.2
  - center_ned_m: [5.1, 5.1, -8.9]
    radius_m: 1.0
  - center_ned_m: [0.6, -5.6, -10.4]
    radius_m: 1.5
  - center_ned_m: [-4.1, 8.2, -6.4]
    radius_m: 0.8
  - center_ned_m: [7.8, -3.9, -4.6]
    radius_m: 0.7
  - center_ned_m: [-7.2, -2.0, -7.2]
    radius_m: 1.0
