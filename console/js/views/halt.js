// @ts-check
/* HALT: the largest control, top right, Space or Escape (not while typing). Needs the token
   only (backend/api/routes/control.py): without it the button is disabled and says so. A HALT
   the server did not get is shown as HALT NOT DELIVERED (red) and sent again every 0.5 s for
   10 s; the red state stays until one is delivered. */

import { ApiError, explain, request, session } from "../api.js";
import { notify } from "../notices.js";
import { subscribe } from "../store.js";
import { $, button, setClass, setText } from "../util.js";

export const RETRY_MS = 500;
export const RETRY_FOR_MS = 10000;

let sending = false;
let retryUntil = 0;
/** @type {number} */
let retryTimer = 0;
let attempts = 0;
/** a HALT was pressed and has not reached the server */
let undelivered = false;

/** @param {string} text @param {string} cls */
function status(text, cls) {
  const el = $("halt-status");
  el.hidden = !text;
  setText(el, text);
  setClass(el, "halt-status " + cls);
}

async function send() {
  if (sending) return;
  sending = true;
  attempts += 1;
  try {
    await request("POST", "halt", { reason: "operator pressed HALT" }, { timeoutMs: 2000 });
    clearTimeout(retryTimer);
    retryUntil = 0;
    undelivered = false;
    status(attempts > 1 ? `HALT delivered (try ${attempts})` : "", "ok");
    notify("halt: accepted");
  } catch (err) {
    if (err instanceof ApiError && err.status !== 0 && err.status < 500) {
      // A refusal (no token, a guard): sending again would not help.
      clearTimeout(retryTimer);
      retryUntil = 0;
      undelivered = false;
      status("HALT NOT DELIVERED: " + explain(err), "bad");
      notify("halt: " + explain(err), "error");
    } else {
      undelivered = true;
      const more = performance.now() < retryUntil;
      status(more ? `HALT NOT DELIVERED — retrying (try ${attempts})`
        : "HALT NOT DELIVERED — server unreachable; press HALT to try again", "bad");
      if (more) retryTimer = window.setTimeout(send, RETRY_MS);
    }
  } finally {
    sending = false;
  }
}

export function halt() {
  if (!session.token) return;
  attempts = 0;
  clearTimeout(retryTimer);
  retryUntil = performance.now() + RETRY_FOR_MS;
  send();
}

/** Space / Escape halt, unless the operator is typing or a dialog is open.
 * @param {KeyboardEvent} ev */
function onKey(ev) {
  if (ev.key !== " " && ev.key !== "Escape") return;
  if (ev.repeat || ev.ctrlKey || ev.metaKey || ev.altKey) return;
  const t = /** @type {HTMLElement | null} */ (ev.target);
  if (t && (t.closest("input, textarea, select, [contenteditable]") || t.closest("dialog"))) return;
  if (document.querySelector("dialog[open]")) return;
  if (!session.token) return;
  ev.preventDefault();  // Space must not also press the focused button
  halt();
}

export function init() {
  const b = button("halt");
  b.onclick = halt;
  b.disabled = !session.token;
  $("halt-note").hidden = !!session.token;
  b.title = session.token ? "Stop the legs now (always accepted) — Space or Esc"
    : "HALT needs the operator token: open the URL printed by `gaitwise serve`";
  document.addEventListener("keydown", onKey);
  // Back from an outage with a HALT still not delivered: send it now.
  subscribe("reconnected", () => { if (undelivered && !sending) { retryUntil = performance.now() + RETRY_FOR_MS; send(); } });
  subscribe("state", (s, meta) => {
    // A halted state is the proof it arrived (e.g. sent by another console meanwhile).
    if (!meta.history && s.control === "halted" && retryUntil === 0) status("", "ok");
  });
}
