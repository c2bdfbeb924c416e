// Report units for the solver's SI values (as service/units.py): mg, deg/h, ppm, mrad.

const STANDARD_GRAVITY = 9.80665; // m/s^2 per g
const SECONDS_PER_HOUR = 3600;

/** A triad's residual RMS (SI: m/s^2 or rad/s) in its report unit. */
export function residualInReportUnits(triad, value) {
  return triad === "accel" ? value / (STANDARD_GRAVITY * 1e-3) : (value * 180 * SECONDS_PER_HOUR) / Math.PI;
}

export const REPORT_UNIT = { accel: "mg", gyro: "deg/h" };
