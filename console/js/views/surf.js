// @ts-check
/* Surf entry / exit, the wave-timed switch, and the heave plot. */

import { explain, request } from "../api.js";
import { command } from "../commands.js";
import { notify } from "../notices.js";
import { ring, store, subscribe } from "../store.js";
import { $, button, canvas, cssVar, fmt, legless, setText } from "../util.js";

export const HEAVE_S = 40;
let mine = false;

/** The countdown beside an armed switch: ``wave_switch_eta_s`` is the seconds to the next
 * wave trough (when the switch fires), null until the server has seen waves; a server that
 * does not send it at all gets the plain "at the next trough".
 * @param {import("../contracts").State} s */
export function etaText(s) {
  if (!("wave_switch_eta_s" in s)) return "at the next trough";
  const eta = s.wave_switch_eta_s;
  if (typeof eta !== "number" || !Number.isFinite(eta)) return "waiting for a wave";
  return eta <= 0.05 ? "fires now, at this trough" : `fires in ${eta.toFixed(1)} s, at the next trough`;
}

/** @param {import("../contracts").State} s */
function render(s) {
  setText($("heave-now"), fmt(s.heave_m, 2));
  const eta = $("wave-eta");
  let armed = "not armed";
  if (s.wave_switch_armed) {
    armed = `armed: ${s.wave_switch_armed}`;
    let when = etaText(s);
    // On land there are no waves: say so instead of waiting in silence.
    if (s.heave_m == null || Math.abs(s.heave_m) < 0.005) when += " (no waves here: it fires only in the surf)";
    setText(eta, when);
  }
  eta.hidden = !s.wave_switch_armed;
  setText($("armed"), armed);
  $("disarm-switch").hidden = !s.wave_switch_armed;
  buttons();
}

function buttons() {
  const swim = store.state?.mode === "swim";
  // An IMU-only robot's log: these would command an amphibious hexapod's swim gaits.
  const off = !mine || legless(store.state);
  $("surf-no-legs").hidden = !legless(store.state);
  button("surf-enter").disabled = off || swim;
  button("surf-exit").disabled = off || !swim;
  button("arm-switch").disabled = off;
  button("disarm-switch").disabled = !mine;
  setText($("arm-switch"), swim ? "Arm walk (exit) for next trough" : "Arm swim (entry) for next trough");
}

export function draw() {
  const cv = canvas("heave");
  const ctx = cv.getContext("2d");
  if (!ctx || !cv.clientWidth) return;
  const dpr = devicePixelRatio;
  const w = cv.width = cv.clientWidth * dpr, h = cv.height = 80 * dpr;
  ctx.clearRect(0, 0, w, h);
  const states = ring("state");
  /** @type {[number, number][]} */
  const hist = [];
  const t1 = states.length ? states[states.length - 1].t_ns / 1e9 : 0, t0 = t1 - HEAVE_S;
  for (let i = states.length - 1; i >= 0 && states[i].t_ns / 1e9 >= t0; i--) {
    const v = states[i].heave_m;
    if (v !== null && v !== undefined) hist.unshift([states[i].t_ns / 1e9, v]);
  }
  const muted = cssVar("--muted", "#9aa0aa");
  ctx.strokeStyle = cssVar("--line", "#333");
  ctx.beginPath(); ctx.moveTo(0, h / 2); ctx.lineTo(w, h / 2); ctx.stroke();
  if (hist.length < 2) {
    ctx.fillStyle = muted; ctx.font = `${12 * dpr}px sans-serif`;
    ctx.fillText("no heave yet (waves show in the surf)", 6, h / 2 - 6);
    return;
  }
  const amp = Math.max(0.1, ...hist.map((p) => Math.abs(p[1])));
  ctx.strokeStyle = cssVar("--accent", "#4aa3ff"); ctx.lineWidth = 2 * dpr; ctx.beginPath();
  hist.forEach(([t, v], i) => {
    const px = (t - t0) / HEAVE_S * w, py = h / 2 - v / amp * (h / 2 - 4);
    if (i) ctx.lineTo(px, py); else ctx.moveTo(px, py);
  });
  ctx.stroke();
  ctx.fillStyle = muted; ctx.font = `${11 * dpr}px sans-serif`;
  ctx.fillText(`±${amp.toFixed(2)} m, last ${HEAVE_S} s`, 4, 12 * dpr);
}

export function init() {
  button("surf-enter").onclick = () => command("mode", { mode: "swim", reason: "surf entry" }, "surf entry (walk → swim)");
  button("surf-exit").onclick = () => command("mode", { mode: "walk", reason: "surf exit" }, "surf exit (swim → walk)");
  button("arm-switch").onclick = () => {
    const mode = store.state?.mode === "swim" ? "walk" : "swim";
    command("arm", { mode, reason: `timed ${mode === "swim" ? "surf entry" : "surf exit"} at the wave trough` },
      `arm ${mode} for next trough`);
  };
  button("disarm-switch").onclick = async () => {
    try { await request("DELETE", "arm"); notify("wave switch disarmed"); }
    catch (err) { notify("disarm: " + explain(err), "error"); }
  };
  subscribe("state", (s, meta) => { if (!meta.history) render(s); });
  subscribe("lease", (/** @type {{mine: boolean}} */ l) => { mine = l.mine; buttons(); });
}
