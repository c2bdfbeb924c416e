// Run view: its state, windows, and per slot the calibration with before/after error plots.

import { api, apiAll } from "./api.js";
import { calibrationSummary } from "./calibration.js";
import { runControls } from "./controls.js";
import { badge, errorBox, fixed, h, table, when, fill } from "./dom.js";
import { panel } from "./plot.js";

const AXIS_NAMES = ["x", "y", "z"];
const RAD_TO_DEG = 180 / Math.PI;

/** Measured vs reference for the window's kind: specific force (m/s^2) or rate (deg/s). */
function comparison(w) {
  const isStatic = w.kind === "static";
  const measured = isStatic ? w.measured_specific_force : w.measured_angular_rate.map((v) => v * RAD_TO_DEG);
  const reference = isStatic ? w.reference_specific_force : w.reference_angular_rate.map((v) => v * RAD_TO_DEG);
  const std = isStatic ? w.specific_force_std : w.angular_rate_std.map((v) => v * RAD_TO_DEG);
  const cells = AXIS_NAMES.map((_, i) => `${fixed(measured[i], 4)} / ${fixed(reference[i], 4)}`);
  return [...cells, AXIS_NAMES.map((_, i) => fixed(std[i], 4)).join(" "), isStatic ? "m/s^2" : "deg/s"];
}

function windowsTable(windows) {
  return table(
    ["slot", "seq", "profile", "step", "kind", "samples", "rejected", "lost",
      "x meas / ref", "y meas / ref", "z meas / ref", "std x y z", "unit"],
    windows.map((w) => [String(w.slot), String(w.sequence), w.profile, String(w.step_index), w.kind,
      String(w.sample_count), String(w.rejected_frames), String(w.lost_samples), ...comparison(w)]),
    "numbers windows");
}

/** One triad's three panels (x, y, z): errors before and after the new calibration. */
function triadPlots(residuals, triad) {
  const entries = residuals[triad];
  const unit = residuals.units[triad];
  const what = triad === "accel" ? "Accelerometer error per position" : "Gyro error per rate window";
  const xLabel = triad === "accel" ? "static window (position index)" : "rate window index";
  if (!entries.length) return h("p", {}, `No ${triad} windows.`);
  return h("div", { class: "plots", "data-triad": triad },
    AXIS_NAMES.map((axis, i) => panel({
      title: `${what}, ${axis} axis`,
      xLabel,
      yLabel: `${axis} error (${unit})`,
      series: [
        { name: "before", className: "before", values: entries.map((e) => e.before[i]) },
        { name: "after", className: "after", values: entries.map((e) => e.after[i]) },
      ],
    })));
}

function rmsLine(residuals, triad) {
  const s = residuals.summary[triad];
  const unit = residuals.units[triad];
  return h("p", { class: "meta" }, `${triad} RMS before ${s.rms_before.map((v) => fixed(v, 3)).join(", ")} ${unit}; after ${s.rms_after.map((v) => fixed(v, 3)).join(", ")} ${unit} (x, y, z)`);
}

async function slotSection(slot) {
  const section = h("section", { class: "card wide slot" },
    h("h2", {}, `Slot ${slot.slot}: `, h("a", { href: `#/units/${encodeURIComponent(slot.serial)}` }, slot.serial), " ", badge(slot.status)),
    slot.reason ? h("p", { class: "error" }, slot.reason) : null);
  if (!slot.calibration) {
    section.append(h("p", {}, "No calibration for this slot (yet)."));
    return section;
  }
  const path = `/units/${encodeURIComponent(slot.serial)}/calibrations/${slot.calibration.version}`;
  try {
    const [calibration, residuals] = await Promise.all([api(path), api(`${path}/residuals`)]);
    section.append(
      h("p", {}, `Calibration version ${calibration.version}, solver ${calibration.solver_version}, limits v${calibration.limits_version}`),
      h("div", { class: "slot-body" },
        h("div", { class: "slot-numbers" }, calibrationSummary(calibration)),
        h("div", { class: "slot-plots" },
          h("h3", {}, "Accelerometer errors before and after calibration"), triadPlots(residuals, "accel"), rmsLine(residuals, "accel"),
          h("h3", {}, "Gyro errors before and after calibration"), triadPlots(residuals, "gyro"), rmsLine(residuals, "gyro"))));
  } catch (error) {
    section.append(errorBox(error));
  }
  return section;
}

export function renderRun(container, { canControl }, runIdText) {
  const runId = Number(runIdText);
  const head = h("section", { class: "card wide" }, h("p", {}, "Loading…"));
  const slots = h("div", { class: "slots" });
  const windowsBox = h("section", { class: "card wide" });
  container.append(h("div", { class: "grid" }, head, slots, windowsBox));
  let message = null;

  let latestLoad = 0; // a slower, older answer must not overwrite a newer one

  async function load() {
    const loading = ++latestLoad;
    try {
      const [run, windows] = await Promise.all([api(`/runs/${runId}`), apiAll(`/runs/${runId}/windows`)]);
      if (loading !== latestLoad) return;
      fill(head, 
        h("h1", {}, `Run ${run.id} `, h("span", { id: "run-status" }, badge(run.status))),
        h("p", {}, `lot ${run.lot}, part ${run.part}, started by ${run.created_by}; created ${when(run.created_at)}, ended ${when(run.ended_at)}`),
        h("p", {}, `profiles: ${run.profiles.map((p) => p.name).join(", ")}; step ${run.progress.step} of ${run.progress.steps}`),
        run.reason ? h("p", { class: "error" }, run.reason) : null,
        canControl ? runControls(run, (error) => { message = error; load(); }) : null,
        message ? errorBox(message) : null);
      fill(slots, ...(await Promise.all(run.slots.map(slotSection))));
      fill(windowsBox, h("details", { open: true },
        h("summary", {}, `Windows (${windows.length}): measured / reference per axis, std`),
        h("div", { class: "scroll" }, windowsTable(windows))));
    } catch (error) {
      fill(head, errorBox(error));
    }
  }

  load();
  return {
    onEvent({ name, data }) {
      if (data.run_id === runId && (name === "state" || name === "slot" || name === "calibration")) load();
    },
  };
}
