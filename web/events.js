// The service's event stream (GET /api/v1/events) read through fetch, so it can send the key.

import { authHeaders } from "./api.js";

const FIRST_DELAY_MS = 1000;
const LONGEST_DELAY_MS = 15000;

/** Split SSE text into messages {name, id, data}; returns the unfinished tail. */
export function parseEvents(text, onMessage) {
  const blocks = text.split(/\r?\n\r?\n/);
  const tail = blocks.pop();
  for (const block of blocks) {
    const fields = { event: "message", data: [] };
    for (const line of block.split(/\r?\n/)) {
      if (!line || line.startsWith(":")) continue;
      const colon = line.indexOf(":");
      const field = colon < 0 ? line : line.slice(0, colon);
      const value = colon < 0 ? "" : line.slice(colon + 1).replace(/^ /, "");
      if (field === "data") fields.data.push(value);
      else fields[field] = value;
    }
    if (fields.data.length) {
      onMessage({ name: fields.event, id: fields.id ?? null, data: JSON.parse(fields.data.join("\n")) });
    }
  }
  return tail;
}

/**
 * Follow the stream until stop() is called: each message goes to onMessage, onStatus hears
 * "live" or "reconnecting"; a dropped stream is reopened after a growing delay.
 */
export function followEvents(onMessage, onStatus) {
  const controller = new AbortController();
  let delay = FIRST_DELAY_MS;
  let lastId = null;

  async function readOnce() {
    const headers = authHeaders();
    if (lastId) headers["Last-Event-ID"] = lastId;
    const response = await fetch("/api/v1/events", { headers, signal: controller.signal });
    if (!response.ok || !response.body) throw new Error(`event stream: HTTP ${response.status}`);
    onStatus("live");
    delay = FIRST_DELAY_MS;
    const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
    let buffer = "";
    for (;;) {
      const { value, done } = await reader.read();
      if (done) return;
      buffer = parseEvents(buffer + value, (message) => {
        if (message.id) lastId = message.id;
        onMessage(message);
      });
    }
  }

  async function loop() {
    while (!controller.signal.aborted) {
      try {
        await readOnce();
      } catch (error) {
        if (controller.signal.aborted) return;
        console.warn(error);
      }
      onStatus("reconnecting");
      await new Promise((resolve) => setTimeout(resolve, delay));
      delay = Math.min(delay * 2, LONGEST_DELAY_MS);
    }
  }

  loop();
  return { stop: () => controller.abort() };
}
