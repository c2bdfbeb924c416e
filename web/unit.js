// Unit view: calibration history, approve and revoke, exports, differences between two versions.

import { api, download } from "./api.js";
import { badge, errorBox, fixed, h, table, when, fill } from "./dom.js";

const EXPORTS = [["json", "JSON", "json"], ["csv", "CSV", "csv"], ["c", "C header", "h"]];

function approvers(c) {
  const names = c.reviews.filter((r) => r.action === "approve").map((r) => `${r.actor} (${when(r.at)})`);
  const revoked = c.reviews.filter((r) => r.action === "revoke").map((r) => `revoked by ${r.actor}: ${r.reason ?? ""}`);
  return [...names, ...revoked].join("; ") || "–";
}

/** Per parameter: version a, version b and b - a, in report units. */
function differences(a, b) {
  const names = Object.keys(a.params);
  return table(["parameter", `v${a.version}`, `v${b.version}`, `v${b.version} − v${a.version}`, "unit"],
    names.map((name) => {
      const [pa, pb] = [a.params[name], b.params[name]];
      return [name, fixed(pa.report_estimate, 3), fixed(pb?.report_estimate, 3),
        fixed(pb ? pb.report_estimate - pa.report_estimate : null, 3), pa.report_unit];
    }), "numbers");
}

export function renderUnit(container, { canControl }, serial) {
  const base = `/units/${encodeURIComponent(serial)}`;
  const head = h("section", { class: "card wide" }, h("p", {}, "Loading…"));
  const history = h("section", { class: "card wide" });
  const compare = h("section", { class: "card wide" });
  container.append(h("div", { class: "grid" }, head, history, compare));
  let message = null;

  async function act(version, action, body) {
    try {
      await api(`${base}/calibrations/${version}/${action}`, { method: "POST", body });
      message = null;
    } catch (error) {
      message = error;
    }
    load();
  }

  function revokeForm(version) {
    const reason = h("input", { type: "text", required: true, maxlength: 500, placeholder: "reason", "aria-label": "revoke reason" });
    const form = h("form", { class: "inline", hidden: true,
      onsubmit: (event) => { event.preventDefault(); act(version, "revoke", { reason: reason.value }); } },
    reason, h("button", { type: "submit", class: "danger" }, "Confirm revoke"));
    const open = h("button", { type: "button", "data-action": "revoke", onclick: () => { form.hidden = false; reason.focus(); } }, "Revoke");
    return [open, form];
  }

  function actions(c) {
    if (!canControl) return "";
    return h("span", { class: "row-actions" },
      c.approval !== "approved" ? h("button", { type: "button", "data-action": "approve", onclick: () => act(c.version, "approve") }, "Approve") : null,
      c.approval !== "revoked" ? revokeForm(c.version) : null);
  }

  function exports(c) {
    return h("span", { class: "row-actions" }, EXPORTS.map(([format, text, extension]) => h("button", {
      type: "button", class: "link",
      onclick: () => download(`${base}/calibrations/${c.version}/export?format=${format}`, `${serial}-v${c.version}.${extension}`)
        .catch((error) => { message = error; load(); }),
    }, text)));
  }

  function drawCompare(calibrations) {
    if (calibrations.length < 2) {
      fill(compare, h("h2", {}, "Differences"), h("p", {}, "Only one version: nothing to compare."));
      return;
    }
    const pick = (selected) => h("select", {}, calibrations.map((c) => h("option", { value: c.version, selected: c.version === selected }, `v${c.version}`)));
    const [first, second] = [pick(calibrations[1].version), pick(calibrations[0].version)];
    const result = h("div", { class: "scroll" });
    const show = () => {
      const find = (select) => calibrations.find((c) => c.version === Number(select.value));
      fill(result, differences(find(first), find(second)));
    };
    first.addEventListener("change", show);
    second.addEventListener("change", show);
    fill(compare, h("h2", {}, "Differences"), h("p", {}, "from ", first, " to ", second), result);
    show();
  }

  async function load() {
    try {
      const [unit, calibrations] = await Promise.all([api(base), api(`${base}/calibrations`)]);
      calibrations.sort((a, b) => b.version - a.version);
      fill(head, h("h1", {}, `Unit ${unit.serial}`),
        h("p", {}, `part ${unit.part}, lot `, unit.lot ? h("a", { href: `#/lots/${encodeURIComponent(unit.lot)}` }, unit.lot) : "–",
          `, active version ${unit.active_version ?? "none"}`),
        message ? errorBox(message) : null);
      fill(history, h("h2", {}, "Calibration history"), h("div", { class: "scroll" }, table(
        ["version", "created", "run", "active", "approval", "approved by", "verdict", "export", ""],
        calibrations.map((c) => [`v${c.version}`, when(c.created_at), h("a", { href: `#/runs/${c.run_id}` }, `run ${c.run_id}`),
          c.active ? badge("active", "ok") : "", h("span", { class: "approval", "data-version": c.version }, badge(c.approval)),
          approvers(c), badge(c.passed ? "pass" : "fail"), exports(c), actions(c)]), "history")));
      drawCompare(calibrations);
    } catch (error) {
      fill(head, errorBox(error));
    }
  }

  load();
  return {
    onEvent({ name, data }) {
      if (name === "calibration" && data.serial === serial) load();
    },
  };
}
