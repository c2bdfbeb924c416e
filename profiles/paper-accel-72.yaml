name: paper-accel-72
description: >-
  Accelerometer plan of the paper (section 4): all three axes start at zero and
  step together by 5 deg, 72 static positions, 30 s averaging at each.
  Unbalanced (y/z scale sigmas about twice x); see accel-24 for a balanced plan.
defaults: {dwell_s: 30.0, settle_s: 2.0}
steps:
  - static_sweep: {start_deg: [0, 0, 0], step_deg: [5, 5, 5], count: 72}
