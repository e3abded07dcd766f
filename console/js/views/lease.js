// @ts-check
/* The control lease: take / take over / release / heartbeat, and what this console may do.
   Publishes "lease" {mine, known, holder} whenever that changes; every control (the
   recordings' replay buttons too) follows it, without a Refresh. */

import { ApiError, explain, request, session } from "../api.js";
import { confirmDialog } from "../dialog.js";
import { notify } from "../notices.js";
import { publish, store, subscribe } from "../store.js";
import { $, button, input, setClass, setText } from "../util.js";
import { conn } from "../ws.js";

let timeoutS = 10;
/** true from pressing Release until the server answered: the lease vanishing then is ours */
let releasing = false;
let last = "";

/** This console holds the lease (as far as the last state says). */
export function holdsLease() {
  const lease = store.state?.lease;
  return !!(session.leaseId && lease && session.leaseId.startsWith(lease.lease_id_hint));
}

/** The lease shown can be trusted: the socket is up (a state late by a second under load
 * does not take the controls away; a lost connection does). */
export function leaseKnown() {
  return (conn.status === "live" || conn.status === "stale") && !!store.state;
}

function operatorName() { return input("operator").value.trim(); }

/** @param {any} r */
function gotLease(r) {
  session.setLease(r.result.lease_id);
  timeoutS = r.result.timeout_s || timeoutS;
  notify("You hold the control lease");
  render();
}

function dropLease() {
  session.setLease(null);
  render();
}

async function takeLease() {
  const operator = operatorName();
  if (!operator) {
    notify("Enter your name first (it goes into the audit log)", "warning");
    input("operator").focus();
    return;
  }
  try { localStorage.setItem("gaitwise.operator", operator); } catch (_) { /* no storage */ }
  session.operator = operator;
  try {
    gotLease(await request("POST", "lease", { operator }));
  } catch (err) {
    if (err instanceof ApiError && err.code === "lease_held" && err.holder) {
      const reason = await confirmDialog(`Take the lease from ${err.holder}?`,
        `${err.holder} holds the control lease. Taking it over is audited and tells them. Give a reason:`,
        { askReason: true });
      if (!reason) { notify("lease: not taken"); return; }
      try { gotLease(await request("POST", "lease", { operator, force: true, reason })); }
      catch (err2) { notify("lease: " + explain(err2), "error"); }
      return;
    }
    notify("lease: " + explain(err), "error");
  }
}

async function releaseLease() {
  releasing = true;
  try {
    await request("DELETE", "lease");
    notify("lease released");
  } catch (err) {
    // Already gone (expired, taken over): it is not ours either way.
    if (!(err instanceof ApiError) || err.code === "unreachable") notify("release: " + explain(err), "error");
    else notify("lease released (" + explain(err) + ")");
  } finally {
    releasing = false;
    dropLease();
  }
}

// Keep the lease alive while this console holds it (the server expires silent holders).
async function heartbeat() {
  if (!session.leaseId || releasing) return;
  try { await request("POST", "heartbeat"); }
  catch (err) {
    if (err instanceof ApiError && ["no_lease", "lease_held", "unauthenticated"].includes(err.code)) {
      notify("The control lease was lost: " + err.message, "error");
      dropLease();
    }
  }
}

export function render() {
  const lease = store.state?.lease;
  const known = leaseKnown();
  const mine = holdsLease();
  button("lease-release").hidden = !mine;
  setText($("lease-take"), mine ? "Renew" : (lease ? "Take over" : "Take lease"));
  const status = $("lease-status");
  if (!known && session.leaseId) {
    // We cannot know: the server may have expired it meanwhile.
    setText(status, "lease unknown (no connection)");
    setClass(status, "pill pill-warn");
  } else {
    setText(status, lease ? (mine ? "you hold the lease" : `held by ${lease.holder}`) : "no lease");
    setClass(status, mine ? "pill pill-good" : (lease ? "pill pill-warn" : "muted"));
  }
  const key = `${mine && known}|${known}|${lease?.holder ?? ""}`;
  if (key !== last) {
    last = key;
    publish("lease", { mine: mine && known, known, holder: lease?.holder ?? null });
  }
}

export function init() {
  let name = "";
  try { name = localStorage.getItem("gaitwise.operator") || ""; } catch (_) { /* no storage */ }
  input("operator").value = name;
  session.operator = name;
  input("operator").addEventListener("input", () => { session.operator = operatorName(); });
  button("lease-take").onclick = takeLease;
  button("lease-release").onclick = releaseLease;
  subscribe("state", (s, meta) => {
    if (meta.history) return;
    const prev = lastLease;
    lastLease = s.lease || null;
    // Gone while we held it and did not give it back: it expired (or was dropped).
    if (session.leaseId && prev && !s.lease && !releasing
        && session.leaseId.startsWith(prev.lease_id_hint)) {
      notify("The control lease expired", "error");
      dropLease();
    }
    render();
  });
  subscribe("conn", render);
  render();
  const beat = () => {
    heartbeat();
    setTimeout(beat, Math.max(500, Math.min(3000, timeoutS * 1000 / 3)));
  };
  setTimeout(beat, 3000);
}
/** @type {any} */
let lastLease = null;
