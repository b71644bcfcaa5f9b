# The regression campaign's pad (issue 10): board-4m (a 4 m marker with smaller ones nested in its white central
# cells, for the last metres) with four more 4 m markers around it, north, east, south and west, so that the pad
# centre is measured from whatever part of it is in view. A sphere standing beside the pad (the campaign's
# near_pad class: silhouette 1-2 m from the centre, up to 1 m in radius, up to 1.5 m above the ground) hides part
# of the centre marker from an oblique view, and a marker partly hidden is not decoded at all. Such spheres reach
# at most 4 m from the centre (seen from above); the arms' black squares span 3.3-7.3 m out along their axes, so
# seen from above a sphere overlaps at most the inner end of one arm, and one marker seen whole is enough (the estimator solves
# the centre from any subset: offboard/vision/target.py). Measured (docs/camera.md, "Pad layouts"): the 4 m
# markers decode from up to ~40 m straight down, ~35 m at 60 deg elevation, ~25 m at 45 deg.
#   45, 4 m:            range, and the frame the nested markers are printed in (as in board-4m)
#   16, 1, 2-5:         board-4m's nested markers: ~3 m down to touchdown (0.15 m)
#   20-23, 4 m:         the cross's arms, centres 5.333 m (16/3) from the pad centre: two cells of white (each
#                       marker's one-cell quiet zone) between neighbouring black squares, so that at range their
#                       dark borders do not merge into one contour
# The pad spans 16 x 16 m (the arms' quiet zones reach 8 m from the centre). A second pad of this layout needs
# other ids (marker_ids, 11 of them in this order): the first two with white central bits, as board-4m's.
name: cross-4m
dictionary: DICT_4X4_250
markers:
  - {id: 45, size_m: 4.0, center_ne_m: [0.0, 0.0]}
  - {id: 16, size_m: 0.4, center_ne_m: [0.0, 0.0]}
  - {id: 1, size_m: 0.032, center_ne_m: [0.0, 0.0]}
  - {id: 2, size_m: 0.1, center_ne_m: [0.33, 0.0]}
  - {id: 3, size_m: 0.1, center_ne_m: [-0.33, 0.0]}
  - {id: 4, size_m: 0.1, center_ne_m: [0.0, 0.33]}
  - {id: 5, size_m: 0.1, center_ne_m: [0.0, -0.33]}
  - {id: 20, size_m: 4.0, center_ne_m: [5.333333, 0.0]}
  - {id: 21, size_m: 4.0, center_ne_m: [0.0, 5.333333]}
  - {id: 22, size_m: 4.0, center_ne_m: [-5.333333, 0.0]}
  - {id: 23, size_m: 4.0, center_ne_m: [0.0, -5.333333]}
