name: rapid
description: >-
  The paper plans' precision in a quarter of their dwell: 12 static windows with
  gravity along +/- each IMU axis (ABBA order, so a linear bias drift does not
  leak into K), each axis's dwell sized to the paper's sigma of that K column,
  then 10 s spins of the outer axis at 300 deg/s with it along z, y and x.
  Predicted at the simulated bench's noise: every K sigma at most the paper
  plans', biases at most 2 times theirs, 14 min of station time.
# Why these numbers (turncal profile check rapid --target paper):
#
# A static window of dwell T with gravity along +/- axis j informs column j of
# the accelerometer's K only (g^2 T / noise^2), so each column needs its own
# total dwell. The paper plans' K sigmas per column are 5.72 (x), 7.77 (y) and
# 6.10 ppm (z); 240 s per column gives 6.46 ppm, so the columns need 240 s
# times (6.46 / sigma)^2 = 307, 166 and 269 s: 742 s in all, here 1 % more,
# split over four windows per axis (+, -, -, +), in an order whose mirror image
# is itself, so that the windows' times are balanced against each of the three
# columns and the drift costs K nothing.
#
# The gyro's K needs rate, not time: 300 deg/s (5.2 rad/s) for 10 s along each
# axis gives about 5 ppm against the paper's 22 to 25. Only the outer axis
# turns, so the body rate is constant through each window and its mean carries
# it in either solver mode. The gyro biases come from the static windows.
defaults: {settle_s: 2.0, spin_up_s: 2.0}
steps:
  - static: {angles_deg: [0, 0, 0], dwell_s: 68.0}      # g along +z
  - static: {angles_deg: [0, 0, 180], dwell_s: 68.0}    # -z
  - static: {angles_deg: [0, 0, 90], dwell_s: 42.0}     # +y
  - static: {angles_deg: [0, 0, 270], dwell_s: 42.0}    # -y
  - static: {angles_deg: [0, -90, 270], dwell_s: 77.5}  # +x
  - static: {angles_deg: [0, 90, 270], dwell_s: 77.5}   # -x
  - static: {angles_deg: [0, 90, 270], dwell_s: 77.5}   # -x
  - static: {angles_deg: [0, -90, 270], dwell_s: 77.5}  # +x
  - static: {angles_deg: [0, 0, 270], dwell_s: 42.0}    # -y
  - static: {angles_deg: [0, 0, 90], dwell_s: 42.0}     # +y
  - static: {angles_deg: [0, 0, 180], dwell_s: 68.0}    # -z
  - static: {angles_deg: [0, 0, 0], dwell_s: 68.0}      # +z
  - rate: {rates_deg_s: [300, 0, 0], start_deg: [0, 0, 0], dwell_s: 10.0}     # rate along z
  - rate: {rates_deg_s: [300, 0, 0], start_deg: [0, 0, 90], dwell_s: 10.0}    # along y
  - rate: {rates_deg_s: [300, 0, 0], start_deg: [0, -90, 270], dwell_s: 10.0} # along x
