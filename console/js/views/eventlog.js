// @ts-check
/* The event log a person can read: per record the wall-clock time,
   the run time, the record in plain words (the server's ``text`` from GET /api/v1/log; for a
   record that came over /ws without it, the same wording made here from command and args,
   never raw JSON) and a short "who: command · from → to · outcome" line. Filters: all,
   commands, warnings, mine (the same rules as GET /api/v1/log?filter=); CSV export: the
   server's /api/v1/log.csv for that filter, or made here when the server has none.
   Warnings and errors also go to the notice area (repeats counted there, not stacked). */

import { API, request, session } from "../api.js";
import { notify } from "../notices.js";
import { store, subscribe } from "../store.js";
import { $, clock } from "../util.js";
import { recordKey } from "../ws.js";

export const LOG_MAX = 300;
/** @typedef {"all" | "commands" | "warnings" | "mine"} Filter */
export const FILTERS = /** @type {Filter[]} */ (["all", "commands", "warnings", "mine"]);

/** @typedef {{key: string, type: "command" | "event", data: any, text: string | null,
 *   wallNs: number, li: HTMLLIElement}} Entry */

/** Newest first. @type {Entry[]} */
const entries = [];
/** @type {Map<string, Entry>} */
const byKey = new Map();
/** @type {Filter} */
let filter = "all";
/** null: not known yet; true: GET /log answered with text (so /log.csv is there too) */
/** @type {boolean | null} */
let serverLog = null;
const el = /** @type {{bar: HTMLElement, csv: HTMLAnchorElement, empty: HTMLElement}} */ ({});

// -- plain words (the wording of backend/live/logtext.py, for records that come without) ----

/** @param {unknown} v @param {string} [unit] */
const num = (v, unit = "") => (typeof v === "number" ? `${+v.toPrecision(6)}${unit}` : String(v));

/** An argument value as words: never JSON. @param {unknown} v @returns {string} */
function plain(v) {
  if (v === null || v === undefined) return "none";
  if (Array.isArray(v)) return v.map(plain).join(", ");
  if (typeof v === "object") {
    return Object.entries(/** @type {Record<string, unknown>} */ (v)).map(([k, x]) => `${k} ${plain(x)}`).join(", ");
  }
  return String(v);
}

/** What a command did, in words (no operator, no outcome).
 * @param {string} cmd @param {Record<string, any>} a */
export function commandWords(cmd, a) {
  switch (cmd) {
    case "override":
      return `override to gait ${a.gait ?? "?"}` + (a.expires_s != null ? ` for ${num(a.expires_s, " s")}` : " (no expiry)");
    case "auto":
      return "expired_override" in a ? `override of gait ${a.expired_override} expired: back to auto` : "back to auto";
    case "mode": {
      const target = `${a.mode ?? "?"} (${a.gait || "its default gait"})`;
      return a.armed ? `armed switch to ${target} fired at the wave trough` : `switch to ${target}`;
    }
    case "arm_wave_switch":
      return "mode" in a ? `arm the wave switch to ${a.mode} (${a.gait || "its default gait"})` : "disarm the wave switch";
    case "lease": return "take the control lease" + (a.force ? " by force" : "");
    case "replay_load":
      return `load replay ${a.name ?? "?"} ${a.speed == null ? "as fast as possible" : `at ${num(a.speed)}x`}${a.paused ? " (paused)" : ""}`;
    case "replay_seek": return `seek the replay to ${num(a.t_s, " s")}`;
    case "replay_speed": return `replay speed ${num(a.x)}x`;
    case "replay_loop": return `replay loop ${a.on ? "on" : "off"}`;
    case "replay_step": return `step the replay one leg cycle ${(a.cycles ?? 1) > 0 ? "forward" : "back"}`;
    case "alarm_ack": return `acknowledge the ${String(a.alarm ?? "?").replace(/_/g, " ")} alarm`;
    default: break;
  }
  /** @type {Record<string, string>} */
  const simple = { halt: "HALT", resume: "resume", release: "release the control lease",
    heartbeat: "lease heartbeat", recording_start: "start a recording", recording_stop: "stop the recording",
    replay_play: "play the replay", replay_pause: "pause the replay", training_start: "start training",
    name_terrain: "name a terrain" };
  if (cmd === "name_terrain" && Object.keys(a).length) return `name ${a.cluster ?? a.label ?? "a terrain"} as ${a.name ?? "?"}`;
  const words = simple[cmd] || String(cmd).replace(/_/g, " ");
  const keys = Object.keys(a);
  return simple[cmd] || !keys.length ? words : `${words} (${keys.map((k) => `${k} ${plain(a[k])}`).join(", ")})`;
}

/** The plain-words line for a record without the server's ``text``.
 * @param {"command" | "event"} type @param {any} d */
export function describe(type, d) {
  if (type === "event") return d.severity && d.severity !== "info" ? `${d.severity}: ${d.message}` : String(d.message ?? d.kind);
  if (d.command === "ack") return String(d.reason || `robot ${d.ack || "answered"}`);
  let text = `${commandWords(String(d.command), d.args || {})} by ${d.operator}`;
  if (d.reason) text += ` (“${d.reason}”)`;
  if (d.accepted) return text + " - accepted" + (d.ack === "pending" ? " (sent, awaiting the robot's ack)" : "");
  return text + ` - refused: ${d.refusal || d.code || "?"}`;
}

/** "who: command · from → to · outcome" (what a person scanning for one command reads).
 * @param {any} d */
function detail(d) {
  const change = d.from_state !== d.to_state ? ` · ${d.from_state} → ${d.to_state}` : "";
  const out = d.accepted ? "accepted" + (d.link_seq != null ? ` · sent as seq ${d.link_seq}` : "")
    : `REFUSED ${d.http_status ?? ""}${d.code ? ` (${d.code})` : ""}`;
  return `${d.operator}: ${d.command}${change} · ${out}`;
}

// -- filters (GET /api/v1/log?filter= rules: backend/live/logtext.py matches) ----------------

/** @param {Entry} e @param {Filter} how */
export function passes(e, how) {
  const d = e.data;
  if (how === "all") return true;
  if (how === "commands") return e.type === "command";
  if (how === "warnings") {
    return e.type === "event" ? d.severity === "warning" || d.severity === "error" : !d.accepted;
  }
  return e.type === "command" && !!session.operator && d.operator === session.operator;
}

/** One entry per record, however often it comes (GET /log, /history, live): the feed's own
 * identity of a record (ws.js). @param {any} d @param {"command" | "event"} type */
function keyOf(type, d) {
  return recordKey(type, d) ?? `c:${d.command_id}`;
}

/** @param {Entry} e */
function render(e) {
  const d = e.data;
  const li = e.li;
  if (e.type === "command") {
    const nack = d.command === "ack" && d.ack === "not_acknowledged";
    li.className = d.command === "ack" ? (nack ? "cmd nack" : "cmd ok") : (d.accepted ? "cmd ok" : "cmd refused");
  } else {
    li.className = "event " + (d.severity || "info");
  }
  const wall = document.createElement("span");
  wall.className = "t";
  wall.title = "wall-clock time";
  wall.textContent = new Date(e.wallNs / 1e6).toLocaleTimeString([], { hour12: false });
  const run = document.createElement("span");
  run.className = "rt";
  run.title = "run time";
  run.textContent = typeof d.t_ns === "number" ? clock(d.t_ns) : "–";
  const tag = document.createElement("span");
  tag.className = "tag-src";
  tag.textContent = e.type === "event" ? `[${d.kind}]` : (d.command === "ack" ? "[robot]" : "[audit]");
  const msg = document.createElement("span");
  msg.className = "msg";
  msg.textContent = (d.command === "ack" ? d.reason : null) || e.text || describe(e.type, d);
  const parts = [wall, " ", run, " ", tag, " ", msg];
  if (e.type === "command" && d.command !== "ack") {
    const who = document.createElement("span");
    who.className = "detail";
    who.textContent = detail(d);
    parts.push(" ", who);
  }
  li.replaceChildren(...parts);
  li.hidden = !passes(e, filter);
}

/** Add (or, from GET /log, complete) one record.
 * @param {"command" | "event"} type @param {any} d @param {{text?: string, wallNs?: number}} [extra] */
function add(type, d, extra = {}) {
  if (!d || typeof d !== "object") return;
  const key = keyOf(type, d);
  const known = byKey.get(key);
  if (known) {
    if (extra.text) known.text = extra.text;
    if (extra.wallNs) known.wallNs = extra.wallNs;
    render(known);
    return;
  }
  const e = /** @type {Entry} */ ({ key, type, data: d, text: extra.text || null,
    wallNs: extra.wallNs || wallOf(d), li: document.createElement("li") });
  render(e);
  // Newest first, by wall-clock time (records from GET /log are older than live ones).
  let i = 0;
  while (i < entries.length && entries[i].wallNs > e.wallNs) i++;
  const list = $("log");
  list.insertBefore(e.li, entries[i]?.li ?? null);
  entries.splice(i, 0, e);
  byKey.set(key, e);
  while (entries.length > LOG_MAX) {
    const old = /** @type {Entry} */ (entries.pop());
    old.li.remove();
    byKey.delete(old.key);
  }
  showEmpty();
}

/** Wall-clock ns of a record without one: now, less how far behind the latest state it is
 * (history records arrive late). @param {any} d */
function wallOf(d) {
  const now = Date.now() * 1e6;
  const t = store.state?.t_ns;
  if (typeof d.t_ns !== "number" || typeof t !== "number" || d.t_ns > t) return now;
  return now - Math.min(t - d.t_ns, 600e9);
}

function showEmpty() {
  const shown = entries.some((e) => !e.li.hidden);
  el.empty.hidden = shown;
  el.empty.textContent = filter === "mine" && !session.operator
    ? "type your operator name (top left) to see your commands" : "nothing to show for this filter";
}

/** @param {Filter} how */
function setFilter(how) {
  filter = how;
  for (const b of el.bar.querySelectorAll("button")) b.setAttribute("aria-pressed", String(b.dataset.filter === how));
  for (const e of entries) e.li.hidden = !passes(e, how);
  showEmpty();
  updateCsv();
}

function updateCsv() {
  const q = filter === "all" ? "" : `&filter=${filter}`;
  el.csv.href = `${API}/log.csv?limit=500${q}`;
}

/** A CSV cell a spreadsheet shows as text (as the server's log.csv: no formula injection).
 * @param {unknown} v */
export function csvCell(v) {
  let t = v === null || v === undefined ? "" : String(v);
  if (/^[=+\-@\t\r]/.test(t)) t = "'" + t;
  return /[",\r\n]/.test(t) ? `"${t.replace(/"/g, '""')}"` : t;
}

/** The shown records as CSV (the server's columns), oldest first. */
export function clientCsv() {
  const rows = [["wall_time_utc", "wall_ns", "run_t_s", "type", "what", "severity", "operator", "accepted", "text"]];
  for (const e of [...entries].reverse()) {
    if (!passes(e, filter)) continue;
    const d = e.data, cmd = e.type === "command";
    rows.push([new Date(e.wallNs / 1e6).toISOString(), String(Math.round(e.wallNs)),
      ((d.t_ns ?? 0) / 1e9).toFixed(3), e.type, cmd ? d.command : d.kind,
      cmd ? (d.accepted ? "info" : "warning") : d.severity, cmd ? d.operator : "",
      cmd ? (d.accepted ? "yes" : "no") : "", e.text || describe(e.type, d)]);
  }
  return rows.map((r) => r.map(csvCell).join(",")).join("\r\n") + "\r\n";
}

/** @param {Blob} blob */
function download(blob) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = "gaitwise-log.csv";
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 10000);
}

/** The server's CSV needs X-Operator for "mine" (a link cannot send it); a server without
 * GET /log.csv gets the CSV made here. @param {MouseEvent} ev */
async function exportCsv(ev) {
  if (serverLog && filter !== "mine") return;  // the link downloads it
  ev.preventDefault();
  if (serverLog) {
    try {
      const res = await fetch(el.csv.href, { headers: { "X-Operator": session.operator } });
      if (res.ok) { download(await res.blob()); return; }
    } catch (_) { /* made here instead */ }
  }
  download(new Blob([clientCsv()], { type: "text/csv;charset=utf-8" }));
}

/** The server's records (with text and wall-clock time) for what this page has missed: on
 * open, and each time the socket is live (the first time too). */
export async function load() {
  try {
    const recs = await request("GET", "/log?limit=300");
    if (!Array.isArray(recs)) return;
    serverLog = recs.length === 0 || recs.some((r) => typeof r?.text === "string");
    for (const r of recs) {
      if (r && (r.type === "command" || r.type === "event")) {
        add(r.type, r.data, { text: typeof r.text === "string" ? r.text : undefined,
          wallNs: typeof r.wall_ns === "number" ? r.wall_ns : undefined });
      }
    }
  } catch (_) {
    serverLog = false;  // an older server: the feed and GET /history fill the log
  }
}

/** @param {import("../wire").OperatorCommandMsg} c @param {import("../store.js").Meta} meta */
function onCommand(c, meta) {
  // Lease heartbeats are audited server-side; listing every one would drown the log.
  if (c.accepted && c.command === "lease" && c.args && c.args.heartbeat) return;
  add("command", c);
  if (c.command === "ack" && c.ack === "not_acknowledged" && !meta.history) {
    notify(c.reason || "the robot did not acknowledge", "error");
  }
}

/** @param {import("../wire").OperatorEventMsg} e @param {import("../store.js").Meta} meta */
function onEvent(e, meta) {
  add("event", e);
  const sev = e.severity || "info";
  if (sev !== "info" && !meta.history) notify(e.message, sev);
}

function build() {
  const card = $("log-card");
  const bar = document.createElement("div");
  bar.className = "log-tools";
  bar.setAttribute("role", "group");
  bar.setAttribute("aria-label", "log filter");
  for (const how of FILTERS) {
    const b = document.createElement("button");
    b.type = "button";
    b.className = "btn btn-small log-filter";
    b.dataset.filter = how;
    b.textContent = how;
    b.setAttribute("aria-pressed", String(how === filter));
    b.onclick = () => setFilter(how);
    bar.append(b);
  }
  const csv = document.createElement("a");
  csv.className = "btn btn-small log-csv";
  csv.textContent = "export CSV";
  csv.download = "gaitwise-log.csv";
  csv.onclick = exportCsv;
  bar.append(csv);
  const empty = document.createElement("div");
  empty.className = "muted log-empty";
  empty.hidden = true;
  Object.assign(el, { bar, csv, empty });
  $("log").before(bar, empty);
  updateCsv();
}

export function init() {
  build();
  subscribe("command", onCommand);
  subscribe("event", onEvent);
  // Again once the socket is live (every time it is): what the server logged between this
  // load and the socket joining reaches the page in GET /history, unless that failed (its
  // 5 s timeout under load) or the record was evicted from its ring; GET /log has every
  // record with its text.
  subscribe("connected", () => { load(); });
  // "mine" follows the operator name as it is typed.
  $("operator").addEventListener("input", () => { if (filter === "mine") setFilter("mine"); });
  load();
}
