// A calibration's numbers: parameters with 1-sigma, residual RMS, condition number, verdict.

import { badge, fixed, h, table } from "./dom.js";
import { REPORT_UNIT, residualInReportUnits } from "./units.js";

/** The pass/fail badge with the failure messages of calibration c. */
export function verdict(c) {
  return h("div", { class: "verdict" },
    badge(c.passed ? "pass" : "fail"),
    c.failures.length ? h("ul", { class: "failures" }, c.failures.map((f) => h("li", {}, f.message))) : null);
}

/** The parameter table (report units) and the triads' residual RMS and condition numbers. */
export function calibrationSummary(c) {
  const rows = Object.entries(c.params).map(([name, p]) => [
    name, fixed(p.report_estimate, 3), `± ${fixed(p.report_sigma, 3)}`, p.report_unit,
  ]);
  const triads = Object.keys(c.residual_rms).map((triad) => [
    triad, `${fixed(residualInReportUnits(triad, c.residual_rms[triad]), 4)} ${REPORT_UNIT[triad] ?? ""}`,
    fixed(c.condition[triad], 2),
  ]);
  return h("div", { class: "calibration" },
    verdict(c),
    table(["triad", "residual RMS", "condition number"], triads, "numbers"),
    h("details", { open: true },
      h("summary", {}, "Parameters (estimate, 1-sigma)"),
      table(["parameter", "estimate", "1-sigma", "unit"], rows, "numbers params")));
}
