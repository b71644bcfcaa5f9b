# Camera mode's board: a 4 m marker for range (decoded by the fisheye-320 from about 20 m) with smaller markers
# printed in its white central cells for the last metres, so that the pad centre (the landing point) is measured
# from whatever subset is in view, down to touchdown. Ids 45 and 16 have their four central bits white, which
# leaves room for the nested markers clear of the central 30 % of each cell, where cv2.aruco reads the bits.
#   45, 4 m:     range; found from ~20 m down to ~2 m (through the client's rectified view below ~4 m)
#   16, 0.4 m:    in 45's central white cells; ~3 m down to ~0.4 m
#   1, 0.032 m:   in 16's central white cells; ~0.6 m down to touchdown (0.15 m)
#   2-5, 0.1 m:   around 16, in 45's central white cells between its bit-reading spots; ~0.7 to 0.2 m
# A second pad of this layout needs other ids (a scenario pad's marker_ids): the outer two must again have
# white central bits; in DICT_4X4_250 these are 16, 45, 59, 130, 131, 138, 172, 184, 190, 216, 222, 223.
name: board-4m
dictionary: DICT_4X4_250
markers:
  - {id: 45, size_m: 4.0, center_ne_m: [0.0, 0.0]}
  - {id: 16, size_m: 0.4, center_ne_m: [0.0, 0.0]}
  - {id: 1, size_m: 0.032, center_ne_m: [0.0, 0.0]}
  - {id: 2, size_m: 0.1, center_ne_m: [0.33, 0.0]}
  - {id: 3, size_m: 0.1, center_ne_m: [-0.33, 0.0]}
  - {id: 4, size_m: 0.1, center_ne_m: [0.0, 0.33]}
  - {id: 5, size_m: 0.1, center_ne_m: [0.0, -0.33]}
