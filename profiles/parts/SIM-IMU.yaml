# Limits for the simulated bench's units (service/station/simulated_bench.py builds them with
# ImuTruth.random in drivers/sim/imu_model.py). Report units: mg, deg/h, ppm (K diagonal), mrad (K off-diagonal).
#
# Spread of the simulated truths (1-sigma, normal, mean 0):
#   accel bias 10 mg, gyro bias 0.2 deg/s = 720 deg/h,
#   K diagonal 3000 ppm of (K - 1), K off-diagonal 2 mrad.
# Each interval is about 6 of those sigmas wide on either side, so a simulated
# unit fails one of its 24 intervals less than once in 10^6 units.
part: SIM-IMU
limits_version: 2               # 2: K off-diagonal limits in mrad (were ppm)
description: Simulated bench unit (tactical-grade MEMS truth model)
params:
  accel.b: [-60, 60]              # 6 x 10 mg
  gyro.b: [-4500, 4500]           # 6.25 x 720 deg/h
  accel.K.diag: [-18000, 18000]   # 6 x 3000 ppm
  accel.K.off: [-12, 12]          # 6 x 2 mrad
  gyro.K.diag: [-18000, 18000]
  gyro.K.off: [-12, 12]
# Data quality. Measured on 40 calibrations of 30 simulated units (accel-24 +
# gyro-quick, sim speed 200):
#   1-sigma accel bias 0.004-0.006 mg, accel K 6-10 ppm (0.006-0.010 mrad), gyro bias 0.8-6 deg/h,
#   gyro K 60-600 ppm (0.06-0.6 mrad; up to 2100 ppm when the host was loaded and the time
#   alignment poorer); residual RMS accel 0.013-0.019 mg, gyro 4-36 deg/h (up to
#   360 deg/h on the loaded host); condition accel 1.7, gyro 24 (planned designs of
#   the shipped profiles: accel 1.7-3.6, gyro 5.8-25).
# Each sigma and residual maximum is at least twice the worst value seen and ten
# or more times the typical one, so a run fails them only when its data are
# clearly degraded; the condition maxima are three to four times the worst design.
sigma_max:
  accel.b: 0.05                   # mg
  accel.K.diag: 100               # ppm
  accel.K.off: 0.1                # mrad
  gyro.b: 30                      # deg/h
  gyro.K.diag: 5000               # ppm
  gyro.K.off: 5                   # mrad
residual_rms_max: {accel: 0.2, gyro: 1000}   # mg, deg/h
condition_max: {accel: 10, gyro: 100}
# The simulated unit's datasheet noise ([sim] noise = "white"): white noise only; its
# bias random walk (accel 2e-6 m/s^2/sqrt(s), gyro 2e-7 rad/s/sqrt(s)) is left to the
# solver's own estimate from the residuals.
noise:
  accel: {white: 100}             # ug/sqrt(Hz)
  gyro: {white: 0.005}            # deg/s/sqrt(Hz)
