// @ts-check
/* The replay timeline: a scrubber over the loaded recording with time labels, terrain bands
   (truth above, the estimate below), gait-switch and operator-event markers (a click seeks
   there), one-leg-cycle steps back and forward, and the loop toggle. Drag the track to seek.
   Shown only while a replay is loaded.

   When a replay is loaded the bands and markers come at once from the server's index of the
   whole recording (GET /api/v1/replay/index: truth, the estimate recorded with the run, gait
   switches, commands and events), so markers ahead of the position can be clicked. Until the
   index arrives, and whenever the server has none (an older server, a live run), they are
   what this console has seen of the replay (its states, gait decisions, commands and events,
   live and from GET /history): a part not played yet is empty (grey). With the index, the
   page still adds the markers of this session (an override during the replay; a gait switch
   of a what-if pipeline unless the recording has one within 1.5 s). Message times are put
   on the recording's clock with the latest state: position = t_ns - (state.t_ns -
   replay.position_ns) (the replay shifts t_ns by a loop's length on each pass, so the offset,
   not t_ns, says where a message is). */

import { request } from "../api.js";
import { command } from "../commands.js";
import { store, subscribe } from "../store.js";
import { terrainColor } from "../terrains.js";
import { $, clock, cssVar, setText } from "../util.js";

/** Bins along the recording for the terrain bands. */
export const BINS = 600;
/** A position that moves on by more than this many bins between two states jumped (a seek
 * or a loop): the bins between are not filled. */
const MAX_FILL_BINS = 30;
/** A gait change seen in the states within this of a gait decision's marker is that one. */
const SAME_MARK_S = 1.5;
const MAX_MARKERS = 400;
/** The index's markers (the server bounds them to 2000). */
const MAX_INDEX_MARKERS = 2000;
/** Tries to fetch the index of one replay (it is built once, the first try may wait). */
const INDEX_TRIES = 4;
/** Commands that move the replay itself or keep the lease: not events on its timeline. */
const QUIET_COMMANDS = /^(replay_|lease$|heartbeat$|release$|ack$|alarm_ack$)/;
/** Events about the source itself ("now playing ...", its end, its read notes), not a moment
 * of the run: no marker (the loop can publish the new replay's first state before the
 * switch's "now playing", which then landed at 0 s as a marker of the recording). */
const SOURCE_EVENTS = /^source_(changed|ended|note)$/;

/** @typedef {{p_s: number, kind: "gait" | "event" | "command", label: string, severity: string}} Marker */

/** What this console has seen of the loaded recording. */
const run = {
  key: "",
  duration_s: 0,
  /** @type {(string | null)[]} */ truth: [],
  /** @type {(string | null)[]} */ estimate: [],
  /** @type {Marker[]} */ markers: [],
  /** state.t_ns - replay.position_ns of the latest state (null: no state of this run yet) */
  /** @type {number | null} */ offsetNs: null,
  lastBin: -1,
  lastSeek: -1,
  lastLoop: -1,
  /** @type {string | null} */ lastGait: null,
  /** messages that came before this run's first state */
  /** @type {{kind: string, data: any}[]} */ pending: [],
  /** where the bands and markers come from: "seen" (this page's messages) or "index" */
  /** @type {"seen" | "index"} */ source: "seen",
  /** the index's notes (thinned, damaged file), shown under the track */
  /** @type {string[]} */ notes: [],
};

let mine = false;
/** The card's parts (made by build(); not in the page until then). */
const el = /** @type {{pos: HTMLElement, track: HTMLElement, bands: HTMLCanvasElement, markers: HTMLElement,
  needle: HTMLElement, labels: HTMLElement, note: HTMLElement, back: HTMLButtonElement, fwd: HTMLButtonElement,
  loop: HTMLButtonElement}} */ ({});
let dirty = false;
/** @type {number | null} seconds shown while dragging */
let dragS = null;
/** @type {import("../contracts").ReplayInfo | null} */
let replay = null;

/** @param {string} key @param {number} durationS */
function reset(key, durationS) {
  run.key = key;
  run.duration_s = durationS;
  run.truth = new Array(BINS).fill(null);
  run.estimate = new Array(BINS).fill(null);
  run.markers = [];
  run.offsetNs = null;
  run.lastBin = -1;
  run.lastSeek = run.lastLoop = -1;
  run.lastGait = null;
  run.pending = [];
  run.source = "seen";
  run.notes = [];
  dirty = true;
  if (key) loadIndex(key, 0);
}

/** Fill bins from stretches: each bin takes the stretch over its middle.
 * @param {{start_s: number, end_s: number, terrain: string}[]} stretches */
function binsOf(stretches) {
  /** @type {(string | null)[]} */
  const bins = new Array(BINS).fill(null);
  let j = 0;
  for (let i = 0; i < BINS; i++) {
    const mid = (i + 0.5) / BINS * run.duration_s;
    while (j < stretches.length && stretches[j].end_s <= mid) j++;
    const st = stretches[j];
    if (st && st.start_s <= mid) bins[i] = st.terrain;
  }
  return bins;
}

/** Fetch the index of the replay ``key`` and draw from it (from the page's messages
 * meanwhile, and for good if the server has no index). @param {string} key @param {number} tries */
async function loadIndex(key, tries) {
  /** @type {import("../wire").ReplayIndexMsg | null} */
  let ix = null;
  try {
    ix = await request("GET", "/replay/index", undefined, { timeoutMs: 30000 });
  } catch (err) {
    const code = /** @type {any} */ (err).code;
    // 404: a server without the index; no_replay: the replay went (a reset follows).
    if (run.key === key && tries + 1 < INDEX_TRIES && code !== "not_found" && code !== "no_replay") {
      setTimeout(() => { if (run.key === key) loadIndex(key, tries + 1); }, 1000 * (tries + 1));
    }
    return;
  }
  // The answer is for the replay still loaded (the same length) or it is dropped.
  if (run.key !== key || !ix || Math.abs(ix.duration_s - run.duration_s) > 0.001) return;
  run.truth = binsOf(ix.truth || []);
  run.estimate = binsOf(ix.estimate || []);
  const seenMarkers = run.markers;
  run.markers = (ix.markers || []).slice(0, MAX_INDEX_MARKERS).map((m) => ({
    p_s: m.t_s, kind: m.kind, label: String(m.label), severity: m.severity || "info" }));
  run.source = "index";
  // What happened in this session (an override during the replay) stays on the timeline.
  for (const m of seenMarkers) addMarker(m);
  run.notes = [...(ix.notes || []), ...(ix.problem ? [`recording: ${ix.problem}`] : [])];
  dirty = true;
  drawnMarkers = -1;
  schedule();
}

/** @param {number} pS */
const binOf = (pS) => Math.max(0, Math.min(BINS - 1, Math.floor(pS / run.duration_s * BINS)));

/** The message's place on the recording (s since its start), or null if it is not on it.
 * @param {number} tNs */
function placeOf(tNs) {
  if (run.offsetNs === null || typeof tNs !== "number") return null;
  const p = (tNs - run.offsetNs) / 1e9;
  return p >= -0.05 && p <= run.duration_s + 0.05 ? Math.max(0, Math.min(run.duration_s, p)) : null;
}

/** @param {Marker} m */
function addMarker(m) {
  if (run.markers.some((o) => o.kind === m.kind && o.label === m.label && Math.abs(o.p_s - m.p_s) < 0.05)) return;
  if (m.kind === "gait" && run.markers.some((o) => o.kind === "gait" && Math.abs(o.p_s - m.p_s) < SAME_MARK_S)) return;
  run.markers.push(m);
  if (run.markers.length > MAX_MARKERS + (run.source === "index" ? MAX_INDEX_MARKERS : 0)) run.markers.shift();
  dirty = true;
}

/** @param {import("../contracts").State} s */
function onState(s) {
  const r = s.replay;
  replay = r && (r.duration_ns ?? 0) > 0 ? r : null;
  const card = $("replay-timeline");
  if (card.hidden !== !replay) card.hidden = !replay;
  if (!r || !replay) { if (run.key) reset("", 0); return; }
  const key = `${r.path || r.name}|${r.duration_ns}`;
  if (key !== run.key) reset(key, /** @type {number} */ (r.duration_ns) / 1e9);
  const pos = r.position_ns ?? 0;
  run.offsetNs = s.t_ns - pos;
  const pS = pos / 1e9;
  const b = binOf(pS);
  const info = /** @type {Record<string, any>} */ (r);
  const seek = Number(info.seek_count ?? 0), loop = Number(info.loop_index ?? 0);
  const onward = seek === run.lastSeek && loop === run.lastLoop && run.lastBin >= 0
    && b >= run.lastBin && b - run.lastBin <= MAX_FILL_BINS;
  // Between two states the terrain is the earlier one's until this one's bin.
  const from = onward ? run.lastBin + 1 : b;
  const seen = run.source === "seen";
  for (let i = from; seen && i < b; i++) {
    run.truth[i] = run.truth[i] ?? run.truth[run.lastBin];
    run.estimate[i] = run.estimate[i] ?? run.estimate[run.lastBin];
  }
  if (seen && s.truth_terrain) run.truth[b] = s.truth_terrain;
  if (seen && s.terrain) run.estimate[b] = s.terrain;
  if (onward && run.lastGait && s.gait && s.gait !== run.lastGait) {
    addMarker({ p_s: pS, kind: "gait", label: `gait ${run.lastGait} → ${s.gait}`, severity: "info" });
  }
  run.lastGait = s.gait || run.lastGait;
  run.lastBin = b;
  run.lastSeek = seek;
  run.lastLoop = loop;
  dirty = true;
  for (const m of run.pending.splice(0)) onMessage(m.kind, m.data);
}

/** @param {string} kind @param {any} d */
function onMessage(kind, d) {
  if (!run.key || !d) return;
  if (run.offsetNs === null) { if (run.pending.length < 200) run.pending.push({ kind, data: d }); return; }
  const p = placeOf(d.t_ns);
  if (p === null) return;
  if (kind === "terrain" && d.terrain && run.source === "seen") {
    run.estimate[binOf(p)] = d.terrain;
    dirty = true;
  } else if (kind === "gait" && d.switched) {
    addMarker({ p_s: p, kind: "gait", label: `gait ${d.current_gait} → ${d.chosen_gait}`, severity: "info" });
  } else if (kind === "event" && !SOURCE_EVENTS.test(String(d.kind))) {
    addMarker({ p_s: p, kind: "event", label: String(d.message || d.kind), severity: d.severity || "info" });
  } else if (kind === "command" && !QUIET_COMMANDS.test(String(d.command))) {
    addMarker({ p_s: p, kind: "command", label: `${d.operator}: ${String(d.command).replace(/_/g, " ")}`,
      severity: d.accepted ? "info" : "warning" });
  }
}

/** @param {number} tS */
function seekTo(tS) {
  const t = Math.max(0, Math.min(run.duration_s, tS));
  return command("replaySeek", { t_s: Math.round(t * 1000) / 1000 }, `seek to ${clock(t * 1e9)}`);
}

/** Seconds on the recording under a pointer. @param {PointerEvent} e */
function pointerS(e) {
  const rect = el.track.getBoundingClientRect();
  const f = rect.width > 0 ? (e.clientX - rect.left) / rect.width : 0;
  return Math.max(0, Math.min(1, f)) * run.duration_s;
}

/** Runs of equal values as [start, end, value]. @param {(string | null)[]} bins */
function runs(bins) {
  /** @type {[number, number, string | null][]} */
  const out = [];
  for (let i = 0; i < bins.length; i++) {
    const last = out[out.length - 1];
    if (last && last[2] === bins[i]) last[1] = i + 1; else out.push([i, i + 1, bins[i]]);
  }
  return out;
}

function drawBands() {
  const cv = el.bands;
  const ctx = cv.getContext("2d");
  if (!ctx || !cv.clientWidth) return;
  const dpr = devicePixelRatio || 1;
  const w = cv.width = Math.round(cv.clientWidth * dpr), h = cv.height = Math.round(cv.clientHeight * dpr);
  ctx.clearRect(0, 0, w, h);
  const empty = cssVar("--line", "#2e323b");
  const rows = /** @type {[(string | null)[], number, number][]} */ ([[run.truth, 0, 0.35], [run.estimate, 0.42, 1]]);
  for (const [bins, y0, y1] of rows) {
    for (const [a, b, t] of runs(bins)) {
      ctx.fillStyle = t ? terrainColor(t) : empty;
      ctx.fillRect(a / BINS * w, y0 * h, (b - a) / BINS * w + 0.5, (y1 - y0) * h);
    }
  }
}

function drawMarkers() {
  const box = el.markers;
  const buttons = run.markers.map((m) => {
    const b = document.createElement("button");
    b.type = "button";
    b.className = `tl-marker tl-${m.kind} ${m.severity}`;
    b.style.left = `${100 * m.p_s / run.duration_s}%`;
    b.title = `${clock(m.p_s * 1e9)} ${m.label} (click: jump here)`;
    b.setAttribute("aria-label", `${m.label} at ${clock(m.p_s * 1e9)}: jump here`);
    b.dataset.t = m.p_s.toFixed(3);
    b.disabled = !mine;
    b.onpointerdown = (e) => e.stopPropagation();  // a click on a marker is not a drag
    b.onclick = () => { seekTo(m.p_s); };
    return b;
  });
  box.replaceChildren(...buttons);
}

function drawLabels() {
  const box = el.labels;
  const spans = [0, 0.25, 0.5, 0.75, 1].map((f) => {
    const s = document.createElement("span");
    s.style.left = `${100 * f}%`;
    s.textContent = clock(f * run.duration_s * 1e9);
    return s;
  });
  box.replaceChildren(...spans);
}

let drawnKey = "";
let drawnMarkers = -1;
let drawnMine = false;
function draw() {
  if (!replay || $("replay-timeline").hidden) return;
  const pS = dragS ?? (replay.position_ns ?? 0) / 1e9;
  el.needle.style.left = `${100 * pS / run.duration_s}%`;
  const status = replay.ended || replay.finished ? " · ended" : (replay.paused ? " · paused" : "");
  setText(el.pos, `${clock(pS * 1e9)} / ${clock(run.duration_s * 1e9)}${dragS !== null ? " (release to seek)" : status}`);
  const loop = !!(/** @type {Record<string, any>} */ (replay).loop);
  const lb = el.loop;
  setText(lb, loop ? "loop: on" : "loop: off");
  lb.setAttribute("aria-pressed", String(loop));
  if (!dirty) return;
  dirty = false;
  drawBands();
  setText(el.note, "top: truth · bottom: estimate · ▲ gait switch · ● event — " + (run.source === "index"
    ? "the whole recording (its index)" + (run.notes.length ? " · " + run.notes.join(" · ") : "")
    : "what this console has seen of the replay (grey: not played yet)"));
  if (drawnKey !== run.key) { drawLabels(); drawnKey = run.key; }
  if (drawnMarkers !== run.markers.length || drawnMine !== mine) {
    drawMarkers();
    drawnMarkers = run.markers.length;
    drawnMine = mine;
  }
}

let scheduled = false;
function schedule() {
  if (scheduled) return;
  scheduled = true;
  requestAnimationFrame(() => { scheduled = false; draw(); });
}

function build() {
  const card = $("replay-timeline");
  card.innerHTML = `
    <h2>Replay timeline <span id="tl-pos" class="tl-pos"></span></h2>
    <div id="tl-track" class="tl-track" role="slider" aria-label="replay position: drag to seek" tabindex="0">
      <canvas id="tl-bands" class="tl-bands" aria-hidden="true"></canvas>
      <div id="tl-markers" class="tl-markers"></div>
      <div id="tl-needle" class="tl-needle"></div>
    </div>
    <div id="tl-labels" class="tl-labels muted"></div>
    <div class="row tl-controls">
      <button id="tl-back" class="btn" title="Pause and go back one leg cycle">◀ 1 cycle</button>
      <button id="tl-fwd" class="btn" title="Pause and go on one leg cycle">1 cycle ▶</button>
      <button id="tl-loop" class="btn" aria-pressed="false" title="Start again at the end">loop: off</button>
    </div>
    <div id="tl-note" class="muted tl-note"></div>`;
  /** @param {string} id */
  const part = (id) => /** @type {any} */ (card.querySelector("#" + id));
  Object.assign(el, { pos: part("tl-pos"), track: part("tl-track"), bands: part("tl-bands"),
    markers: part("tl-markers"), needle: part("tl-needle"), labels: part("tl-labels"),
    note: part("tl-note"),
    back: part("tl-back"), fwd: part("tl-fwd"), loop: part("tl-loop") });
  const track = el.track;
  track.onpointerdown = (e) => {
    if (!mine || !replay) return;
    track.setPointerCapture(e.pointerId);
    dragS = pointerS(e);
    schedule();
  };
  track.onpointermove = (e) => { if (dragS !== null) { dragS = pointerS(e); schedule(); } };
  /** Release: seek to where the drag ended. @param {number | null} t */
  const release = (t) => {
    if (dragS === null) return;
    const to = t ?? dragS;
    dragS = null;
    seekTo(to);
    schedule();
  };
  track.onpointerup = (e) => release(pointerS(e));
  // Capture lost without a pointerup (the element changed under it): still the drop point.
  track.onlostpointercapture = () => release(null);
  track.onpointercancel = () => { dragS = null; schedule(); };
  track.onkeydown = (e) => {
    if (!mine || (e.key !== "ArrowLeft" && e.key !== "ArrowRight")) return;
    e.preventDefault();
    step(e.key === "ArrowLeft" ? -1 : 1);
  };
  el.back.onclick = () => step(-1);
  el.fwd.onclick = () => step(1);
  el.loop.onclick = () => {
    const on = !(/** @type {Record<string, any>} */ (replay || {}).loop);
    command(/** @type {any} */ ("/replay/loop"), { on }, on ? "loop on" : "loop off");
  };
}

/** @param {-1 | 1} cycles */
function step(cycles) {
  return command(/** @type {any} */ ("/replay/step"), { cycles },
    cycles > 0 ? "one leg cycle forward" : "one leg cycle back");
}

/** Redraw everything now (the bench times it). */
export function redraw() {
  dirty = true;
  drawnMarkers = -1;
  draw();
}

/** The timeline's data (for tests and other views): read only. */
export const timeline = () => run;

export function init() {
  build();
  subscribe("state", (s) => { onState(s); schedule(); });
  for (const kind of ["terrain", "gait", "event", "command"]) {
    subscribe(kind, (d) => { onMessage(kind, d); if (dirty) schedule(); });
  }
  subscribe("lease", (/** @type {{mine: boolean}} */ l) => {
    mine = l.mine;
    for (const b of [el.back, el.fwd, el.loop]) b.disabled = !mine;
    dirty = true;
    schedule();
  });
  if (store.state) { onState(store.state); schedule(); }
  addEventListener("resize", () => { dirty = true; schedule(); });
}
