// Run control buttons (technician): pause, resume, abort, each a POST on the run.

import { api } from "./api.js";
import { h } from "./dom.js";

const ACTIONS = [
  ["pause", "Pause", ["running"]],
  ["resume", "Resume", ["paused", "interrupted"]],
  ["abort", "Abort", ["running", "pausing", "paused", "queued"]],
];

/** The buttons for run (those its status allows); onDone(error|null) after each call. */
export function runControls(run, onDone) {
  return h(
    "div",
    { class: "controls" },
    ACTIONS.map(([action, text, statuses]) => h(
      "button",
      {
        type: "button",
        class: action === "abort" ? "danger" : "",
        disabled: !statuses.includes(run.status),
        "data-action": action,
        onclick: async (event) => {
          event.target.disabled = true;
          try {
            await api(`/runs/${run.id}/${action}`, { method: "POST" });
            onDone(null);
          } catch (error) {
            onDone(error);
          }
        },
      },
      text,
    )),
  );
}
