// @ts-check
/* The live robot link (source=robot): "commanded B (seq 41) · robot walks B, ack 23 ms", or
   NOT ACKNOWLEDGED in red after the ack timeout. */

import { subscribe } from "../store.js";
import { $, fmt, setClass, setText } from "../util.js";

/** @param {HTMLElement} box @param {import("../wire").LinkCommandMsg} c @param {import("../wire").LinkRobotMsg | null | undefined} r */
function renderCommand(box, c, r) {
  box.replaceChildren();
  if (c.seq <= 0) { box.textContent = "no command yet"; return; }
  const what = c.kind === "gait" ? c.gait : c.kind.toUpperCase();
  box.append(document.createTextNode(`commanded ${what} (seq ${c.seq})`));
  const walks = r ? ` · robot walks ${r.gait}` : "";
  if (c.status === "acknowledged") {
    const ms = c.ack_latency_ms == null ? "" : `, ack ${Math.round(c.ack_latency_ms)} ms`;
    box.append(document.createTextNode(`${walks}${ms}`));
    return;
  }
  box.append(document.createTextNode(walks + " · "));
  const flag = document.createElement("span");
  flag.className = c.status === "not_acknowledged" ? "nack" : "pending";
  flag.textContent = c.status === "not_acknowledged" ? "NOT ACKNOWLEDGED" : "pending ack";
  box.append(flag);
}

/** @param {Record<string, number> | undefined} o */
const sum = (o) => Object.values(o || {}).reduce((a, b) => a + b, 0);

/** @param {import("../contracts").State} s */
function render(s) {
  const link = s.link;
  $("link-card").hidden = !link;
  if (!link) return;
  const up = $("link-up");
  setText(up, link.up ? "link up" : "LINK LOST");
  setClass(up, "pill " + (link.up ? "pill-good" : "pill-bad"));
  const c = link.command, r = link.robot;
  const box = $("link-command");
  // Rebuilt only when it changes (states come at 20 Hz): the text stays selectable.
  const key = JSON.stringify([c.seq, c.kind, c.gait, c.status, c.ack_latency_ms, r && r.gait]);
  if (box.dataset.key !== key) { box.dataset.key = key; renderCommand(box, c, r); }
  setText($("link-offset"), fmt(link.clock_offset_ms, 1));
  setText($("link-jitter"), fmt(link.jitter_ms, 1));
  setText($("link-received"), `${sum(link.received)} messages` + (sum(link.malformed) ? ` · ${sum(link.malformed)} malformed` : ""));
  const d = link.dropped || {};
  setText($("link-dropped"), `${d.late || 0} late · ${d.duplicate || 0} duplicate · ${d.out_of_order || 0} out of order`);
  setText($("link-robot"), r
    ? `walks ${r.gait} (${r.mode})${r.deadman ? " · DEAD-MAN: holding its safe gait" : ""} · heard the console ${r.heard_age_s < 0 ? "never" : fmt(r.heard_age_s, 2) + " s ago"}`
    : "no status from the robot yet");
}

export function init() {
  subscribe("state", (s, meta) => { if (!meta.history) render(s); });
}
