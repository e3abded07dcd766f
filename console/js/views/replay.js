// @ts-check
/* The replay card: what is loaded, play / pause, speed, seek. */

import { command } from "../commands.js";
import { store, subscribe } from "../store.js";
import { $, button, fmt, input, select, setText } from "../util.js";

let seeking = false;

/** @param {import("../contracts").ReplayInfo | null | undefined} r */
function render(r) {
  if (!r) { setText($("replay-info"), "live source (load a recording to replay it)"); return; }
  const pos = (r.position_ns ?? 0) / 1e9, dur = (r.duration_ns ?? 0) / 1e9;
  const status = (r.ended || r.finished) ? "finished" : (r.paused ? "paused" : "playing");
  setText($("replay-info"), `${r.name || r.path || "replay"} · ${status} · ${fmt(pos, 1)} / ${fmt(dur, 1)} s · ${r.speed ?? 1}×`);
  if (dur > 0 && !seeking) input("replay-seek").value = String(Math.round(1000 * pos / dur));
}

export function init() {
  button("replay-play").onclick = () => command("replayPlay", {}, "play");
  button("replay-pause").onclick = () => command("replayPause", {}, "pause");
  select("replay-speed").onchange = (e) =>
    command("replaySpeed", { x: parseFloat(/** @type {HTMLSelectElement} */ (e.target).value) }, "replay speed");
  const seek = input("replay-seek");
  seek.oninput = () => { seeking = true; };
  seek.onchange = () => {
    seeking = false;
    const r = store.state?.replay;
    const dur = r ? (r.duration_ns ?? 0) / 1e9 : 0;
    command("replaySeek", { t_s: dur * Number(seek.value) / 1000 }, "seek");
  };
  subscribe("state", (s, meta) => { if (!meta.history) render(s.replay); });
  subscribe("lease", (/** @type {{mine: boolean}} */ l) => {
    for (const id of ["replay-play", "replay-pause", "replay-speed", "replay-seek"]) {
      /** @type {HTMLButtonElement} */ ($(id)).disabled = !l.mine;
    }
  });
}
