// @ts-check
/* The /ws feed: connect, reconnect with backoff (0.5 s doubling to 8 s), history on open, and
   staleness. Publishes "conn" events: {status, ageS, attempt, everConnected}, and
   "connected" {again} / "reconnected" {downS} once a socket is live with its history fed. */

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

/* History + live without loss or repeats. A record has an identity (a command its
   command_id; an event its event_id, from an older server its time, kind and message), and
   it is never cut from the history by time, because time does not order the feed: /ws greets
   a page with the newest state already sent, a command published before the socket joined
   is not live but is in GET /history, and it shares its t_ns with that state while the
   simulator's frames come late (the runtime's clock holds its floor). The old cut, "history
   stops at the first queued t_ns", lost that command (the flaky e2e
   test_csv_export_downloads_the_servers_log). So a history record is fed unless the page
   already has it (live, or from an earlier history: the history is fed again after every
   reconnect); one that also waits in the socket's queue is given at its place in the history
   but as live (records keep the server's order, a live warning still raises its notice); a
   live record the history already gave is dropped (its frame can come after the history's
   answer).

   The pipeline's streams (packet, terrain, gait: one message a leg cycle, each type's t_ns
   rising within a run) are cut per type: a type's history stops where its first queued
   message starts, a live one at or before the newest its history gave is dropped (until one
   passes it), and after a reconnect to the same server (GET /history's server_id) a type's
   history is fed from just after the newest one the page had, if the history still holds
   that one (else, a restarted server or a long gap, all of it). The state keeps the cut by
   time. */

/** Identities remembered (oldest forgotten first): far more than the 120 s of history holds
 * of commands and events, and than the log shows (LOG_MAX). */
export const SEEN_MAX = 5000;
/** @type {Map<string, "history" | "live">} the records this page was fed, and how */
const seen = new Map();

/** The identity of a command or an event (null: any other message, a command without an id).
 * @param {string} type @param {any} d @returns {string | null} */
export function recordKey(type, d) {
  if (!d || typeof d !== "object") return null;
  if (type === "command") return typeof d.command_id === "string" ? `c:${d.command_id}` : null;
  // event_id: the server's (since it has one); an older server's: its time, kind and message.
  if (type === "event") return typeof d.event_id === "string" ? `e:${d.event_id}` : `e:${d.t_ns}:${d.kind}:${d.message}`;
  return null;
}

/** The pipeline's streams, cut per type. */
export const STREAMS = new Set(["packet", "terrain", "gait"]);
/** @type {Map<string, number>} per stream: the newest t_ns fed (live or history) */
const lastT = new Map();
/** @type {Map<string, number>} per stream: the newest t_ns the last history gave */
const histT = new Map();
/** GET /history's server_id last time (null: not said, an older server) */
let historyServer = /** @type {string | null} */ (null);

/** @param {string} key @param {"history" | "live"} how */
function remember(key, how) {
  seen.delete(key);
  seen.set(key, how);
  if (seen.size > SEEN_MAX) seen.delete(/** @type {string} */ (seen.keys().next().value));
}

/** @param {string} raw @returns {any} the message, or null if it is not one */
function parse(raw) {
  /** @type {any} */
  let m;
  try { m = typeof raw === "string" ? JSON.parse(raw) : raw; } catch (_) { return null; }
  if (!m || typeof m.type !== "string" || m.data === undefined) return null;
  return m;
}

/** Hand one message to the store, once per record.
 * @param {any} m a parsed message @param {boolean} history  from GET /history
 * @param {boolean} [queued]  a history record that also waits in the socket's queue: given
 *   (as live) at its place in the history, so records keep the server's order; its queued
 *   copy is dropped then */
function feed(m, history, queued = false) {
  const key = recordKey(m.type, m.data);
  if (key !== null) {
    if (history) {
      const known = seen.has(key);
      // "history": the next live copy is one the page has (for a queued record, that copy).
      if (!known || queued) remember(key, "history");
      if (known) return;
    } else {
      const given = seen.get(key) === "history";
      remember(key, "live");
      if (given) return;
    }
  }
  const t = m.data?.t_ns;
  if (STREAMS.has(m.type) && typeof t === "number") {
    const given = histT.get(m.type);
    if (history) histT.set(m.type, Math.max(given ?? t, t));
    else if (given !== undefined) {
      if (t <= given) return;  // the history gave it: its frame came after the answer
      histT.delete(m.type);
    }
    lastT.set(m.type, t);
  }
  publish(m.type, m.data, { history: history && !queued });
}

/** A live message off the socket. @param {string} raw */
function dispatch(raw) {
  const m = parse(raw);
  if (m) feed(m, false);
}

/** The last 120 s from the server (GET /history), fed before the live messages that arrived
 * while it loaded. A server without the route: nothing to feed.
 * @param {string[]} queued */
async function feedHistory(queued) {
  histT.clear();  // of an earlier socket
  try {
    const h = await request("GET", "history", undefined, { timeoutMs: 5000 });
    const items = Array.isArray(h?.messages) ? h.messages : [];
    // The records waiting in the queue (given as live at their place in the history); per
    // stream, where its queued messages start; the state's history stops where the first
    // other queued message starts.
    /** @type {Set<string>} */
    const waiting = new Set();
    /** @type {Map<string, number>} */
    const firstLiveOf = new Map();
    let firstLive = Infinity;
    for (const raw of queued) {
      const m = parse(raw);
      if (!m) continue;
      const key = recordKey(m.type, m.data);
      const t = m.data?.t_ns;
      if (key !== null) waiting.add(key);
      else if (typeof t !== "number") continue;
      else if (STREAMS.has(m.type)) { if (!firstLiveOf.has(m.type)) firstLiveOf.set(m.type, t); }
      else if (firstLive === Infinity) firstLive = t;
    }
    // After a reconnect to the same server (a restarted one's run time starts again, and a
    // simulator with the same seed makes the same t_ns): per stream, the place of the newest
    // message the page has.
    const server = typeof h?.server_id === "string" ? h.server_id : null;
    const same = server !== null && server === historyServer;
    historyServer = server;
    /** @type {Map<string, number>} */
    const resumeAt = new Map();
    if (same) {
      items.forEach((/** @type {any} */ m, /** @type {number} */ i) => {
        const t = m?.data?.t_ns;
        if (STREAMS.has(m?.type) && typeof t === "number" && t === lastT.get(m.type)) resumeAt.set(m.type, i);
      });
    }
    let cut = false;
    for (const [i, item] of items.entries()) {
      const m = parse(item);
      if (!m) continue;
      const key = recordKey(m.type, m.data);
      if (key !== null) {
        feed(m, true, waiting.has(key));
        continue;
      }
      const t = m.data?.t_ns;
      if (STREAMS.has(m.type)) {
        if (i <= (resumeAt.get(m.type) ?? -1) || (typeof t === "number" && t >= (firstLiveOf.get(m.type) ?? Infinity))) continue;
        feed(m, true);
        continue;
      }
      if (cut || (typeof t === "number" && t >= firstLive)) { cut = true; continue; }
      feed(m, true);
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
    for (const raw of held) dispatch(raw);
    setStatus("live");
    publish("connected", { again });
    if (again) publish("reconnected", { downS: lostSince ? (performance.now() - lostSince) / 1000 : 0 });
    lostSince = 0;
  };
  ws.onmessage = (ev) => {
    store.lastMessageMs = performance.now();
    if (queue) { queue.push(ev.data); return; }
    dispatch(ev.data);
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
