name: gyro-quick
description: >-
  Short gyro plan for tests and demos: ladder w = 0..200 deg/s in 6 steps of 40,
  outer at w, middle at sqrt(w), inner at cbrt(w), each from angles zero, 20 s dwell.
defaults: {dwell_s: 20.0, spin_up_s: 3.0}
steps:
  - rate_ladder:
      start_deg_s: 0
      stop_deg_s: 200
      step_deg_s: 40
      laws: [linear, sqrt, cbrt]
      start_deg: [0, 0, 0]
