// @ts-check
/* The gait card, "why this gait", and the gait override controls. */

import { request } from "../api.js";
import { command } from "../commands.js";
import { store, subscribe } from "../store.js";
import { $, button, fmt, input, legless, pretty, select, setClass, setText } from "../util.js";

/** @type {{name: string, mode: string, fc_hz: number, description?: string}[]} */
let gaits = [];
let chosen = false;

/** whether the override list's swim gaits are disabled (null: the list not set up yet) */
/** @type {boolean | null} */
let optionsLegless = null;

/** A robot without leg angles cannot swim: the catalogue's swim gaits are an amphibious
 * hexapod's. A disabled choice would still be sent: the gait walked (or the first allowed)
 * is chosen instead. Run when that changes, not on every state.
 * @param {boolean} noLegs @param {string} walked */
function swimOptions(noLegs, walked) {
  optionsLegless = noLegs;
  const pick = select("override-gait");
  for (const o of pick.options) {
    o.disabled = noLegs && gaits.some((g) => g.name === o.value && g.mode === "swim");
  }
  if (pick.selectedOptions[0]?.disabled) {
    const ok = [...pick.options].filter((o) => !o.disabled);
    pick.value = (ok.find((o) => o.value === walked) || ok[0])?.value ?? "";
  }
}

/** @param {import("../contracts").State} s */
function render(s) {
  setText($("gait-now"), s.gait);
  if (!chosen && gaits.some((g) => g.name === s.gait)) { select("override-gait").value = s.gait; chosen = true; }
  setText($("mode-now"), s.mode);
  setClass($("mode-now"), "tag" + (s.mode === "swim" ? " tag-swim" : ""));
  // Without leg angles the gait's leg-cycle frequency and walk / swim say nothing of this robot.
  const noLegs = legless(s);
  $("mode-now").hidden = noLegs;
  $("fc-line").hidden = noLegs;
  $("no-legs").hidden = !noLegs;
  if (noLegs !== optionsLegless) swimOptions(noLegs, s.gait);
  const ctl = $("control-now");
  const c = s.link?.command;
  if (c && c.command && c.command !== "halt" && c.status !== "acknowledged" && s.control !== "auto") {
    // An operator command on its way to the robot is not done until the robot acks it.
    setText(ctl, `${s.control} (pending ack)`);
    setClass(ctl, "tag tag-pending");
  } else {
    setText(ctl, s.control);
    setClass(ctl, "tag" + (s.control === "override" ? " tag-override" : s.control === "halted" ? " tag-halted" : ""));
  }
  setText($("fc-now"), fmt(s.fc_hz, 3));
  setText($("auto-gait"), s.auto_gait || "–");
  const remaining = s.override_remaining_s;
  $("countdown").hidden = !(s.control === "override" && remaining !== null && remaining !== undefined);
  setText($("countdown-s"), fmt(remaining, 1));
}

/** @param {import("../wire").GaitDecisionMsg} g */
function renderWhy(g) {
  const e = g.explanation;
  $("why-empty").hidden = true;
  $("why").hidden = false;
  setText($("why-from"), g.current_gait);
  setText($("why-to"), g.chosen_gait);
  setText($("why-switched"), g.switched ? "switch" : "stay");
  setText($("why-reason"), e.reason);
  setText($("why-terrain"), `${pretty(e.terrain)} (${Math.round(100 * e.confidence)}%)`);
  setText($("why-strategy"), `${e.strategy}, ${e.packets_used} packets`);
  setText($("why-rule"), e.rule);
  setText($("why-value"), `${e.utility}: ${fmt(e.value, 3)} vs threshold ${fmt(e.threshold, 3)}`);
  $("why-alts").replaceChildren(...e.alternatives.map((a) => {
    const tr = document.createElement("tr");
    for (const v of [a.gait, fmt(a.utility, 3), fmt(a.value, 3)]) {
      const td = document.createElement("td"); td.textContent = v; tr.append(td);
    }
    return tr;
  }));
}

export async function loadGaits() {
  try { gaits = await request("GET", "gaits"); } catch (_) { return; }
  if (!Array.isArray(gaits)) { gaits = []; return; }
  select("override-gait").replaceChildren(...gaits.map((g) => {
    const o = document.createElement("option");
    o.value = g.name;
    o.textContent = `${g.name} · ${g.mode} · ${Number(g.fc_hz).toFixed(2)} Hz`;
    o.title = g.description || "";
    return o;
  }));
  optionsLegless = null;  // new options: set them up again
  if (store.state) render(store.state);
}

function overrideBody() {
  /** @type {{gait: string, reason: string, expires_s?: number}} */
  const body = { gait: select("override-gait").value, reason: input("override-reason").value.trim() };
  const exp = parseFloat(input("override-expires").value);
  if (Number.isFinite(exp) && exp > 0) body.expires_s = exp;
  return body;
}

export function init() {
  button("override-send").onclick = () => {
    const body = overrideBody();
    command("override", body, `override to ${body.gait}`);
  };
  // Resume sits with the halted banner, away from HALT (a slip must not undo a halt).
  button("resume").onclick = () => command("resume", { reason: "" }, "resume");
  button("auto-send").onclick = () => command("auto", { reason: input("override-reason").value.trim() }, "back to auto");
  subscribe("state", (s, meta) => { if (!meta.history) render(s); });
  subscribe("gait", renderWhy);
  subscribe("lease", (/** @type {{mine: boolean}} */ l) => {
    for (const id of ["override-send", "auto-send", "resume"]) button(id).disabled = !l.mine;
  });
}
