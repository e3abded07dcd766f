// @ts-check
/* The header: connection pill, LIVE / REPLAY banner (at every width), source, sensor stall,
   the compact strip, HALTED (the whole header red), and the full-width "connection lost"
   banner with the values' age. */

import { store, subscribe } from "../store.js";
import { $, fmt, legless, pretty, setClass, setText } from "../util.js";
import { conn } from "../ws.js";

/** @param {import("../contracts").State} s */
export function isReplay(s) {
  return !!(s.replay || String(s.source || "").startsWith("replay"));
}

/** @param {import("../contracts").State} s */
function renderState(s) {
  const badSensors = (s.failed_sensors || []).length ? ` — FAILED SENSORS: ${s.failed_sensors?.join(", ")}` : "";
  setText($("source"), `source: ${s.source}${s.running ? "" : " (stopped)"}${badSensors}`);
  $("stall-banner").hidden = !s.stalled;
  setText($("stall-banner"), `SENSOR STALL: ${s.stall_message || "no frames"}`);
  const banner = $("mode-banner");
  const replay = isReplay(s);
  if (replay) {
    const r = s.replay || {};
    const pos = (r.position_ns ?? 0) / 1e9, dur = (r.duration_ns ?? 0) / 1e9;
    const status = (r.ended || r.finished) ? "ended" : (r.paused ? "paused" : "playing");
    const name = r.name || r.path || String(s.source).replace(/^replay:/, "");
    setText(banner, `REPLAY ${name} · ${fmt(pos, 1)} / ${fmt(dur, 1)} s · ${r.speed ?? 1}× · ${status}`);
  } else {
    setText(banner, `LIVE ${s.source}`);
  }
  setClass(banner, replay ? "mode-banner replay" : "mode-banner live");
  document.body.classList.toggle("replay", replay);
  const halted = s.control === "halted";
  document.body.classList.toggle("halted", halted);
  $("halted-banner").hidden = !halted;
  $("resume").hidden = !halted;
  const conf = s.terrain_confidence == null ? "" : Math.round(100 * s.terrain_confidence) + "%";
  setText($("strip-terrain"), `${pretty(s.terrain)} ${conf}`);
  setText($("strip-gait"), s.gait);
  setText($("strip-mode"), s.mode);
  $("strip-mode").hidden = legless(s);  // walk / swim says nothing of an IMU-only robot
  setText($("strip-control"), s.control + (s.control === "override" && s.override_remaining_s != null
    ? ` ${fmt(s.override_remaining_s, 0)} s` : ""));
  renderConn();
}

/** The pill, the lost-connection banner, and every value's age when stale. */
function renderConn() {
  const pill = $("conn");
  const s = store.state;
  const age = conn.ageS == null ? "" : `${conn.ageS.toFixed(1)} s old`;
  if (conn.status === "lost") {
    setText(pill, conn.everConnected ? "offline: reconnecting" : "connecting");
    setClass(pill, "pill pill-bad");
  } else if (conn.status === "connecting") {
    setText(pill, "connecting");
    setClass(pill, "pill pill-warn");
  } else if (conn.status === "stale") {
    setText(pill, `no data: ${age}`);
    setClass(pill, "pill pill-warn");
  } else if (s && isReplay(s)) {
    setText(pill, "replay");
    setClass(pill, "pill pill-replay");
  } else if (s && s.stalled) {
    setText(pill, "live: sensor stall");
    setClass(pill, "pill pill-bad");
  } else {
    setText(pill, "live");
    setClass(pill, "pill pill-good");
  }
  const stale = conn.status === "stale" || (conn.status === "lost" && !!s);
  document.body.classList.toggle("stale", stale);
  for (const el of document.querySelectorAll(".age")) {
    /** @type {HTMLElement} */ (el).hidden = !stale;
    setText(/** @type {HTMLElement} */ (el), age);
  }
  const lost = conn.status === "lost";
  $("link-banner").hidden = !lost;
  setText($("link-banner-text"), conn.everConnected
    ? `connection lost — reconnecting${age ? ` (values ${age})` : ""}`
    : "cannot reach the console server — retrying");
}

export function init() {
  // Every status card says how old its values are when the feed stops.
  for (const h of document.querySelectorAll(".card[data-live] h2")) {
    const age = document.createElement("span");
    age.className = "age";
    age.hidden = true;
    h.append(age);
  }
  subscribe("state", (s, meta) => { if (!meta.history) renderState(s); });
  subscribe("conn", renderConn);
  renderConn();
}
