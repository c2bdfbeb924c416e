// Lots: the list with each lot's counts, and one lot's units.

import { apiAll, download, openDocument } from "./api.js";
import { badge, errorBox, h, table, fill } from "./dom.js";

/** The lot report: HTML in a new tab, PDF and CSV as downloads (all fetched with the key). */
function reportLink(lot) {
  const path = (format) => `/lots/${encodeURIComponent(lot)}/report?format=${format}`;
  const safe = lot.replace(/[^0-9A-Za-z_.-]/g, "_");
  const button = (label, action) => h("button", {
    type: "button", class: "link",
    onclick: (event) => action().catch((error) => event.target.after(errorBox(error))),
  }, label);
  return h("span", { class: "report" }, "report: ",
    button("HTML", () => openDocument(path("html"))), " · ",
    button("PDF", () => download(path("pdf"), `report-${safe}.pdf`)), " · ",
    button("CSV", () => download(path("csv"), `report-${safe}.csv`)));
}

export function renderLots(container) {
  const box = h("section", { class: "card wide" }, h("h1", {}, "Lots"), h("p", {}, "Loading…"));
  container.append(h("div", { class: "grid" }, box));
  apiAll("/lots").then((lots) => {
    fill(box, h("h1", {}, "Lots"), lots.length ? h("div", { class: "scroll" }, table(
      ["lot", "part", "units", "calibrated", "passed", "failed", "pending approval", "report"],
      lots.map((l) => [h("a", { href: `#/lots/${encodeURIComponent(l.lot)}` }, l.lot), l.part, String(l.units),
        String(l.calibrated), String(l.passed), String(l.failed), String(l.pending_approval), reportLink(l.lot)]), "numbers"))
      : h("p", {}, "No lots yet."));
  }).catch((error) => box.append(errorBox(error)));
}

export function renderLot(container, _context, lot) {
  const box = h("section", { class: "card wide" }, h("h1", {}, `Lot ${lot}`), h("p", {}, "Loading…"));
  container.append(h("div", { class: "grid" }, box));
  apiAll(`/lots/${encodeURIComponent(lot)}/units`).then((units) => {
    fill(box, h("h1", {}, `Lot ${lot} `, reportLink(lot)), table(
      ["serial", "part", "active version", "latest version", "verdict", "approval"],
      units.map((u) => [h("a", { href: `#/units/${encodeURIComponent(u.serial)}` }, u.serial), u.part,
        u.active_version ? `v${u.active_version}` : "–", u.latest_version ? `v${u.latest_version}` : "–",
        u.passed === null ? "–" : badge(u.passed ? "pass" : "fail"), u.approval ? badge(u.approval) : "–"]), "numbers"));
  }).catch((error) => box.append(errorBox(error)));
}
