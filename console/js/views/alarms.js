// @ts-check
/* Alarms: a persistent list (not toasts) of what needs a person's eyes: low battery, the
   console's connection lost, the robot link lost, a failed sensor, unknown terrain, a command
   the robot did not acknowledge. Each alarm says when it was raised and whether it is active;
   "acknowledge" greys it (it stays listed until it clears); a cleared alarm nobody
   acknowledged stays listed (amber) until dismissed. The same alarm is never raised twice
   while it is active or listed: raised again after clearing, its line counts the repeat.
   A badge in the header counts the active unacknowledged alarms; an optional beep (made in
   the page with WebAudio, off by default, kept in localStorage) sounds when one is raised.

   Low battery: the plots view's "battery" store event ({low, voltage_v, threshold_v}) when
   it publishes one; until then state.battery_v below the kept threshold (the plots' key
   "gaitwise.batteryLowV", default 21 V), with the same 0.1 V hysteresis. Alarms come from
   live states only (GET /history replays the past: nothing in it is "now").

   Acknowledging is shared by every page: "acknowledge" sends POST /api/v1/alarms/ack (the
   operator token, not the lease; watchers see the button disabled), the server audits it as
   an ``alarm_ack`` command, and every page greys that alarm when the command reaches it on
   /ws ("acknowledged by ana"). A page that opens later reads GET /api/v1/alarms/acks. An
   acknowledgement covers the alarm as it was when acknowledged: one this page saw raised
   later than that (it cleared and came back) stays red. A page that opens while the alarm is
   already on takes the latest acknowledgement for it (it cannot see whether the alarm came
   back in between). Local only: "dismiss" of a cleared alarm, and the console-connection
   alarm (it is about this page's own link, and the server cannot be reached then). */

import { explain, request, session } from "../api.js";
import { notify } from "../notices.js";
import { store, subscribe } from "../store.js";
import { $, clock, pretty, setText } from "../util.js";

export const SOUND_KEY = "gaitwise.alarmSound";
export const BATTERY_KEY = "gaitwise.batteryLowV";
export const BATTERY_DEFAULT_V = 21.0;
const BATTERY_HYSTERESIS_V = 0.1;

/** @typedef {{id: string, title: string, detail: string, raisedMs: number, raisedRunNs: number | null,
 *   active: boolean, acked: boolean, clearedMs: number | null, count: number, li: HTMLLIElement | null,
 *   ackedBy: string | null, fromStart: boolean}} Alarm */
/** @typedef {{alarm: string, t_ns: number, operator: string}} Ack */

/** Alarms whose acknowledgement is this page's alone. */
const LOCAL_ONLY = new Set(["console-link"]);
/** An acknowledgement covers an alarm this page saw raised up to this long after it (pages
 * see a state a little apart). */
const ACK_SLACK_NS = 1_000_000_000;
/** The latest shared acknowledgement of each alarm id. @type {Map<string, Ack>} */
const acks = new Map();
/** Live states seen: alarms raised on the first one were on before this page opened. */
let liveStates = 0;

/** Listed alarms by id, in the order raised. @type {Map<string, Alarm>} */
const alarms = new Map();
/** The plots view's battery verdict, once it has given one. @type {{low: boolean, voltage_v: number, threshold_v: number} | null} */
let batteryEvent = null;
let ownBatteryLow = false;
let sound = false;
let opened = false;
/** @type {AudioContext | null} */
let audio = null;
const el = /** @type {{list: HTMLOListElement, badge: HTMLButtonElement, sound: HTMLButtonElement, empty: HTMLElement}} */ ({});

/** @returns {number} */
function batteryThreshold() {
  try {
    const v = Number(localStorage.getItem(BATTERY_KEY));
    if (Number.isFinite(v) && v > 0 && v < 1000) return v;
  } catch (_) { /* no storage */ }
  return BATTERY_DEFAULT_V;
}

/** Raise, keep, or clear one alarm.
 * @param {string} id @param {boolean} on @param {string} title @param {string} [detailText] */
function set(id, on, title, detailText = "") {
  const a = alarms.get(id);
  if (on) {
    if (a && a.active) {  // still the same alarm: no repeat, its detail may change
      if (a.detail !== detailText) { a.detail = detailText; render(a); }
      return;
    }
    const now = Date.now();
    const run = store.state?.t_ns ?? null;
    /** @type {Alarm} */
    let raised;
    if (a) {  // listed (cleared, not acknowledged): active again, counted
      Object.assign(a, { active: true, acked: false, ackedBy: null, clearedMs: null, raisedMs: now,
        raisedRunNs: run, detail: detailText, count: a.count + 1, fromStart: false });
      raised = a;
    } else {
      raised = /** @type {Alarm} */ ({ id, title, detail: detailText, raisedMs: now, raisedRunNs: run,
        active: true, acked: false, clearedMs: null, count: 1, li: null, ackedBy: null,
        fromStart: liveStates === 0 && !LOCAL_ONLY.has(id) });
      alarms.set(id, raised);
    }
    const known = acks.get(id);
    if (known && covers(raised, known)) { raised.acked = true; raised.ackedBy = known.operator; }
    render(raised);
    if (!raised.acked) beep();
  } else if (a && a.active) {
    a.active = false;
    a.clearedMs = Date.now();
    acks.delete(id);  // spent: if it comes back it is a new alarm
    if (a.acked) remove(a); else render(a);
  } else {
    return;  // nothing changed (states come at 20 Hz: no DOM work then)
  }
  badge();
}

/** @param {Alarm} a */
function remove(a) {
  a.li?.remove();
  alarms.delete(a.id);
  badge();
}

/** @param {number} ms */
const wall = (ms) => new Date(ms).toLocaleTimeString([], { hour12: false });

/** @param {Alarm} a */
function render(a) {
  if (!a.li) {
    a.li = document.createElement("li");
    a.li.dataset.alarm = a.id;
    el.list.append(a.li);
  }
  const li = a.li;
  li.className = "alarm " + (a.active ? (a.acked ? "acked" : "active") : "cleared");
  const title = document.createElement("b");
  title.className = "alarm-title";
  title.textContent = a.title;
  const info = document.createElement("span");
  info.className = "alarm-info";
  const run = a.raisedRunNs == null ? "" : ` (run ${clock(a.raisedRunNs)})`;
  const by = a.ackedBy ? ` by ${a.ackedBy}` : "";
  const state = a.active ? (a.acked ? `active · acknowledged${by}` : "ACTIVE") : `cleared ${wall(/** @type {number} */ (a.clearedMs))}`;
  info.textContent = `${a.detail ? a.detail + " · " : ""}raised ${wall(a.raisedMs)}${run}${a.count > 1 ? ` · ${a.count}×` : ""} · ${state}`;
  const parts = /** @type {(Node | string)[]} */ ([title, " ", info]);
  if (!a.acked) {
    const ack = document.createElement("button");
    ack.type = "button";
    ack.className = "btn btn-small alarm-ack";
    ack.textContent = a.active ? "acknowledge" : "dismiss";
    ack.onclick = () => { acknowledge(a.id); };
    if (a.active && !LOCAL_ONLY.has(a.id) && !session.token) {
      ack.disabled = true;
      ack.title = "needs the operator token";
    }
    parts.push(" ", ack);
  }
  li.replaceChildren(...parts);
}

/** Whether a shared acknowledgement covers this page's alarm. @param {Alarm} a @param {Ack} k */
function covers(a, k) {
  return a.fromStart || a.raisedRunNs === null || a.raisedRunNs <= k.t_ns + ACK_SLACK_NS;
}

/** A shared acknowledgement (from /ws, the server's list or our own POST). @param {Ack} k */
function applyAck(k) {
  if (!k || typeof k.alarm !== "string" || typeof k.t_ns !== "number") return;
  const old = acks.get(k.alarm);
  if (!old || old.t_ns <= k.t_ns) acks.set(k.alarm, k);
  const a = alarms.get(k.alarm);
  if (!a || !a.active || a.acked || !covers(a, k)) return;
  a.acked = true;
  a.ackedBy = k.operator || null;
  render(a);
  badge();
}

/** Acknowledge for every page (the console-connection alarm: this page only); a cleared
 * alarm is dismissed here. @param {string} id */
export async function acknowledge(id) {
  const a = alarms.get(id);
  if (!a) return;
  if (!a.active) { remove(a); return; }
  if (LOCAL_ONLY.has(id)) {
    a.acked = true;
    render(a);
    badge();
    return;
  }
  const t = store.state?.t_ns ?? a.raisedRunNs ?? 0;
  try {
    const r = await request("POST", "/alarms/ack", { alarm: id, raised_at_ns: a.raisedRunNs });
    applyAck({ alarm: id, t_ns: t, operator: String(r?.operator || "you") });
  } catch (err) {
    notify(`acknowledge ${a.title.toLowerCase()}: ${explain(err)}`, "error");
  }
}

/** The server's latest acknowledgements (on open and after a reconnect). */
async function loadAcks() {
  try {
    const list = await request("GET", "/alarms/acks");
    if (Array.isArray(list)) for (const k of list) applyAck(k);
  } catch (_) { /* an older server has none: acknowledgements stay this page's */ }
}

let badgeKey = "";
function badge() {
  const unacked = [...alarms.values()].filter((a) => a.active && !a.acked).length;
  const active = [...alarms.values()].filter((a) => a.active).length;
  const key = `${unacked}|${active}|${alarms.size}|${opened}`;
  if (key === badgeKey) return;
  badgeKey = key;
  setText(el.badge, unacked ? `⚠ ${unacked} alarm${unacked > 1 ? "s" : ""}` : (active ? `${active} acknowledged` : "no alarms"));
  el.badge.className = "pill alarm-badge " + (unacked ? "pill-bad" : (active ? "pill-warn" : "muted"));
  el.badge.dataset.count = String(unacked);
  el.empty.hidden = alarms.size > 0;
  // Shown while an alarm is listed, or opened from the badge: no space taken when all is well.
  const hidden = alarms.size === 0 && !opened;
  $("alarms").hidden = hidden;
  el.badge.setAttribute("aria-expanded", String(!hidden));
  document.body.classList.toggle("alarmed", unacked > 0);
}

function beep() {
  if (!sound || !audio) return;
  try {
    const osc = audio.createOscillator(), gain = audio.createGain();
    osc.type = "square";
    osc.frequency.value = 880;
    const t = audio.currentTime;
    gain.gain.setValueAtTime(0.0001, t);
    gain.gain.exponentialRampToValueAtTime(0.2, t + 0.02);
    gain.gain.exponentialRampToValueAtTime(0.0001, t + 0.35);
    osc.connect(gain).connect(audio.destination);
    osc.start(t);
    osc.stop(t + 0.4);
  } catch (_) { /* no audio: the list is the alarm */ }
}

/** @param {boolean} on */
function setSound(on) {
  sound = on;
  try { localStorage.setItem(SOUND_KEY, on ? "on" : "off"); } catch (_) { /* no storage */ }
  // The AudioContext starts from this click (browsers allow sound only after a gesture).
  if (on && !audio) { try { audio = new AudioContext(); } catch (_) { audio = null; } }
  if (on && audio && audio.state === "suspended") audio.resume().catch(() => {});
  setText(el.sound, on ? "sound: on" : "sound: off");
  el.sound.setAttribute("aria-pressed", String(on));
}

/** @param {import("../contracts").State} s */
function onState(s) {
  // Low battery (the plots view's verdict wins once it has given one).
  if (!batteryEvent) {
    const v = s.battery_v;
    if (typeof v === "number" && v > 0) {
      const limit = batteryThreshold();
      ownBatteryLow = ownBatteryLow ? v < limit + BATTERY_HYSTERESIS_V : v < limit;
      set("battery", ownBatteryLow, "Low battery", `${v.toFixed(1)} V, below ${limit} V`);
    }
  }
  const failed = new Set(s.failed_sensors || []);
  for (const f of failed) set(`sensor:${f}`, true, "Sensor failed", `${f} reads NaN or infinity`);
  for (const a of alarms.values()) {
    if (a.id.startsWith("sensor:") && a.active && !failed.has(a.id.slice(7))) set(a.id, false, a.title);
  }
  set("terrain", s.terrain === "unknown", "Unknown terrain",
    s.terrain_nearest ? `fits no trained terrain (nearest: ${pretty(s.terrain_nearest)})` : "fits no trained terrain");
  const link = s.link;
  set("robot-link", !!link && link.ever_up && !link.up, "Robot link lost",
    link?.last_message_age_s != null ? `no message for ${link.last_message_age_s.toFixed(1)} s` : "");
  const c = link?.command;
  const what = c ? (c.kind === "gait" ? `gait ${c.gait}` : c.kind.toUpperCase()) : "";
  set("nack", !!c && c.status === "not_acknowledged", "Command not acknowledged",
    c ? `${what} (seq ${c.seq}) has no ack from the robot` : "");
}

/** @param {{status: string, everConnected: boolean}} conn */
function onConn(conn) {
  set("console-link", conn.status === "lost" && conn.everConnected, "Connection to the console lost",
    "the page is reconnecting; values are not live");
}

/** The listed alarms (for tests and other views): read only. */
export const listed = () => [...alarms.values()].map(({ li, ...a }) => a);

function build() {
  const box = $("alarms");
  box.innerHTML = `<div class="alarm-head"><h2>Alarms</h2><span class="alarm-empty muted">no alarms</span>
    <span class="spacer"></span><button type="button" class="btn btn-small alarm-sound" aria-pressed="false"
    title="Beep when an alarm is raised">sound: off</button></div><ol class="alarm-list" aria-live="assertive"></ol>`;
  const badgeEl = document.createElement("button");
  badgeEl.type = "button";
  badgeEl.className = "pill alarm-badge muted";
  badgeEl.title = "Alarms (click: show or hide the list and the sound switch)";
  badgeEl.onclick = () => { opened = !opened; badge(); if (!box.hidden) box.scrollIntoView({ block: "nearest" }); };
  // In the header's controls row (it wraps; the status row does not, and Resume must stay
  // far from HALT), before the theme switch.
  $("theme-toggle").before(badgeEl);
  Object.assign(el, {
    list: box.querySelector(".alarm-list"), sound: box.querySelector(".alarm-sound"),
    empty: box.querySelector(".alarm-empty"), badge: badgeEl,
  });
  el.sound.onclick = () => setSound(!sound);
}

export function init() {
  build();
  let on = false;
  try { on = localStorage.getItem(SOUND_KEY) === "on"; } catch (_) { /* no storage */ }
  // Kept "on": the beep needs one click on the page first (the browser's rule), any click.
  setSound(on);
  if (on) addEventListener("pointerdown", () => setSound(sound), { once: true });
  subscribe("state", (s, meta) => { if (!meta.history) { onState(s); liveStates++; } });
  subscribe("command", (/** @type {any} */ d) => {
    if (d && d.command === "alarm_ack" && d.accepted && d.args && typeof d.args.alarm === "string") {
      applyAck({ alarm: d.args.alarm, t_ns: d.t_ns, operator: d.operator });
    }
  });
  subscribe("reconnected", () => { loadAcks(); });
  loadAcks();
  subscribe("conn", onConn);
  subscribe("battery", (/** @type {{low: boolean, voltage_v: number, threshold_v: number}} */ b) => {
    batteryEvent = b;
    set("battery", !!b.low, "Low battery", `${Number(b.voltage_v).toFixed(1)} V, below ${b.threshold_v} V`);
  });
  badge();
}
