name: paper-gyro-21
description: >-
  Gyro plan of the paper (section 4): ladder w = 0..200 deg/s in steps of 10
  (21 steps), outer at w, middle at sqrt(w), inner at cbrt(w), each step started
  from angles zero, 60 s averaging at constant rate.
defaults: {dwell_s: 60.0, spin_up_s: 3.0}
steps:
  - rate_ladder:
      start_deg_s: 0
      stop_deg_s: 200
      step_deg_s: 10
      laws: [linear, sqrt, cbrt]
      start_deg: [0, 0, 0]
