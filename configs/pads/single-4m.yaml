# Camera mode's pad until the board: one 4 m DICT_4X4_50 marker, id 0, centred on the landing point. Decoded by
# the fisheye-320 from about 20 m; near touchdown it outgrows the view (held in the rectified view to ~1.7 m).
name: single-4m
dictionary: DICT_4X4_50
markers:
  - id: 0
    size_m: 4.0
    center_ne_m: [0.0, 0.0]
