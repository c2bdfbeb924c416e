// Station view: the table live (dials, angles, rates, mode, interlock), IMU links, the current run.

import { api, apiAll } from "./api.js";
import { runControls } from "./controls.js";
import { badge, duration, errorBox, fixed, h, table, fill } from "./dom.js";
import { AXES, dials } from "./gimbals.js";

const HEALTH_PERIOD_MS = 5000;
const ACTIVE = ["queued", "running", "pausing", "paused", "aborting"];

/** Count window w into counts (per slot: last sample count and rate, rejected frames, lost samples). */
function addWindow(counts, w) {
  const slot = (counts[w.slot] ??= { samples: 0, rate: "–", rejected: 0, lost: 0, windows: 0 });
  slot.samples = w.sample_count;
  // sample rate on the IMU's own clock: samples per second of window
  if (w.duration_s > 0) slot.rate = fixed(w.sample_count / w.duration_s, 1);
  slot.rejected += w.rejected_frames;
  slot.lost += w.lost_samples;
  slot.windows += 1;
}

function linkCounts(windows) {
  const counts = {};
  for (const w of windows) addWindow(counts, w);
  return counts;
}

export function renderStation(container, { canControl }) {
  const picture = dials();
  const tableBox = h("div", { id: "table-numbers" });
  const linksBox = h("div", { id: "imu-links" });
  const runBox = h("div", { id: "current-run" }, h("p", {}, "Loading…"));
  container.append(
    h("div", { class: "grid station" },
      h("section", { class: "card" }, h("h2", {}, "Turntable"), picture.svg, tableBox),
      h("section", { class: "card" }, h("h2", {}, "IMU links"), linksBox),
      h("section", { class: "card wide" }, h("h2", {}, "Current run"), runBox)),
  );
  const state = { run: null, health: null, counts: {}, progress: null, etaAt: 0, message: null, view: null };

  function drawTable(t) {
    picture.update(t.position_deg);
    const interlock = t.interlock_fault ? badge("fault", "failed") : t.interlock_closed ? badge("closed", "ok") : badge("open", "warn");
    fill(tableBox, 
      table(["axis", "angle (deg)", "rate (deg/s)", "mode"],
        AXES.map((axis, i) => [axis, fixed(t.position_deg[i], 3), fixed(t.rate_deg_s[i], 3), t.mode[i]]), "numbers"),
      h("p", {}, "Interlock: ", interlock, "  Link: ", t.connected ? badge("connected", "ok") : badge("disconnected", "failed"),
        t.error ? h("span", { class: "error" }, ` ${t.error}`) : null),
    );
  }

  function drawLinks() {
    const imus = state.health?.imus ?? {};
    const slots = [...new Set([...Object.keys(imus), ...Object.keys(state.counts)])].sort();
    fill(linksBox, slots.length
      ? table(["slot", "link", "windows", "last window samples", "sample rate (Hz)", "rejected frames", "lost samples"],
        slots.map((slot) => {
          const link = imus[slot];
          const count = state.counts[slot] ?? { samples: "–", rate: "–", rejected: "–", lost: "–", windows: "–" };
          return [slot, link ? (link.connected ? badge("connected", "ok") : badge(link.error || "down", "failed")) : "–",
            String(count.windows), String(count.samples), String(count.rate), String(count.rejected), String(count.lost)];
        }), "numbers")
      : h("p", {}, "No IMU reported."));
  }

  function drawRun() {
    const run = state.run;
    if (!run) {
      fill(runBox, h("p", {}, "No run yet. Runs are started by the line (POST /api/v1/runs)."));
      return;
    }
    const stepLine = h("p", { class: "run-step", id: "run-step" });
    const barFill = h("div", { class: "bar-fill" });
    const meta = h("p", { class: "meta" });
    state.view = { stepLine, barFill, meta };
    fill(runBox, 
      h("p", { class: "run-line" },
        h("a", { href: `#/runs/${run.id}` }, `Run ${run.id}`), " ",
        h("span", { id: "run-status" }, badge(run.status)), `  lot ${run.lot}, part ${run.part}`),
      stepLine,
      h("div", { class: "bar", title: "window progress" }, barFill),
      meta,
      table(["slot", "serial", "state", "windows", "calibration"], run.slots.map((s) => [
        String(s.slot), h("a", { href: `#/units/${encodeURIComponent(s.serial)}` }, s.serial),
        h("span", {}, badge(s.status), s.reason ? ` ${s.reason}` : ""), String(s.windows),
        s.calibration ? h("span", {}, `v${s.calibration.version} `, badge(s.calibration.passed ? "pass" : "fail")) : "–",
      ])),
      canControl ? runControls(run, (error) => { state.message = error; refreshRun(run.id); }) : null,
      state.message ? errorBox(state.message) : null,
    );
    drawProgress();
  }

  /** Only the progress texts and bar: progress events come many times a second, and
   * re-creating the buttons with them would swallow a click between press and release. */
  function drawProgress() {
    const run = state.run;
    if (!run || !state.view) return;
    const progress = state.progress ?? run.progress;
    const eta = run.eta_s === null ? null : run.eta_s - (Date.now() - state.etaAt) / 1000;
    const windowPercent = Math.round(100 * (progress.window_fraction ?? 0));
    state.view.stepLine.textContent = `Step ${progress.step} of ${progress.steps}` +
      `  ${progress.profile ?? ""} ${progress.phase ?? ""}` +
      (ACTIVE.includes(run.status) ? `  ETA ${duration(eta)}` : "");
    state.view.barFill.style.width = `${windowPercent}%`;
    state.view.meta.textContent =
      `window ${windowPercent}%, run ${Math.round(100 * (run.progress.fraction ?? 0))}% at the last update`;
  }

  let latestRefresh = 0; // a slower, older answer must not overwrite a newer one

  async function refreshRun(runId) {
    const refresh = ++latestRefresh;
    try {
      const [run, windows] = await Promise.all([api(`/runs/${runId}`), apiAll(`/runs/${runId}/windows`)]);
      if (refresh !== latestRefresh) return;
      Object.assign(state, { run, counts: linkCounts(windows), progress: null, etaAt: Date.now() });
    } catch (error) {
      state.message = error;
    }
    drawRun();
    drawLinks();
  }

  async function refreshHealth() {
    try {
      state.health = await api("/health");
      if (state.health.run_id && state.health.run_id !== state.run?.id) await refreshRun(state.health.run_id);
    } catch (error) {
      state.message = error;
    }
    drawLinks();
  }

  async function load() {
    try {
      drawTable(await api("/turntable"));
      state.health = await api("/health");
      const runId = state.health.run_id ?? (await api("/runs?limit=1"))[0]?.id;
      if (runId) await refreshRun(runId);
      else drawRun();
    } catch (error) {
      fill(runBox, errorBox(error));
    }
    drawLinks();
  }

  load();
  const timer = setInterval(refreshHealth, HEALTH_PERIOD_MS);

  return {
    dispose: () => clearInterval(timer),
    onEvent({ name, data }) {
      const runId = data.run_id;
      if (name === "table") return drawTable(data);
      if (runId === undefined || runId === null) return;
      if (state.run && runId < state.run.id) return; // a newer run is shown
      if (name === "progress") {
        state.progress = data;
        drawProgress();
      } else if (name === "window") {
        addWindow(state.counts, data);
        drawLinks();
      } else if (name === "state" || name === "slot" || name === "calibration") {
        refreshRun(runId);
      }
    },
  };
}
