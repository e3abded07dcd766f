// @ts-check
/* The event log: audit records (commands) and operator events, newest first. Warnings and
   errors also go to the notice area (repeats counted there, not stacked). */

import { notify } from "../notices.js";
import { subscribe } from "../store.js";
import { $, clock } from "../util.js";

export const LOG_MAX = 300;

/** @param {string} cls @param {number} tNs @param {string} text */
function line(cls, tNs, text) {
  const li = document.createElement("li");
  li.className = cls;
  const t = document.createElement("span");
  t.className = "t";
  t.textContent = clock(tNs);
  li.append(t, document.createTextNode(text));
  const log = $("log");
  log.prepend(li);
  while (log.children.length > LOG_MAX) log.lastChild?.remove();
}

/** @param {import("../wire").OperatorCommandMsg} c @param {import("../store.js").Meta} meta */
function onCommand(c, meta) {
  // Lease heartbeats are audited server-side; listing every one would drown the log.
  if (c.accepted && c.command === "lease" && c.args && c.args.heartbeat) return;
  if (c.command === "ack") {  // the robot's answer to an operator command on the link
    const nack = c.ack === "not_acknowledged";
    line(nack ? "cmd nack" : "cmd ok", c.t_ns, `[robot] ${c.reason}`);
    if (nack && !meta.history) notify(c.reason || "the robot did not acknowledge", "error");
    return;
  }
  const change = c.from_state !== c.to_state ? ` ${c.from_state} → ${c.to_state}` : ` (${c.from_state})`;
  const args = Object.keys(c.args || {}).length ? " " + JSON.stringify(c.args) : "";
  const reason = c.reason ? ` — “${c.reason}”` : "";
  const sent = c.link_seq != null ? ` · sent as seq ${c.link_seq}, waiting for the robot's ack` : "";
  const result = c.accepted ? "accepted" + sent : `REFUSED ${c.http_status}: ${c.refusal}`;
  line(c.accepted ? "cmd ok" : "cmd refused", c.t_ns, `[audit] ${c.operator}: ${c.command}${args}${change}${reason} · ${result}`);
}

/** @param {import("../wire").OperatorEventMsg} e @param {import("../store.js").Meta} meta */
function onEvent(e, meta) {
  const sev = e.severity || "info";
  line("event " + sev, e.t_ns, `[${e.kind}] ${e.message}`);
  if (sev !== "info" && !meta.history) notify(e.message, sev);
}

export function init() {
  subscribe("command", onCommand);
  subscribe("event", onEvent);
}
