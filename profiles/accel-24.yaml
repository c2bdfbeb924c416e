name: accel-24
description: >-
  Balanced accelerometer plan: the 24 orientations of the cube rotation group,
  outer in {0, 90, 180, 270} x (middle, inner) in {(0,0), (0,90), (0,180),
  (0,270), (90,0), (-90,0)}. Gravity lies along +/- each body axis 4 times.
  30 s averaging at each position.
defaults: {dwell_s: 30.0, settle_s: 2.0}
steps:
  - static_product:
      outer_deg: [0, 90, 180, 270]
      middle_inner_deg: [[0, 0], [0, 90], [0, 180], [0, 270], [90, 0], [-90, 0]]
