// @ts-check
/* Who is here: the lease holder and the number of watchers, for everyone (StateMsg
   ``presence``; hidden when the server does not send it). */

import { subscribe } from "../store.js";
import { $, setText } from "../util.js";

/** @param {import("../contracts").State} s */
function render(s) {
  const p = s.presence;
  const el = $("presence");
  el.hidden = !p;
  if (!p) return;
  const who = p.holder ? `${p.holder} holds the lease` : "nobody holds the lease";
  const n = Number(p.watchers) || 0;
  setText(el, `${who} · ${n} watching`);
  el.title = `${p.clients} console(s) connected`;
}

export function init() {
  subscribe("state", (s, meta) => { if (!meta.history) render(s); });
}
