// Small DOM and formatting helpers shared by the views.

/** An element: h("td", {class: "num"}, "1.0", otherNode). Attributes starting "on" are listeners. */
export function h(tag, attributes = {}, ...children) {
  const element = document.createElement(tag);
  for (const [name, value] of Object.entries(attributes)) {
    if (value === undefined || value === null || value === false) continue;
    if (name.startsWith("on")) element.addEventListener(name.slice(2), value);
    else element.setAttribute(name, value === true ? "" : value);
  }
  element.append(...children.flat().filter((c) => c !== null && c !== undefined && c !== false));
  return element;
}

/** A table from a header row and rows of cells (strings or nodes). */
export function table(headers, rows, className = "") {
  return h(
    "table",
    { class: className },
    h("thead", {}, h("tr", {}, headers.map((text) => h("th", {}, text)))),
    h("tbody", {}, rows.map((cells) => h("tr", {}, cells.map((cell) => h("td", {}, cell))))),
  );
}

export function fixed(value, digits = 3) {
  return value === null || value === undefined || Number.isNaN(value) ? "–" : value.toFixed(digits);
}

export function when(iso) {
  return iso ? new Date(iso).toLocaleString() : "–";
}

/** "12 s", "3 min 20 s" for a duration in seconds. */
export function duration(seconds) {
  if (seconds === null || seconds === undefined) return "–";
  const whole = Math.max(0, Math.round(seconds));
  return whole < 60 ? `${whole} s` : `${Math.floor(whole / 60)} min ${whole % 60} s`;
}

export function badge(text, kind = text) {
  return h("span", { class: `badge badge-${kind}` }, text);
}

/** The message of an error for the page (a problem's detail, or the error text). */
export function errorBox(error) {
  const status = error.status ? ` (${error.status})` : "";
  return h("p", { class: "error", role: "alert" }, `Failed${status}: ${error.message}`);
}

/** Replace container's children with the given nodes and strings (null and false left out). */
export function fill(container, ...children) {
  container.replaceChildren(...children.flat().filter((c) => c !== null && c !== undefined && c !== false));
}
