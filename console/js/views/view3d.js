// @ts-check
/* The embedded 3D view (viser) and the rerun viewer: links from GET /health, the view
   reloaded when the page reconnects (a restarted server has a new scene), collapsible. */

import { request } from "../api.js";
import { subscribe } from "../store.js";
import { $, button, iframe, legless, setText } from "../util.js";

const COLLAPSED_KEY = "gaitwise.view3d.collapsed";
/** @type {number} */
let retry = 0;
/** when the server started (s since the epoch, from /health uptime_s): a restart changes it */
let serverStart = NaN;

/** Services bind the same host as the console: point links at the host this page came from.
 * @param {string} url */
export function sameHost(url) {
  const u = new URL(url);
  const inner = u.searchParams.get("url");
  u.hostname = location.hostname;
  if (inner) {
    const v = new URL(inner.replace(/^rerun\+/, ""));
    v.hostname = location.hostname;
    u.searchParams.set("url", "rerun+" + v.toString());
  }
  return u.toString();
}

/** Ask /health for the views' addresses. ``reload``: load the 3D view again even when its
 * address is the same (after a reconnect the old page shows a dead scene).
 * @param {boolean} [reload] */
export async function loadHealth(reload = false) {
  clearTimeout(retry);
  /** @type {any} */
  let h;
  try { h = await request("GET", "health", undefined, { timeoutMs: 5000 }); }
  catch (_) { return; /* health is optional for the console */ }
  const start = typeof h.uptime_s === "number" ? Date.now() / 1000 - h.uptime_s : NaN;
  // A reconnect to the same server (a socket that was only quiet) keeps the view it has;
  // a restarted one (or one that does not say) gets the view loaded again.
  if (reload && Number.isFinite(start) && Number.isFinite(serverStart) && Math.abs(start - serverStart) < 3) reload = false;
  if (Number.isFinite(start)) serverStart = start;
  const frame = iframe("viser-frame");
  if (h.viser_url) {
    const url = sameHost(h.viser_url);
    // Setting src (even to the same address) navigates the frame again.
    if (reload || frame.getAttribute("src") !== url) frame.setAttribute("src", url);
    frame.hidden = false;
    $("viser-missing").hidden = true;
    /** @type {HTMLAnchorElement} */ ($("viser-link")).href = url;
    $("viser-link").hidden = false;
  } else {
    $("viser-link").hidden = true;
    // The renderers start alongside the loop; on a reconnect the view may not be up yet.
    if (reload) frame.removeAttribute("src");
  }
  if (h.rerun_url) {
    const url = sameHost(h.rerun_url);
    /** @type {HTMLAnchorElement} */ ($("rerun-link")).href = url;
    $("rerun-link").hidden = false;
    $("rerun-embed").hidden = false;
    $("rerun-embed").dataset.url = url;
    const rf = iframe("rerun-frame");
    if (reload && rf.getAttribute("src")) rf.setAttribute("src", url);
  }
  // viser and rerun start alongside the loop: look again soon while they are coming up.
  if (h.starting && h.starting.length) retry = window.setTimeout(() => loadHealth(reload && !h.viser_url), 1000);
}

function toggleRerun() {
  const box = $("rerun-box"), frame = iframe("rerun-frame");
  if (box.hidden) {
    if (!frame.getAttribute("src")) frame.setAttribute("src", $("rerun-embed").dataset.url || "");
    box.hidden = false;
    setText($("rerun-embed"), "hide rerun");
  } else {
    box.hidden = true;
    setText($("rerun-embed"), "embed rerun");
  }
}

/** @param {boolean} collapsed */
function setCollapsed(collapsed) {
  $("view-card").classList.toggle("collapsed", collapsed);
  document.body.classList.toggle("view-collapsed", collapsed);
  setText($("view-toggle"), collapsed ? "show 3D" : "hide 3D");
  $("view-toggle").setAttribute("aria-expanded", String(!collapsed));
  try { localStorage.setItem(COLLAPSED_KEY, collapsed ? "1" : ""); } catch (_) { /* no storage */ }
}

export function init() {
  button("rerun-embed").onclick = toggleRerun;
  let collapsed = false;
  try { collapsed = localStorage.getItem(COLLAPSED_KEY) === "1"; } catch (_) { /* no storage */ }
  setCollapsed(collapsed);
  button("view-toggle").onclick = () => setCollapsed(!$("view-card").classList.contains("collapsed"));
  subscribe("reconnected", () => loadHealth(true));
  subscribe("state", (/** @type {import("../contracts").State} */ s) => {
    const noLegs = legless(s);
    if ($("view-no-legs").hidden === noLegs) $("view-no-legs").hidden = !noLegs;
  });
  setInterval(() => loadHealth(false), 15000);
}
