// The REST API on the same origin: the key in sessionStorage, problems as errors, downloads.

const KEY_NAME = "turncal.apiKey";

export class ApiError extends Error {
  /** A refused or failed call: its HTTP status and its RFC 9457 problem document. */
  constructor(status, problem) {
    super(problem.detail || problem.title || `HTTP ${status}`);
    this.status = status;
    this.problem = problem;
  }
}

export function storedKey() {
  return sessionStorage.getItem(KEY_NAME);
}

export function keepKey(key) {
  sessionStorage.setItem(KEY_NAME, key);
}

export function forgetKey() {
  sessionStorage.removeItem(KEY_NAME);
}

export function authHeaders(key = storedKey()) {
  return key ? { Authorization: `Bearer ${key}` } : {};
}

async function problemOf(response) {
  try {
    return await response.json();
  } catch {
    return { title: response.statusText, status: response.status };
  }
}

/** Call /api/v1 + path; the parsed JSON body, or an ApiError carrying the problem. */
export async function api(path, { method = "GET", body, key } = {}) {
  const headers = authHeaders(key);
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const response = await fetch(`/api/v1${path}`, {
    method,
    headers,
    body: body === undefined ? undefined : JSON.stringify(body),
  });
  if (!response.ok) throw new ApiError(response.status, await problemOf(response));
  if (response.status === 204) return null;
  return response.json();
}

const NEXT_LINK = /<([^>]+)>;\s*rel="next"/;

/** Every item of a paged list (GET /api/v1 + path): its pages followed by their next links. */
export async function apiAll(path) {
  const items = [];
  let url = `/api/v1${path}`;
  while (url) {
    const response = await fetch(url, { headers: authHeaders() });
    if (!response.ok) throw new ApiError(response.status, await problemOf(response));
    items.push(...(await response.json()));
    url = NEXT_LINK.exec(response.headers.get("Link") || "")?.[1];
  }
  return items;
}

/**
 * The key's role. No endpoint states it, so: GET /keys answers 200 for an admin key, and
 * its 403 problem names the role of any other key ("key 'x' has the station role").
 */
export async function findRole(key) {
  try {
    await api("/keys", { key });
    return "admin";
  } catch (error) {
    if (!(error instanceof ApiError) || error.status !== 403) throw error;
    const match = /has the (\w+) role/.exec(error.problem.detail || "");
    return match ? match[1] : "station";
  }
}

/** Fetch path with the key and hand it to the browser as a file named filename. */
export async function download(path, filename) {
  const response = await fetch(`/api/v1${path}`, { headers: authHeaders() });
  if (!response.ok) throw new ApiError(response.status, await problemOf(response));
  const url = URL.createObjectURL(await response.blob());
  const link = document.createElement("a");
  link.href = url;
  link.download = filename;
  document.body.append(link);
  link.click();
  link.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
}

/** Fetch path with the key and show it in a new tab (an HTML report). */
export async function openDocument(path) {
  const response = await fetch(`/api/v1${path}`, { headers: authHeaders() });
  if (!response.ok) throw new ApiError(response.status, await problemOf(response));
  const url = URL.createObjectURL(await response.blob());
  window.open(url, "_blank", "noopener");
  setTimeout(() => URL.revokeObjectURL(url), 60000);
}
