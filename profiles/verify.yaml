name: verify
description: >-
  A short check of a unit that carries its calibration: gravity along +/- each
  IMU axis for 20 s, then 5 s spins of the outer axis at 300 deg/s with it along
  z, y and x. Solved like a calibration, it should find K = I and b = 0 within
  the sigmas of the version written and its own; 2.9 min of station time.
# The same attitudes as the rapid plan, a quarter of its dwell: sigmas about
# twice the rapid plan's, enough to see a calibration that was not written,
# was written transposed or with the wrong sign of b (hundreds of sigmas).
defaults: {settle_s: 2.0, spin_up_s: 2.0}
steps:
  - static: {angles_deg: [0, 0, 0], dwell_s: 20.0}      # g along +z
  - static: {angles_deg: [0, 0, 180], dwell_s: 20.0}    # -z
  - static: {angles_deg: [0, 0, 90], dwell_s: 20.0}     # +y
  - static: {angles_deg: [0, 0, 270], dwell_s: 20.0}    # -y
  - static: {angles_deg: [0, -90, 270], dwell_s: 20.0}  # +x
  - static: {angles_deg: [0, 90, 270], dwell_s: 20.0}   # -x
  - rate: {rates_deg_s: [300, 0, 0], start_deg: [0, 0, 0], dwell_s: 5.0}     # rate along z
  - rate: {rates_deg_s: [300, 0, 0], start_deg: [0, 0, 90], dwell_s: 5.0}    # along y
  - rate: {rates_deg_s: [300, 0, 0], start_deg: [0, -90, 270], dwell_s: 5.0} # along x
