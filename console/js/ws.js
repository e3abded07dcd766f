// @ts-check
/* The /ws feed: connect, reconnect with backoff (0.5 s doubling to 8 s), history on open, and
   staleness. Publishes "conn" events: {status, ageS, attempt, everConnected}. */

import { publish, store } from "./store.js";
import { request } from "./api.js";

/** @typedef {"connecting" | "live" | "stale" | "lost"} ConnStatus */
/** @typedef {{status: ConnStatus, ageS: number | null, attempt: number, everConnected: boolean}} Conn */

export const BACKOFF_MIN_MS = 500;
export const BACKOFF_MAX_MS = 8000;
/** Values are stale after this long without a state (states come at >= 10 Hz). */
export const STALE_MS = 700;
/** An open socket silent this long is treated as dead: closed and reconnected. */
export const DEAD_MS = 10000;
const WATCH_MS = 250;

const TYPES = "state,command,event,gait,terrain,packet";

/** @type {Conn} */
export const conn = { status: "connecting", ageS: null, attempt: 0, everConnected: false };

/** @type {WebSocket | null} */
let socket = null;
let lostSince = 0;

/** @param {ConnStatus} status */
function setStatus(status) {
  const last = store.lastStateMs || store.lastMessageMs;
  const age = last ? (performance.now() - last) / 1000 : null;
  const changed = conn.status !== status || (status !== "live" && age !== conn.ageS);
  conn.status = status;
  conn.ageS = age;
  if (changed) publish("conn", { ...conn });
}

/** @param {string} raw @param {boolean} history */
function dispatch(raw, history) {
  /** @type {any} */
  let m;
  try { m = typeof raw === "string" ? JSON.parse(raw) : raw; } catch (_) { return; }
  if (!m || typeof m.type !== "string" || m.data === undefined) return;
  publish(m.type, m.data, { history });
}

/** The last 120 s from the server (GET /history), fed before the live messages that arrived
 * while it loaded. A server without the route: nothing to feed.
 * @param {string[]} queued */
async function feedHistory(queued) {
  try {
    const h = await request("GET", "history", undefined, { timeoutMs: 5000 });
    const items = Array.isArray(h?.messages) ? h.messages : [];
    // Live messages queued meanwhile win: history stops where they start.
    let firstLive = Infinity;
    for (const raw of queued) {
      try { const t = JSON.parse(raw)?.data?.t_ns; if (typeof t === "number") { firstLive = t; break; } } catch (_) { /* skip */ }
    }
    for (const m of items) {
      if (typeof m?.data?.t_ns === "number" && m.data.t_ns >= firstLive) break;
      dispatch(m, true);
    }
  } catch (_) { /* no history: the panels fill from the live feed */ }
}

function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const ws = new WebSocket(`${proto}//${location.host}/ws?types=${TYPES}`);
  socket = ws;
  /** @type {string[] | null} live messages held while the history loads */
  let queue = [];
  if (conn.status !== "lost") setStatus("connecting");
  ws.onopen = async () => {
    const again = conn.everConnected;
    conn.attempt = 0;
    conn.everConnected = true;
    store.lastMessageMs = store.lastStateMs = performance.now();
    await feedHistory(queue || []);
    const held = queue || [];
    queue = null;
    for (const raw of held) dispatch(raw, false);
    setStatus("live");
    if (again) publish("reconnected", { downS: lostSince ? (performance.now() - lostSince) / 1000 : 0 });
    lostSince = 0;
  };
  ws.onmessage = (ev) => {
    store.lastMessageMs = performance.now();
    if (queue) { queue.push(ev.data); return; }
    dispatch(ev.data, false);
    // Fresh again: say so at once, not at the next watch tick.
    if (conn.status === "stale" && performance.now() - store.lastStateMs < STALE_MS) setStatus("live");
  };
  ws.onclose = () => {
    if (socket === ws) socket = null;
    if (!lostSince) lostSince = performance.now();
    setStatus("lost");
    const delay = Math.min(BACKOFF_MAX_MS, BACKOFF_MIN_MS * 2 ** conn.attempt++);
    setTimeout(connect, delay);
  };
  ws.onerror = () => ws.close();
}

/* Four times a second: is the feed fresh? Stale values grey out within a second of the feed
   stopping; a socket silent for DEAD_MS is closed (the reconnect follows). */
let lastWatch = 0;
function watch() {
  const now = performance.now();
  // A late tick means this page was frozen (a busy renderer), not that the server went
  // quiet: messages may be waiting behind this timer. Judge the feed on the next tick.
  const late = lastWatch && now - lastWatch > 4 * WATCH_MS;
  lastWatch = now;
  if (late) return;
  const ws = socket;
  if (!ws || ws.readyState !== WebSocket.OPEN) {
    if (conn.status === "lost") setStatus("lost");  // refresh the age
    return;
  }
  const silentMs = performance.now() - (store.lastStateMs || store.lastMessageMs);
  if (silentMs > DEAD_MS) { ws.close(); return; }
  setStatus(silentMs > STALE_MS ? "stale" : "live");
}

export function start() {
  connect();
  setInterval(watch, WATCH_MS);
}
