# Two visual landings, one after the other (the paper's intermediate landings), on the world of
# two-pads-world.yaml: the pads are configs/client.yaml's pads 1 and 2. Positions are relative to home (the
# ground start, 5 m south of pad 1).
#   offboard mission configs/missions/two-pads.yaml --connect URL --camera URL
name: two-pads
steps:
  - arm
  - takeoff: {altitude_m: 7.0}                       # above home, 5 m from pad 1
  - land: {pad: 1}
  - wait: {seconds: 1.0}
  - arm
  - takeoff: {altitude_m: 6.0}
  - goto: {north_m: 6.0, east_m: 8.0, up_m: 6.0}     # 5 m south of pad 2, 6 m up
  - land: {pad: 2}
