# The world of the two-pads mission (configs/missions/two-pads.yaml): a ground start 5 m south of pad 1, and
# pad 2 6 m north and 8 m east of pad 1. For the mock: sitl-mock --scenario THIS --spawn ground --camera-udp ...
name: two-pads
vehicle:
  position_ned_m: [-5.0, 0.0, -7.0]   # the start; the mock's ground spawn puts home on the ground below it
pads:
  - {position_ned_m: [0.0, 0.0, 0.0], layout: board-4m}
  - {position_ned_m: [6.0, 8.0, 0.0], layout: board-4m, marker_ids: [130, 131, 6, 7, 8, 9, 10]}
time_limit_s: 300
