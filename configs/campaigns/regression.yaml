# The project's regression campaign (issue 10): 200 random camera-mode landings with the product law, the
# cross-4m pad (board-4m with four more 4 m markers around it, so that spheres beside the pad leave some of its
# large markers in view) at a random place, random start, speed and yaw, spheres beside the pad and across the line
# of sight in three scenarios out of four, no wind, a little pixel noise. Fly it with
#   offboard campaign configs/campaigns/regression.yaml --out out/regression
# (docs/campaigns.md); it generates its scenario set into out/regression/scenarios/ and flies it.
# regression-wind.yaml and regression-hover.yaml fly the same pads, starts and spheres off-nominal.
name: regression
laws: [product]
measurements: camera
seeds: [0]                       # noise.seed (camera mode: the gyro's noise)
generate:
  name: regression               # scenario names regression-0000 ...
  count: 200
  seed: 1
  pad:
    layout: cross-4m             # configs/pads/cross-4m.yaml (until 2026-12-18: board-4m, 97.0 %)
    north_m: {uniform: [-15.0, 15.0]}
    east_m: {uniform: [-15.0, 15.0]}
  start:                         # like configs/scenarios: 2-20 m up, up to 12 m out, at most ~1 m/s
    distance_m: {uniform: [0.0, 12.0]}     # horizontal, from the pad centre
    bearing_deg: {uniform: [0.0, 360.0]}   # where the start is, seen from the pad
    height_m: {uniform: [2.0, 20.0]}
    speed_m_s: {uniform: [0.0, 1.0]}       # horizontal speed, towards heading_deg
    heading_deg: {uniform: [0.0, 360.0]}
    vertical_speed_m_s: {uniform: [-0.5, 0.5]}   # NED: positive down
    yaw_deg: {uniform: [-180.0, 180.0]}
  obstacles:
    classes: {none: 0.25, near_pad: 0.2, line_of_sight: 0.2, both: 0.35}   # spheres in 3 of 4
    near_pad:
      count: {randint: [1, 2]}
      radius_m: {uniform: [0.3, 1.0]}
      distance_m: {uniform: [1.0, 2.0]}     # pad centre → the sphere's silhouette seen from above
      azimuth_deg: {uniform: [0.0, 360.0]}
      bottom_height_m: {uniform: [0.1, 1.5]}
    line_of_sight:
      count: 1
      radius_m: {uniform: [0.4, 1.2]}
      fraction: {uniform: [0.25, 0.75]}     # along start → pad centre
      offset: {uniform: [0.0, 0.7]}         # off the line, in radii: the line passes through the sphere
    landing_zone_radius_m: 1.0   # no sphere over the pad's central 1 m
    start_clearance_m: 1.0
    sphere_gap_m: 0.3
    ground_clearance_m: 0.05
  wind:
    speed_m_s: 0.0
  camera:
    render:
      noise_sigma_dn: {uniform: [0.0, 2.0]}  # pixel noise
      seed: {randint: [0, 99999]}            # ground texture
  time_limit_s: 120.0
