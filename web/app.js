// The dashboard shell: sign-in, the header with STOP, the hash router and the event stream.

import { api, ApiError, findRole, forgetKey, keepKey, storedKey } from "./api.js";
import { h } from "./dom.js";
import { followEvents } from "./events.js";
import { renderLot, renderLots } from "./lots.js";
import { renderRun } from "./run.js";
import { renderStation } from "./station.js";
import { renderUnit } from "./unit.js";

const ROUTES = [
  [/^#\/station$/, renderStation],
  [/^#\/runs\/(\d+)$/, renderRun],
  [/^#\/units\/([^/]+)$/, renderUnit],
  [/^#\/lots$/, renderLots],
  [/^#\/lots\/([^/]+)$/, renderLot],
];

const main = document.getElementById("main");
const session = { role: null, stream: null, view: null };

function canControl() {
  return session.role === "technician" || session.role === "admin";
}

function showSignIn(message) {
  document.body.classList.remove("signed-in");
  const input = h("input", { type: "password", id: "api-key", name: "api-key", autocomplete: "off", required: true, placeholder: "tc_..." });
  const notice = h("p", { class: "error", role: "alert", id: "signin-message" }, message || "");
  const form = h(
    "form",
    { class: "signin card", onsubmit: (event) => { event.preventDefault(); signIn(input.value.trim(), notice); } },
    h("h1", {}, "turncal station"),
    h("label", { for: "api-key" }, "API key"),
    input,
    h("button", { type: "submit", class: "primary" }, "Sign in"),
    notice,
  );
  main.replaceChildren(form);
  input.focus();
}

async function signIn(key, notice) {
  notice.textContent = "Checking the key…";
  try {
    await api("/runs?limit=1", { key });
    session.role = await findRole(key);
  } catch (error) {
    notice.textContent = error instanceof ApiError && error.status === 401
      ? `This key was refused (401): ${error.problem.detail || error.problem.title}`
      : `The service could not be reached: ${error.message}`;
    return;
  }
  keepKey(key);
  start();
}

function signOut() {
  forgetKey();
  session.stream?.stop();
  session.stream = null;
  session.view?.dispose?.();
  session.view = null;
  session.role = null;
  document.getElementById("role").textContent = "";
  showSignIn();
}

async function stopTable() {
  const status = document.getElementById("stop-status");
  status.textContent = "Stopping…";
  try {
    await api("/turntable/stop", { method: "POST" });
    status.textContent = "Stop sent";
  } catch (error) {
    status.textContent = `Stop failed: ${error.message}`;
  }
}

function route() {
  if (!session.role) return;
  session.view?.dispose?.();
  const hash = location.hash || "#/station";
  for (const link of document.querySelectorAll("nav a")) {
    link.classList.toggle("current", hash.startsWith(link.getAttribute("href")));
  }
  for (const [pattern, render] of ROUTES) {
    const match = pattern.exec(hash);
    if (match) {
      main.replaceChildren();
      session.view = render(main, { canControl: canControl(), role: session.role }, ...match.slice(1).map(decodeURIComponent));
      return;
    }
  }
  location.hash = "#/station";
}

function start() {
  document.body.classList.add("signed-in");
  document.getElementById("role").textContent = `signed in: ${session.role}`;
  const link = document.getElementById("stream-status");
  session.stream = followEvents(
    (message) => {
      if (message.name === "message" && message.data?.status === 401) signOut();
      session.view?.onEvent?.(message);
    },
    (status) => { link.textContent = `events: ${status}`; link.dataset.status = status; },
  );
  route();
}

async function boot() {
  document.getElementById("stop").addEventListener("click", stopTable);
  document.getElementById("sign-out").addEventListener("click", signOut);
  window.addEventListener("hashchange", route);
  const key = storedKey();
  if (!key) return showSignIn();
  try {
    session.role = await findRole(key);
  } catch (error) {
    forgetKey();
    return showSignIn(error instanceof ApiError && error.status === 401 ? `This key was refused (401): ${error.problem.detail}` : "");
  }
  start();
}

boot();
