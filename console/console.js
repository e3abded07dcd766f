/* gaitwise console: watches /ws, sends operator commands over REST. No libraries, no build,
   nothing fetched from outside the backend that served this page. */
"use strict";

const API = "/api/v1";
const PATHS = {
  state: "/state", gaits: "/gaits", health: "/health",
  lease: "/control/lease", heartbeat: "/control/lease/heartbeat",
  override: "/control/override", auto: "/control/auto", mode: "/control/mode",
  arm: "/control/arm-wave-switch", halt: "/control/halt", resume: "/control/resume",
  recordings: "/recordings", recStart: "/recordings/start", recStop: "/recordings/stop",
  replayLoad: "/replay/load", replayPlay: "/replay/play", replayPause: "/replay/pause",
  replaySeek: "/replay/seek", replaySpeed: "/replay/speed",
};
// Same palette as backend/viz/hexapod_geometry.py TERRAIN_COLORS.
const TERRAIN_COLORS = {
  concrete: "rgb(150,150,150)", tile: "rgb(200,196,186)", grass: "rgb(84,150,62)",
  dry_sand: "rgb(226,200,140)", wet_sand: "rgb(166,136,90)", surf: "rgb(120,170,170)",
  water: "rgb(40,90,150)",
};
const UNKNOWN_COLOR = "rgb(110,110,120)";
const TIMELINE_S = 120;   // seconds of terrain history on the timeline
const HEAVE_S = 40;       // seconds of heave on the wave plot
const LOG_MAX = 300;

const $ = (id) => document.getElementById(id);
const TOKEN_KEY = "gaitwise.token";

/* The operator token arrives once, in the URL `gaitwise serve` prints. Keep it in this tab's
   session storage (a reload keeps working) and take it out of the address bar at once, so it
   does not stay in the history, a screenshot or a shared link; other parameters stay. */
function takeTokenFromUrl() {
  const url = new URL(location.href);
  const fromUrl = url.searchParams.get("token");
  let stored = null;
  try {
    if (fromUrl) sessionStorage.setItem(TOKEN_KEY, fromUrl);
    stored = sessionStorage.getItem(TOKEN_KEY);
  } catch (_) { /* storage disabled: the token lasts as long as this page */ }
  if (fromUrl !== null) {
    url.searchParams.delete("token");
    history.replaceState(history.state, "", url.pathname + url.search + url.hash);
  }
  return fromUrl || stored || "";
}

const ui = {
  token: takeTokenFromUrl(),
  leaseId: sessionStorage.getItem("gaitwise.lease") || null,
  leaseTimeoutS: 10,
  state: null,
  gaits: [],
  terrainHist: [],  // [t_s, estimate, confidence, truth]
  heaveHist: [],    // [t_s, heave_m]
  ws: null,
  wsRetry: 0,
  lastMsgMono: 0,
};

/* ---------- REST ---------- */

class ApiError extends Error {
  constructor(status, body) {
    super(typeof body.detail === "string" ? body.detail : JSON.stringify(body.detail));
    this.status = status;
    this.body = body;
  }
}

async function api(method, key, body) {
  const headers = { "Content-Type": "application/json" };
  if (ui.token) headers["Authorization"] = "Bearer " + ui.token;
  if (ui.leaseId) headers["X-Lease-Id"] = ui.leaseId;
  const name = operatorName();
  if (name) headers["X-Operator"] = name;
  const path = PATHS[key] || key;
  const res = await fetch(API + path, {
    method, headers, body: body === undefined ? undefined : JSON.stringify(body),
  });
  let data = {};
  try { data = await res.json(); } catch (_) { data = { detail: res.statusText }; }
  if (!res.ok) throw new ApiError(res.status, data);
  return data;
}

function toast(text, bad) {
  const el = $("toast");
  el.textContent = text;
  el.className = "toast" + (bad ? " bad" : "");
  el.hidden = false;
  clearTimeout(toast.timer);
  toast.timer = setTimeout(() => { el.hidden = true; }, bad ? 6000 : 2500);
}

function explain(err) {
  if (err instanceof ApiError) {
    if (err.status === 401) return "Not authorised: open the console with the URL (and ?token=) printed by `gaitwise serve`.";
    return `${err.status}: ${err.message}`;
  }
  return String(err);
}

/* A command; on 409 "needs confirmation" asks the operator and resends with confirm. */
async function command(key, body, label) {
  try {
    const r = await api("POST", key, body);
    toast(`${label}: accepted`);
    return r;
  } catch (err) {
    if (err instanceof ApiError && err.status === 409 && err.body.needs_confirmation) {
      // The server's wording ends with API advice ("send confirm=true"): say it for people.
      let why = err.message.replace(/^needs confirmation:\s*/i, "").replace(/[;,.]?\s*send confirm=true\.?\s*$/i, "");
      why = why.charAt(0).toUpperCase() + why.slice(1) + ". Do it anyway?";
      const ok = await confirmDialog("Confirm " + label, why);
      if (!ok) { toast(`${label}: cancelled`); return null; }
      try {
        const r = await api("POST", key, Object.assign({}, body, { confirm: true }));
        toast(`${label}: accepted (confirmed)`);
        return r;
      } catch (err2) { toast(explain(err2), true); return null; }
    }
    if (err instanceof ApiError && err.status === 409 && /lease/i.test(err.message)) {
      toast(err.message, true);
      return null;
    }
    toast(explain(err), true);
    return null;
  }
}

/* ---------- dialog ---------- */

function confirmDialog(title, text, { askReason = false } = {}) {
  const dlg = $("confirm");
  $("confirm-title").textContent = title;
  $("confirm-text").textContent = text;
  $("confirm-reason-row").hidden = !askReason;
  $("confirm-reason").value = "";
  return new Promise((resolve) => {
    const done = () => {
      dlg.removeEventListener("close", done);
      const ok = dlg.returnValue === "ok";
      resolve(askReason ? (ok ? $("confirm-reason").value.trim() || null : null) : ok);
    };
    dlg.addEventListener("close", done);
    dlg.returnValue = "";
    dlg.showModal();
  });
}

/* ---------- lease ---------- */

function operatorName() { return $("operator").value.trim(); }

async function takeLease() {
  const operator = operatorName();
  if (!operator) { toast("Enter your name first (it goes into the audit log)", true); $("operator").focus(); return; }
  localStorage.setItem("gaitwise.operator", operator);
  try {
    const r = await api("POST", "lease", { operator });
    gotLease(r);
  } catch (err) {
    if (err instanceof ApiError && err.status === 409 && err.body.holder) {
      const reason = await confirmDialog("Take the lease from " + err.body.holder + "?",
        `${err.body.holder} holds the control lease. Taking it over is audited and tells them. Give a reason:`,
        { askReason: true });
      if (!reason) { toast("lease: not taken"); return; }
      try { gotLease(await api("POST", "lease", { operator, force: true, reason })); }
      catch (err2) { toast(explain(err2), true); }
      return;
    }
    toast(explain(err), true);
  }
}

function gotLease(r) {
  ui.leaseId = r.result.lease_id;
  ui.leaseTimeoutS = r.result.timeout_s || ui.leaseTimeoutS;
  sessionStorage.setItem("gaitwise.lease", ui.leaseId);
  toast("You hold the control lease");
  renderLease();
}

async function releaseLease() {
  try { await api("DELETE", "lease"); } catch (err) { toast(explain(err), true); }
  dropLease();
}

function dropLease() {
  ui.leaseId = null;
  sessionStorage.removeItem("gaitwise.lease");
  renderLease();
}

function holdsLease() {
  const lease = ui.state && ui.state.lease;
  return !!(ui.leaseId && lease && ui.leaseId.startsWith(lease.lease_id_hint));
}

// Keep the lease alive while this console holds it (the server expires silent holders).
async function heartbeat() {
  if (!ui.leaseId) return;
  try { await api("POST", "heartbeat"); }
  catch (err) {
    if (err instanceof ApiError && (err.status === 409 || err.status === 401)) {
      toast("The control lease was lost: " + err.message, true);
      dropLease();
    }
  }
}

function renderLease() {
  const lease = ui.state && ui.state.lease;
  const mine = holdsLease();
  $("lease-release").hidden = !mine;
  $("lease-take").textContent = mine ? "Renew" : (lease ? "Take over" : "Take lease");
  $("lease-status").textContent = lease ? (mine ? "you hold the lease" : `held by ${lease.holder}`) : "no lease";
  $("lease-status").className = mine ? "pill pill-good" : (lease ? "pill pill-warn" : "muted");
  for (const id of ["override-send", "auto-send", "surf-enter", "surf-exit", "arm-switch",
                    "disarm-switch", "resume", "rec-start", "rec-stop", "replay-play",
                    "replay-pause", "replay-speed", "replay-seek"]) {
    $(id).disabled = !mine;
  }
  renderModeButtons();
}

/* ---------- state rendering ---------- */

const fmt = (v, d = 2) => (v === null || v === undefined || Number.isNaN(v)) ? "–" : Number(v).toFixed(d);
const terrainColor = (t) => TERRAIN_COLORS[t] || UNKNOWN_COLOR;
const pretty = (t) => t ? String(t).replace(/_/g, " ") : "?";

function onState(s) {
  const prev = ui.state;
  ui.state = s;
  const ts = s.t_ns / 1e9;
  ui.terrainHist.push([ts, s.terrain, s.terrain_confidence, s.truth_terrain]);
  while (ui.terrainHist.length && ui.terrainHist[0][0] < ts - TIMELINE_S) ui.terrainHist.shift();
  if (ui.terrainHist.length > 1 && ui.terrainHist[ui.terrainHist.length - 2][0] > ts) ui.terrainHist = [ui.terrainHist.at(-1)];
  if (s.heave_m !== null && s.heave_m !== undefined) {
    ui.heaveHist.push([ts, s.heave_m]);
    while (ui.heaveHist.length && ui.heaveHist[0][0] < ts - HEAVE_S) ui.heaveHist.shift();
    if (ui.heaveHist.length > 1 && ui.heaveHist[ui.heaveHist.length - 2][0] > ts) ui.heaveHist = [ui.heaveHist.at(-1)];
  }
  const badSensors = (s.failed_sensors || []).length ? ` — FAILED SENSORS: ${s.failed_sensors.join(", ")}` : "";
  $("source").textContent = `source: ${s.source}${s.running ? "" : " (stopped)"}${badSensors}`;
  $("stall-banner").hidden = !s.stalled;
  $("stall-banner").textContent = `SENSOR STALL: ${s.stall_message || "no frames"}`;
  $("terrain-now").textContent = pretty(s.terrain);
  $("terrain-now").style.color = s.terrain ? terrainColor(s.terrain) : "";
  $("terrain-conf").textContent = s.terrain_confidence == null ? "–" : `${Math.round(100 * s.terrain_confidence)}%`;
  $("terrain-conf-bar").style.width = `${100 * (s.terrain_confidence || 0)}%`;
  $("terrain-truth").textContent = s.truth_terrain ? pretty(s.truth_terrain) : "unknown (no ground truth)";
  $("gait-now").textContent = s.gait;
  $("strip-terrain").textContent = `${pretty(s.terrain)} ${s.terrain_confidence == null ? "" : Math.round(100 * s.terrain_confidence) + "%"}`;
  $("strip-gait").textContent = s.gait;
  $("strip-mode").textContent = s.mode;
  $("strip-control").textContent = s.control + (s.control === "override" && s.override_remaining_s != null ? ` ${fmt(s.override_remaining_s, 0)} s` : "");
  if (!prev && ui.gaits.some((g) => g.name === s.gait)) $("override-gait").value = s.gait;
  $("mode-now").textContent = s.mode;
  $("mode-now").className = "tag" + (s.mode === "swim" ? " tag-swim" : "");
  $("control-now").textContent = s.control;
  $("control-now").className = "tag" + (s.control === "override" ? " tag-override" : s.control === "halted" ? " tag-halted" : "");
  $("fc-now").textContent = fmt(s.fc_hz, 3);
  $("auto-gait").textContent = s.auto_gait || "–";
  const remaining = s.override_remaining_s;
  $("countdown").hidden = !(s.control === "override" && remaining !== null && remaining !== undefined);
  $("countdown-s").textContent = fmt(remaining, 1);
  $("speed").textContent = fmt(s.speed_mps);
  $("distance").textContent = fmt(s.distance_m, 1);
  $("power").textContent = fmt(s.power_w, 1);
  $("epm").textContent = fmt(s.energy_per_metre_j, 1);
  $("battery-v").textContent = fmt(s.battery_v, 1);
  $("battery-a").textContent = fmt(s.battery_a, 2);
  $("energy").textContent = fmt(s.energy_j, 0);
  $("heave-now").textContent = fmt(s.heave_m, 2);
  $("armed").textContent = s.wave_switch_armed ? `armed: ${s.wave_switch_armed} at the next trough` : "not armed";
  $("disarm-switch").hidden = !s.wave_switch_armed;
  $("halt").disabled = false;
  $("resume").hidden = s.control !== "halted";
  const failed = s.recorder && s.recorder.status === "failed" ? s.recorder : null;
  $("rec-now").textContent = s.recording || (failed ? `FAILED: ${failed.path}: ${failed.reason}; ${failed.messages_kept} messages kept (Start records to a new file)` : "not recording");
  $("rec-now").classList.toggle("rec-failed", !!failed);
  renderReplay(s.replay);
  renderLink(s.link, s.control);
  if (!prev || JSON.stringify(prev.lease) !== JSON.stringify(s.lease)) renderLease();
  else renderModeButtons();
  if (ui.leaseId && prev && prev.lease && !s.lease) { toast("The control lease expired", true); dropLease(); }
}

/* The live robot link: "commanded B (seq 41) · robot walks B, ack 23 ms", or NOT
   ACKNOWLEDGED in red after the ack timeout; an override or surf entry/exit is shown as done
   only once the robot acked it (the state says pending ack until then). */
function renderLink(link, control) {
  $("link-card").hidden = !link;
  const pendingTag = $("control-now");
  if (!link) return;
  const up = $("link-up");
  up.textContent = link.up ? "link up" : "LINK LOST";
  up.className = "pill " + (link.up ? "pill-good" : "pill-bad");
  const c = link.command;
  const r = link.robot;
  const box = $("link-command");
  // Rebuilt only when it changes (states come at 20 Hz): the text stays selectable.
  const key = JSON.stringify([c.seq, c.kind, c.gait, c.status, c.ack_latency_ms, r && r.gait]);
  if (box.dataset.key !== key) {
    box.dataset.key = key;
    renderLinkCommand(box, c, r);
  }
  $("link-offset").textContent = fmt(link.clock_offset_ms, 1);
  $("link-jitter").textContent = fmt(link.jitter_ms, 1);
  const sum = (o) => Object.values(o || {}).reduce((a, b) => a + b, 0);
  $("link-received").textContent = `${sum(link.received)} messages` + (sum(link.malformed) ? ` · ${sum(link.malformed)} malformed` : "");
  const d = link.dropped || {};
  $("link-dropped").textContent = `${d.late || 0} late · ${d.duplicate || 0} duplicate · ${d.out_of_order || 0} out of order`;
  $("link-robot").textContent = r
    ? `walks ${r.gait} (${r.mode})${r.deadman ? " · DEAD-MAN: holding its safe gait" : ""} · heard the console ${r.heard_age_s < 0 ? "never" : fmt(r.heard_age_s, 2) + " s ago"}`
    : "no status from the robot yet";
  // An operator command on its way to the robot is not done until the robot acks it.
  if (c.command && c.command !== "halt" && c.status !== "acknowledged" && control !== "auto") {
    pendingTag.textContent = `${control} (pending ack)`;
    pendingTag.className = "tag tag-pending";
  }
}

function renderLinkCommand(box, c, r) {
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

function renderModeButtons() {
  const s = ui.state;
  const mine = holdsLease();
  const swim = s && s.mode === "swim";
  $("surf-enter").disabled = !mine || swim;
  $("surf-exit").disabled = !mine || !swim;
  $("arm-switch").textContent = swim ? "Arm walk (exit) for next trough" : "Arm swim (entry) for next trough";
}

function renderReplay(r) {
  if (!r) { $("replay-info").textContent = "live source (load a recording to replay it)"; return; }
  const pos = (r.position_ns ?? 0) / 1e9, dur = (r.duration_ns ?? 0) / 1e9;
  const status = r.finished ? "finished" : (r.paused ? "paused" : "playing");
  $("replay-info").textContent = `${r.name || r.path || "replay"} · ${status} · ${fmt(pos, 1)} / ${fmt(dur, 1)} s · ${r.speed ?? 1}×`;
  if (dur > 0 && !ui.seeking) $("replay-seek").value = String(Math.round(1000 * pos / dur));
}

function drawTimeline() {
  const cv = $("timeline"), ctx = cv.getContext("2d");
  const w = cv.width = cv.clientWidth * devicePixelRatio, h = cv.height = 70 * devicePixelRatio;
  ctx.clearRect(0, 0, w, h);
  const hist = ui.terrainHist;
  if (hist.length < 2) return;
  const t1 = hist.at(-1)[0], t0 = t1 - TIMELINE_S;
  const x = (t) => (t - t0) / TIMELINE_S * w;
  const mid = h * 0.4;
  for (let i = 0; i < hist.length - 1; i++) {
    const [ta, est, conf, truth] = hist[i];
    const xa = x(ta), xb = x(hist[i + 1][0]) + 1;
    ctx.fillStyle = truth ? terrainColor(truth) : "#222";
    ctx.fillRect(xa, 0, xb - xa, mid - 3 * devicePixelRatio);
    if (est) {
      const bh = (h - mid) * Math.max(0.1, conf || 0);
      ctx.fillStyle = terrainColor(est);
      ctx.fillRect(xa, h - bh, xb - xa, bh);
      if (truth && est !== truth) { ctx.fillStyle = "rgba(229,72,77,.9)"; ctx.fillRect(xa, mid - 3 * devicePixelRatio, xb - xa, 3 * devicePixelRatio); }
    }
  }
  ctx.fillStyle = "#9aa0aa";
  ctx.font = `${10 * devicePixelRatio}px sans-serif`;
  ctx.fillText(`-${TIMELINE_S} s`, 2, h - 2);
}

function drawHeave() {
  const cv = $("heave"), ctx = cv.getContext("2d");
  const w = cv.width = cv.clientWidth * devicePixelRatio, h = cv.height = 80 * devicePixelRatio;
  ctx.clearRect(0, 0, w, h);
  const hist = ui.heaveHist;
  ctx.strokeStyle = "#333"; ctx.beginPath(); ctx.moveTo(0, h / 2); ctx.lineTo(w, h / 2); ctx.stroke();
  if (hist.length < 2) {
    ctx.fillStyle = "#9aa0aa"; ctx.font = `${11 * devicePixelRatio}px sans-serif`;
    ctx.fillText("no heave yet (waves show in the surf)", 6, h / 2 - 6);
    return;
  }
  const t1 = hist.at(-1)[0], t0 = t1 - HEAVE_S;
  const amp = Math.max(0.1, ...hist.map((p) => Math.abs(p[1])));
  ctx.strokeStyle = "#4aa3ff"; ctx.lineWidth = 2 * devicePixelRatio; ctx.beginPath();
  hist.forEach(([t, v], i) => {
    const px = (t - t0) / HEAVE_S * w, py = h / 2 - v / amp * (h / 2 - 4);
    if (i) ctx.lineTo(px, py); else ctx.moveTo(px, py);
  });
  ctx.stroke();
  ctx.fillStyle = "#9aa0aa"; ctx.font = `${10 * devicePixelRatio}px sans-serif`;
  ctx.fillText(`±${amp.toFixed(2)} m, last ${HEAVE_S} s`, 4, 12 * devicePixelRatio);
}

/* ---------- events ---------- */

function clock(t_ns) {
  const s = t_ns / 1e9;
  if (s > 1e8) return new Date(t_ns / 1e6).toLocaleTimeString();
  const m = Math.floor(s / 60);
  return `${m}:${(s - 60 * m).toFixed(1).padStart(4, "0")}`;
}

function logLine(cls, t_ns, text) {
  const li = document.createElement("li");
  li.className = cls;
  const t = document.createElement("span");
  t.className = "t";
  t.textContent = clock(t_ns);
  li.append(t, document.createTextNode(text));
  const log = $("log");
  log.prepend(li);
  while (log.children.length > LOG_MAX) log.lastChild.remove();
}

function onCommand(c) {
  // Lease heartbeats are audited server-side; listing every one would drown the log.
  if (c.accepted && c.command === "lease" && c.args && c.args.heartbeat) return;
  if (c.command === "ack") {  // the robot's answer to an operator command on the link
    const nack = c.ack === "not_acknowledged";
    logLine(nack ? "cmd nack" : "cmd ok", c.t_ns, `[robot] ${c.reason}`);
    if (nack) toast(c.reason, true);
    return;
  }
  const change = c.from_state !== c.to_state ? ` ${c.from_state} → ${c.to_state}` : ` (${c.from_state})`;
  const args = Object.keys(c.args || {}).length ? " " + JSON.stringify(c.args) : "";
  const reason = c.reason ? ` — “${c.reason}”` : "";
  const sent = c.link_seq != null ? ` · sent as seq ${c.link_seq}, waiting for the robot's ack` : "";
  const result = c.accepted ? "accepted" + sent : `REFUSED ${c.http_status}: ${c.refusal}`;
  logLine(c.accepted ? "cmd ok" : "cmd refused", c.t_ns, `[audit] ${c.operator}: ${c.command}${args}${change}${reason} · ${result}`);
}

function onEvent(e) {
  logLine("event " + e.severity, e.t_ns, `[${e.kind}] ${e.message}`);
  if (e.severity !== "info") toast(e.message, e.severity === "error");
}

function onGait(g) {
  const e = g.explanation;
  $("why-empty").hidden = true;
  $("why").hidden = false;
  $("why-from").textContent = g.current_gait;
  $("why-to").textContent = g.chosen_gait;
  $("why-switched").textContent = g.switched ? "switch" : "stay";
  $("why-reason").textContent = e.reason;
  $("why-terrain").textContent = `${pretty(e.terrain)} (${Math.round(100 * e.confidence)}%)`;
  $("why-strategy").textContent = `${e.strategy}, ${e.packets_used} packets`;
  $("why-rule").textContent = e.rule;
  $("why-value").textContent = `${e.utility}: ${fmt(e.value, 3)} vs threshold ${fmt(e.threshold, 3)}`;
  const body = $("why-alts");
  body.replaceChildren(...e.alternatives.map((a) => {
    const tr = document.createElement("tr");
    for (const v of [a.gait, fmt(a.utility, 3), fmt(a.value, 3)]) {
      const td = document.createElement("td"); td.textContent = v; tr.append(td);
    }
    return tr;
  }));
}

/* ---------- WebSocket ---------- */

function setConn(text, cls) { const el = $("conn"); el.textContent = text; el.className = "pill " + cls; }

function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const ws = new WebSocket(`${proto}//${location.host}/ws?types=state,command,event,gait`);
  ui.ws = ws;
  setConn("connecting", "pill-warn");
  ws.onopen = () => { ui.wsRetry = 0; setConn("live", "pill-good"); };
  ws.onmessage = (ev) => {
    ui.lastMsgMono = performance.now();
    let m;
    try { m = JSON.parse(ev.data); } catch (_) { return; }
    if (m.type === "state") onState(m.data);
    else if (m.type === "command") onCommand(m.data);
    else if (m.type === "event") onEvent(m.data);
    else if (m.type === "gait") onGait(m.data);
  };
  ws.onclose = () => {
    setConn("offline: reconnecting", "pill-bad");
    ui.ws = null;
    const delay = Math.min(5000, 300 * 2 ** ui.wsRetry++);
    setTimeout(connect, delay);
  };
  ws.onerror = () => ws.close();
}

// A socket that is open but silent (backend loop stuck) is shown as such.
function watchdog() {
  if (ui.ws && ui.ws.readyState === WebSocket.OPEN) {
    const silent = performance.now() - ui.lastMsgMono;
    if (silent > 2000) setConn(`no data for ${(silent / 1000).toFixed(0)} s`, "pill-warn");
    else if (ui.state && ui.state.stalled) setConn("live: sensor stall", "pill-bad");
    else setConn("live", "pill-good");
  }
}

/* ---------- views ---------- */

// Services bind the same host as the console: point links at the host this page came from.
function sameHost(url) {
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

async function loadHealth() {
  try {
    const h = await api("GET", "health");
    if (h.viser_url) {
      const url = sameHost(h.viser_url);
      const frame = $("viser-frame");
      if (frame.getAttribute("src") !== url) frame.src = url;
      frame.hidden = false;
      $("viser-missing").hidden = true;
      $("viser-link").href = url;
      $("viser-link").hidden = false;
    } else {
      $("viser-link").hidden = true;
    }
    if (h.rerun_url) {
      const url = sameHost(h.rerun_url);
      $("rerun-link").href = url;
      $("rerun-link").hidden = false;
      $("rerun-embed").hidden = false;
      $("rerun-embed").dataset.url = url;
    }
  } catch (err) { /* health is optional for the console */ }
}

function toggleRerun() {
  const box = $("rerun-box"), frame = $("rerun-frame");
  if (box.hidden) {
    if (!frame.src) frame.src = $("rerun-embed").dataset.url;
    box.hidden = false;
    $("rerun-embed").textContent = "hide rerun";
  } else {
    box.hidden = true;
    $("rerun-embed").textContent = "embed rerun";
  }
}

/* ---------- recordings and replay ---------- */

async function loadRecordings() {
  let list;
  try { list = await api("GET", "recordings"); } catch (err) { $("rec-list").replaceChildren(); return; }
  const items = Array.isArray(list) ? list : (list.recordings || []);
  $("rec-list").replaceChildren(...items.slice(0, 50).map((r) => {
    const li = document.createElement("li");
    const name = r.name || r.path || String(r);
    const span = document.createElement("span");
    span.textContent = name + (r.recording_now ? " (recording)" : "");
    span.title = [name, r.course && `course ${r.course}`, r.duration_s && `${Number(r.duration_s).toFixed(0)} s`, r.status].filter(Boolean).join(" · ");
    const dl = document.createElement("a"); dl.textContent = "mcap";
    dl.href = `${API}/recordings/download/${encodeURIComponent(name)}`;
    li.append(span, dl);
    if (r.rrd) {
      const rrd = document.createElement("a"); rrd.textContent = "rrd";
      rrd.href = `${API}/recordings/download/${encodeURIComponent(r.rrd)}`;
      li.append(rrd);
    }
    const load = document.createElement("button"); load.className = "btn btn-small replay-load"; load.textContent = "replay";
    load.disabled = !holdsLease() || !!r.recording_now;
    load.onclick = () => command("replayLoad", { name }, "load replay").then(loadRecordings);
    li.append(load);
    return li;
  }));
}

/* ---------- wiring ---------- */

async function loadGaits() {
  try { ui.gaits = await api("GET", "gaits"); } catch (err) { return; }
  const sel = $("override-gait");
  sel.replaceChildren(...ui.gaits.map((g) => {
    const o = document.createElement("option");
    o.value = g.name;
    o.textContent = `${g.name} · ${g.mode} · ${Number(g.fc_hz).toFixed(2)} Hz`;
    o.title = g.description || "";
    return o;
  }));
}

function overrideBody() {
  const body = { gait: $("override-gait").value, reason: $("override-reason").value.trim() };
  const exp = parseFloat($("override-expires").value);
  if (Number.isFinite(exp) && exp > 0) body.expires_s = exp;
  return body;
}

function wire() {
  $("operator").value = localStorage.getItem("gaitwise.operator") || "";
  $("lease-take").onclick = takeLease;
  $("lease-release").onclick = releaseLease;
  $("halt").onclick = () => command("halt", { reason: "operator pressed HALT" }, "halt");
  $("resume").onclick = () => command("resume", { reason: "" }, "resume");
  $("override-send").onclick = () => {
    const body = overrideBody();
    command("override", body, `override to ${body.gait}`);
  };
  $("auto-send").onclick = () => command("auto", { reason: $("override-reason").value.trim() }, "back to auto");
  $("surf-enter").onclick = () => command("mode", { mode: "swim", reason: "surf entry" }, "surf entry (walk → swim)");
  $("surf-exit").onclick = () => command("mode", { mode: "walk", reason: "surf exit" }, "surf exit (swim → walk)");
  $("arm-switch").onclick = () => {
    const mode = ui.state && ui.state.mode === "swim" ? "walk" : "swim";
    command("arm", { mode, reason: `timed ${mode === "swim" ? "surf entry" : "surf exit"} at the wave trough` }, `arm ${mode} for next trough`);
  };
  $("disarm-switch").onclick = async () => {
    try { await api("DELETE", "arm"); toast("wave switch disarmed"); } catch (err) { toast(explain(err), true); }
  };
  $("rec-start").onclick = () => command("recStart", {}, "start recording").then(loadRecordings);
  $("rec-stop").onclick = () => command("recStop", {}, "stop recording").then(loadRecordings);
  $("rec-refresh").onclick = loadRecordings;
  $("replay-play").onclick = () => command("replayPlay", {}, "play");
  $("replay-pause").onclick = () => command("replayPause", {}, "pause");
  $("replay-speed").onchange = (e) => command("replaySpeed", { x: parseFloat(e.target.value) }, "replay speed");
  const seek = $("replay-seek");
  seek.oninput = () => { ui.seeking = true; };
  seek.onchange = () => {
    ui.seeking = false;
    const r = ui.state && ui.state.replay;
    const dur = r ? (r.duration_ns ?? 0) / 1e9 : 0;
    command("replaySeek", { t_s: dur * Number(seek.value) / 1000 }, "seek");
  };
  $("rerun-embed").onclick = toggleRerun;
  // Space is never bound: halting must be a deliberate click/tap on the big button.
}

async function init() {
  wire();
  renderLease();
  if (!ui.token) toast("No operator token: watching only. Open the URL printed by `gaitwise serve` to control.", true);
  await Promise.all([loadGaits(), loadHealth(), loadRecordings()]);
  try { onState(await api("GET", "state")); } catch (_) { /* the socket will bring it */ }
  connect();
  setInterval(() => { drawTimeline(); drawHeave(); }, 250);
  setInterval(watchdog, 1000);
  // Renew the lease well inside its timeout (a third of it, at most every 3 s).
  const beat = () => { heartbeat(); setTimeout(beat, Math.max(500, Math.min(3000, ui.leaseTimeoutS * 1000 / 3))); };
  setTimeout(beat, 3000);
  setInterval(loadHealth, 15000);
}

document.addEventListener("DOMContentLoaded", init);
