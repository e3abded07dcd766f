// @ts-check
/* "Name this ground...": while the terrain is unknown, remember when that stretch began and
   ended; the dialog sends it to POST /training/name-stretch (name, start_s, end_s) and the
   retraining job's progress is polled from GET /training/status every second. A stretch the
   model knows as one cluster (the fields are editable) names that cluster: no job, a notice.

   Time base: the endpoint counts seconds from the recording's first sensor frame, of the
   loaded replay, else of the run being recorded. In a replay that is exactly
   state.replay.position_ns (ReplaySource counts from the first sensor frame). While
   recording live it is state.t_ns minus the t_ns of the first state this page saw with that
   recording (history included, so a page opened within 120 s of the start is exact; later it
   is early by the time missed, and the fields are editable). With neither, the run's first
   state seen: the server then refuses (no recording holds the stretch) and says so. */

import { explain, request, session } from "../api.js";
import { notify } from "../notices.js";
import { store, subscribe } from "../store.js";
import { $, button, dialog, input, setText, UNKNOWN_TERRAIN } from "../util.js";

const POLL_MS = 1000;
/** @type {string | null} what the time base is (replay name, recording path, or run) */
let base = null;
/** @type {number | null} t_ns at the base's 0 s (not used in a replay) */
let baseT0 = null;
/** @type {{start: number, end: number, open: boolean} | null} the last unknown stretch */
let stretch = null;
let mine = false;
let jobRunning = false;
/** @type {ReturnType<typeof setTimeout> | null} */
let pollTimer = null;

/** Seconds in the endpoint's time base, and which base.
 * @param {import("../contracts").State} s @returns {[string, number]} */
function runTime(s) {
  const pos = s.replay?.position_ns;
  if (s.replay && typeof pos === "number") return [`replay:${s.replay.name ?? s.replay.path ?? ""}`, pos / 1e9];
  const rec = s.recorder?.status === "recording" ? s.recorder.path : s.recording;
  const key = rec ? `recording:${rec}` : "run";
  if (key !== base || baseT0 === null) baseT0 = s.t_ns;  // a new run or recording: its 0 s
  return [key, (s.t_ns - baseT0) / 1e9];
}

/** @param {import("../contracts").State} s */
function track(s) {
  const [key, t] = runTime(s);
  if (key !== base) { base = key; stretch = null; }
  if (s.terrain === UNKNOWN_TERRAIN) {
    // A new stretch on entering unknown ground, or when the time went back (a seek).
    if (!stretch || !stretch.open || t < stretch.end) stretch = { start: t, end: t, open: true };
    else stretch.end = t;
  } else if (stretch) {
    stretch.open = false;
  }
}

/** Why the button is disabled ("" when it is not). */
function whyNot() {
  if (!session.token) return "needs the operator token";
  if (!mine) return "take the lease to name ground";
  if (jobRunning) return "retraining: wait for it to finish";
  if (!stretch) return "no unknown ground seen yet";
  return "";
}

function buttons() {
  const why = whyNot();
  button("name-stretch").disabled = !!why;
  setText($("name-stretch-note"), why);
  const open = !!stretch;
  setText($("name-stretch-span"), open && stretch
    ? `unknown ground ${stretch.start.toFixed(1)}–${stretch.end.toFixed(1)} s${stretch.open ? " (still on it)" : ""}`
    : "");
}

function openDialog() {
  if (!stretch) return;
  input("name-name").value = "";
  input("name-start").value = stretch.start.toFixed(2);
  input("name-end").value = stretch.end.toFixed(2);
  input("name-reason").value = "";
  setText($("name-error"), "");
  $("name-error").hidden = true;
  dialog("name-dialog").showModal();
}

/** @param {string} text */
function showError(text) {
  setText($("name-error"), text);
  $("name-error").hidden = false;
}

async function send() {
  const name = input("name-name").value.trim();
  const start = Number(input("name-start").value), end = Number(input("name-end").value);
  if (!name) return showError("give the ground a name, e.g. gravel");
  if (input("name-start").value.trim() === "" || input("name-end").value.trim() === ""
    || !Number.isFinite(start) || !Number.isFinite(end)) return showError("start and end must be numbers of seconds");
  if (!(start >= 0 && end > start)) return showError("the stretch must start at 0 s or later and end after it starts");
  /** @type {Record<string, unknown>} */
  const body = { name, start_s: start, end_s: end };
  const reason = input("name-reason").value.trim();
  if (reason) body.reason = reason;
  const ok = button("name-send");
  ok.disabled = true;
  /** @type {any} */
  let answer = null;
  try {
    answer = await request("POST", "/training/name-stretch", body);
  } catch (err) {
    showError(explain(err));
    return;
  } finally {
    ok.disabled = false;
  }
  dialog("name-dialog").close();
  const result = answer && answer.result;
  if (result && result.retrained === false) {
    // Ground the model knows as one cluster: that cluster was named, nothing to retrain.
    notify(`"${name}": ${result.note || "named its cluster"}`);
    return;
  }
  notify(`naming ${start.toFixed(1)}–${end.toFixed(1)} s "${name}": retraining`);
  showProgress({ state: "running", progress: 0, message: "starting" });
  poll();
}

/** @param {{state?: string, progress?: number, message?: string, error?: string | null, job?: string}} st */
function showProgress(st) {
  const box = $("training-progress");
  box.hidden = false;
  const bar = /** @type {HTMLProgressElement} */ ($("training-bar"));
  const p = Math.min(1, Math.max(0, Number(st.progress) || 0));
  bar.value = p;
  let text = `retraining ${Math.round(100 * p)}%${st.message ? `: ${st.message}` : ""}`;
  if (st.state === "done") text = st.error ? `retrained, with a problem: ${st.error}` : "retrained: the pipeline runs the new model";
  if (st.state === "failed") text = `retraining failed: ${st.error || st.message || "no reason given"}`;
  setText($("training-text"), text);
  box.className = st.state === "failed" || st.error ? "training-progress training-failed" : "training-progress";
}

async function poll() {
  if (pollTimer !== null) clearTimeout(pollTimer);
  pollTimer = null;
  jobRunning = true;
  buttons();
  /** @type {any} */
  let st = null;
  try { st = await request("GET", "/training/status"); } catch (err) {
    setText($("training-text"), `retraining: status unavailable (${explain(err)}); asking again`);
  }
  if (st && st.state !== "running") {
    jobRunning = false;
    showProgress(st);
    if (st.state === "done") notify(st.error ? `retraining: ${st.error}` : "retrained: the pipeline runs the new model",
      st.error ? "warning" : "info");
    else if (st.state === "failed") notify(`retraining failed: ${st.error || st.message}`, "error");
    buttons();
    return;
  }
  if (st) showProgress(st);
  pollTimer = setTimeout(poll, POLL_MS);
}

/** A job already running when the page opens (another console started it) is followed. */
async function followRunning() {
  try {
    const st = await request("GET", "/training/status");
    if (st && st.state === "running") poll();
  } catch (_) { /* an older server, or none yet: nothing to follow */ }
}

export function init() {
  button("name-stretch").onclick = openDialog;
  button("name-send").onclick = () => { send(); };
  // Enter in a field sends (it would otherwise close the dialog unsent).
  $("name-form").addEventListener("submit", (e) => { e.preventDefault(); send(); });
  button("name-cancel").onclick = () => dialog("name-dialog").close();
  subscribe("state", (s) => { track(s); buttons(); });
  subscribe("lease", (/** @type {{mine: boolean}} */ l) => { mine = l.mine; buttons(); });
  if (store.state) track(store.state);
  buttons();
  followRunning();
}
