// @ts-check
/* The console's one store: the last state and a ring buffer per /ws message type, plus
   local events ("conn", "lease", "reconnected"). Views subscribe by kind; nothing else
   holds wire data. Part 2 (plots, timeline, alarms) reads the same rings: see README.md. */

/** @typedef {import("./contracts").State} State */
/** @typedef {{history: boolean}} Meta  history: fed from GET /history, not live */
/** @typedef {(data: any, meta: Meta) => void} Handler */

/** Ring sizes per message type (state at 20 Hz: 120 s). */
export const RING_SIZE = /** @type {Record<string, number>} */ ({
  state: 2400, terrain: 600, gait: 300, packet: 600, command: 300, event: 300, power: 600,
});

/** @type {Map<string, Set<Handler>>} */
const handlers = new Map();
/** @type {Map<string, any[]>} */
const rings = new Map();

export const store = {
  /** @type {State | null} */
  state: null,
  /** performance.now() of the last message from the server (0: none yet) */
  lastMessageMs: 0,
  /** the last state's receipt time (performance.now()) */
  lastStateMs: 0,
};

/** Call ``fn(data, meta)`` for every message of ``kind``; returns the unsubscribe function.
 * @param {string} kind @param {Handler} fn */
export function subscribe(kind, fn) {
  let set = handlers.get(kind);
  if (!set) { set = new Set(); handlers.set(kind, set); }
  set.add(fn);
  return () => { set?.delete(fn); };
}

/** The buffered messages of ``kind``, oldest first (do not modify).
 * @param {string} kind @returns {readonly any[]} */
export function ring(kind) {
  return rings.get(kind) || [];
}

/** Hand one message to the store: buffered (wire kinds), then every subscriber.
 * @param {string} kind @param {any} data @param {Partial<Meta>} [meta] */
export function publish(kind, data, meta = {}) {
  const m = { history: !!meta.history };
  const size = RING_SIZE[kind];
  if (size) {
    let buf = rings.get(kind);
    if (!buf) { buf = []; rings.set(kind, buf); }
    // A new run (or a replay seek back) restarts its clock: the old history is of another run.
    const last = buf[buf.length - 1];
    if (last && typeof data?.t_ns === "number" && typeof last.t_ns === "number" && data.t_ns < last.t_ns
        && kind === "state") buf.length = 0;
    buf.push(data);
    if (buf.length > size) buf.splice(0, buf.length - size);
  }
  if (kind === "state") {
    store.state = data;
    if (!m.history) store.lastStateMs = performance.now();
  }
  for (const fn of handlers.get(kind) || []) {
    try { fn(data, m); } catch (err) { console.error(`view for ${kind} failed`, err); }
  }
}
