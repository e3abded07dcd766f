// @ts-check
/* Recordings: now, start / stop, the list (newest first, paged with "more"), and a replay
   button per run that follows the lease as it changes. */

import { API, request } from "../api.js";
import { command } from "../commands.js";
import { subscribe } from "../store.js";
import { $, button, setText } from "../util.js";

const PAGE = 50;
let mine = false;
/** @type {any[]} */
let items = [];
let total = 0;

/** Both answers: the old list (oldest first) or {items, total, offset, limit} (newest first).
 * @param {any} body @returns {{items: any[], total: number, paged: boolean}} */
function parse(body) {
  if (Array.isArray(body)) return { items: [...body].reverse(), total: body.length, paged: false };
  if (body && Array.isArray(body.items)) {
    return { items: body.items, total: Number(body.total) || body.items.length, paged: true };
  }
  const list = body && Array.isArray(body.recordings) ? body.recordings : [];
  return { items: list, total: list.length, paged: false };
}

export async function load(more = false) {
  const offset = more ? items.length : 0;
  let got;
  try { got = parse(await request("GET", `/recordings?limit=${PAGE}&offset=${offset}`)); }
  catch (_) { if (!more) { items = []; total = 0; render(); } return; }
  items = more && got.paged ? items.concat(got.items) : got.items;
  total = got.total;
  render();
}

/** @param {any} r */
function row(r) {
  const li = document.createElement("li");
  const name = r.name || r.path || String(r);
  const span = document.createElement("span");
  span.textContent = name + (r.recording_now ? " (recording)" : "");
  span.title = [name, r.course && `course ${r.course}`, r.duration_s && `${Number(r.duration_s).toFixed(0)} s`, r.status]
    .filter(Boolean).join(" · ");
  const dl = document.createElement("a");
  dl.textContent = "mcap";
  dl.href = `${API}/recordings/download/${encodeURIComponent(name)}`;
  li.append(span, dl);
  if (r.rrd) {
    const rrd = document.createElement("a");
    rrd.textContent = "rrd";
    rrd.href = `${API}/recordings/download/${encodeURIComponent(r.rrd)}`;
    li.append(rrd);
  }
  const play = document.createElement("button");
  play.className = "btn btn-small replay-load";
  play.textContent = "replay";
  play.dataset.now = r.recording_now ? "1" : "";
  play.disabled = !mine || !!r.recording_now;
  play.onclick = () => command("replayLoad", { name }, "load replay").then(() => load());
  li.append(play);
  return li;
}

function render() {
  $("rec-list").replaceChildren(...items.map(row));
  const moreBtn = button("rec-more");
  moreBtn.hidden = !(total > items.length);
  setText(moreBtn, `more (${items.length} of ${total})`);
}

/** @param {import("../contracts").State} s */
function renderNow(s) {
  const failed = s.recorder && s.recorder.status === "failed" ? s.recorder : null;
  const now = $("rec-now");
  setText(now, s.recording || (failed
    ? `FAILED: ${failed.path}: ${failed.reason}; ${failed.messages_kept} messages kept (Start records to a new file)`
    : "not recording"));
  now.classList.toggle("rec-failed", !!failed);
}

export function init() {
  button("rec-start").onclick = () => command("recStart", {}, "start recording").then(() => load());
  button("rec-stop").onclick = () => command("recStop", {}, "stop recording").then(() => load());
  button("rec-refresh").onclick = () => load();
  button("rec-more").onclick = () => load(true);
  subscribe("state", (s, meta) => { if (!meta.history) renderNow(s); });
  subscribe("lease", (/** @type {{mine: boolean}} */ l) => {
    mine = l.mine;
    for (const id of ["rec-start", "rec-stop"]) button(id).disabled = !mine;
    for (const b of /** @type {NodeListOf<HTMLButtonElement>} */ (document.querySelectorAll("#rec-list button.replay-load"))) {
      b.disabled = !mine || b.dataset.now === "1";
    }
  });
  subscribe("reconnected", () => load());
}
