// @ts-check
/* Plots (issue 12): uPlot (vendored, console/vendor/uplot) fed by the store's bounded rings.

   - PCA: the last PCA_PACKETS packets' features[0..1] as they come. They ARE the PCA
     projection: pipeline/bank.py classify() returns ``x @ matrix - offset``, the per-gait
     standardise + PCA of pipeline/features.py folded into one matrix; the first two numbers
     are the first two components. Each gait has its own components, so only the packets of
     the newest packet's gait are drawn (a mix of gaits' axes would mean nothing). Coloured by
     the packet's label (terrains.js, the console's one palette).
   - posteriors per terrain and the confidence over time (TerrainMsg);
   - speed, power and energy per metre over time (StateMsg), one scale each;
   - battery voltage with a low threshold (an input, kept in localStorage, drawn as a line).

   The message handlers only mark a plot dirty (state handling stays cheap); the plots redraw
   on requestAnimationFrame at most REDRAW_HZ, from the rings (bounded: store.RING_SIZE), so
   live and GET /history messages are drawn alike.

   Battery low goes to the store as the local event "battery" (not buffered):
     {low: boolean, voltage_v: number, threshold_v: number}
   published when ``low`` changes or the threshold changes, from live states only. Low when
   the voltage is below the threshold; clear again at threshold + BATTERY_HYSTERESIS_V.
   ``batteryLow()`` returns the last value for a view that starts later.

   ?plots=0 leaves the region empty (the bench's baseline); ?bench=1 keeps each redraw's
   duration in ``window.__plotsBench`` (bounded). */

import uPlot from "../../vendor/uplot/uPlot.esm.js";
import { publish, ring, subscribe } from "../store.js";
import { NEW_RUN_S, PlotBuffer } from "./plotbuf.js";
import { terrainColor } from "../terrains.js";
import { cssVar, pretty } from "../util.js";

export const PCA_PACKETS = 200;
export const REDRAW_HZ = 10;
export const WINDOW_S = 120;
export const BATTERY_KEY = "gaitwise.batteryLowV";
export const BATTERY_DEFAULT_V = 21.0;
export const BATTERY_HYSTERESIS_V = 0.1;
const BENCH_KEEP = 2000;
/** States kept for the plots: 120 s at 50 Hz. Own buffer, not ring("state"): the store
 * clears its state ring at any step back of t_ns, and the state time jitters back by tens
 * of ms (see plotbuf.js). */
export const STATE_ROWS = 6000;

/** @typedef {{opts: uPlot.Options, data: uPlot.AlignedData, key: string}} Built  key: the series set */
/** @typedef {{name: string, chart: uPlot | null, box: HTMLElement, key: string,
 *   build: (box: HTMLElement) => Built, dirty: boolean}} Plot */

/** @type {Plot[]} */
const plots = [];
/** Box widths from the ResizeObserver (reading clientWidth at redraw would force a layout).
 * @type {Map<HTMLElement, number>} */
const widths = new Map();
let scheduled = false;
let lastDraw = -Infinity;
let threshold = BATTERY_DEFAULT_V;
/** @type {{low: boolean, voltage_v: number, threshold_v: number} | null} */
let battery = null;
/** @type {number[] | null} */
let benchTimes = null;
// speed_mps, power_w, energy_per_metre_j, battery_v (0: no reading -> gap)
const states = new PlotBuffer(STATE_ROWS, 4);

/** The last "battery" event's data (null before the first live state with a voltage). */
export const batteryLow = () => battery;

/** The newest run of a ring: items after the last step back of t_ns by more than
 * NEW_RUN_S (a new run or a replay seek back restarts the clock), within WINDOW_S of the
 * newest; x ascending (a smaller step back is held at the last time, as in plotbuf.js).
 * @param {readonly any[]} items @returns {{items: any[], xs: number[]}} */
function currentRun(items) {
  let start = 0;
  for (let i = items.length - 1; i > 0; i--) {
    if (!(items[i].t_ns >= items[i - 1].t_ns - NEW_RUN_S * 1e9)) { start = i; break; }
  }
  const last = items[items.length - 1];
  if (!last) return { items: [], xs: [] };
  const from = last.t_ns - WINDOW_S * 1e9;
  while (start < items.length && items[start].t_ns < from) start++;
  const run = items.slice(start);
  /** @type {number[]} */
  const xs = [];
  for (const m of run) xs.push(Math.max(m.t_ns / 1e9, xs.length ? xs[xs.length - 1] : -Infinity));
  return { items: run, xs };
}

function axisColors() {
  const text = cssVar("--muted", "#a8aeb8"), grid = cssVar("--line", "#2e323b");
  return { stroke: text, grid: { stroke: grid, width: 1 }, ticks: { stroke: grid, width: 1 } };
}

/** @param {HTMLElement} box */
function size(box) {
  return { width: Math.max(160, Math.floor(widths.get(box) ?? box.clientWidth)), height: 120 };
}

/** @param {number} v */
const num = (v) => (typeof v === "number" && Number.isFinite(v) ? v : null);

// -- the four plots ---------------------------------------------------------------------------

/** @param {HTMLElement} box @returns {Built} */
function buildPca(box) {
  const packets = ring("packet");
  const newest = packets[packets.length - 1];
  const gait = newest?.gait ?? null;
  /** @type {{x: number, y: number, label: string}[]} */
  const pts = [];
  let later = Infinity;
  for (let i = packets.length - 1; i >= 0 && pts.length < PCA_PACKETS; i--) {
    const p = packets[i];
    if (p.t_ns > later + NEW_RUN_S * 1e9) break;  // an earlier run's packets
    later = p.t_ns;
    if (p.gait !== gait || !p.usable || !Array.isArray(p.features) || p.features.length < 2) continue;
    const x = num(p.features[0]), y = num(p.features[1]);
    if (x === null || y === null) continue;
    pts.push({ x, y, label: p.novel ? "unknown" : (p.label || "unknown") });
  }
  pts.sort((a, b) => a.x - b.x);  // uPlot wants x ascending
  const labels = [...new Set(pts.map((p) => p.label))].sort();
  const xs = pts.map((p) => p.x);
  const ys = labels.map((l) => pts.map((p) => (p.label === l ? p.y : null)));
  const ax = axisColors();
  box.dataset.points = String(pts.length);
  box.dataset.terrains = labels.join(",");
  setTitle(box, gait ? `PCA of gait ${gait}'s packets` : "PCA of the packets");
  return {
    key: labels.join(","),
    data: /** @type {uPlot.AlignedData} */ ([xs, ...ys]),
    opts: {
      ...size(box), cursor: { show: false }, legend: { show: true, live: false },
      scales: { x: { time: false } },
      axes: [{ ...ax, label: "PC1", labelSize: 14, size: 30 }, { ...ax, label: "PC2", labelSize: 14, size: 44 }],
      series: [{}, ...labels.map((l) => ({
        label: pretty(l), stroke: terrainColor(l), paths: () => null,
        points: { show: true, size: 5, width: 1, stroke: terrainColor(l), fill: terrainColor(l) },
      }))],
    },
  };
}

/** @param {HTMLElement} box @returns {Built} */
function buildPosteriors(box) {
  const { items, xs } = currentRun(ring("terrain"));
  // Terrains that were ever likely (> 1 %) in the window: a legend of seven all-zero lines
  // would crowd a tablet's card.
  const names = new Set();
  for (const m of items) {
    for (const [k, v] of Object.entries(m.posteriors || {})) if (typeof v === "number" && v > 0.01) names.add(k);
  }
  const terrains = [...names].sort();
  const ys = terrains.map((t) => items.map((m) => num(m.posteriors?.[t]) ?? null));
  const conf = items.map((m) => num(m.confidence));
  const ax = axisColors();
  box.dataset.points = String(items.length);
  return {
    key: terrains.join(","),
    data: /** @type {uPlot.AlignedData} */ ([xs, ...ys, conf]),
    opts: {
      ...size(box), cursor: { show: false }, legend: { show: true, live: false },
      scales: { x: { time: false }, y: { range: [0, 1] } },
      axes: [{ ...ax, size: 30 }, { ...ax, size: 40 }],
      series: [{}, ...terrains.map((t) => ({ label: pretty(t), stroke: terrainColor(t), width: 1.5, points: { show: false } })),
        { label: "confidence", stroke: cssVar("--text", "#e8e8ea"), width: 2, dash: [6, 4], points: { show: false } }],
    },
  };
}

/** @param {HTMLElement} box @returns {Built} */
function buildMotion(box) {
  const [xs, speed, power, jpm] = states.columns(WINDOW_S);
  const ax = axisColors();
  box.dataset.points = String(xs.length);
  return {
    key: "",
    data: /** @type {uPlot.AlignedData} */ ([xs, speed, power, jpm]),
    opts: {
      ...size(box), cursor: { show: false }, legend: { show: true, live: false },
      scales: { x: { time: false }, mps: { auto: true }, w: { auto: true }, jpm: { auto: true } },
      axes: [{ ...ax, size: 30 }, { ...ax, scale: "mps", size: 40, stroke: cssVar("--accent", "#4aa3ff") },
        { ...ax, scale: "w", side: 1, size: 40, grid: { show: false }, stroke: cssVar("--warn", "#e0a030") }],
      series: [{},
        { label: "speed m/s", scale: "mps", stroke: cssVar("--accent", "#4aa3ff"), width: 1.5 },
        { label: "power W", scale: "w", stroke: cssVar("--warn", "#e0a030"), width: 1.5 },
        { label: "J/m", scale: "jpm", stroke: cssVar("--good", "#3cb371"), width: 1.5 }],
    },
  };
}

/** @param {HTMLElement} box @returns {Built} */
function buildBattery(box) {
  const cols = states.columns(WINDOW_S);
  const xs = cols[0], volts = cols[4];
  const bad = cssVar("--bad", "#e5484d");
  const ax = axisColors();
  box.dataset.points = String(volts.filter((v) => v !== null).length);
  return {
    key: "",
    data: /** @type {uPlot.AlignedData} */ ([xs, volts]),
    opts: {
      ...size(box), cursor: { show: false }, legend: { show: true, live: false },
      scales: {
        x: { time: false },
        // The threshold is always in range, so its line is always on the plot.
        y: { range: (_u, lo, hi) => {
          const a = Math.min(lo ?? threshold, threshold), b = Math.max(hi ?? threshold, threshold);
          const pad = Math.max(0.2, 0.1 * (b - a));
          return [a - pad, b + pad];
        } },
      },
      axes: [{ ...ax, size: 30 }, { ...ax, size: 40 }],
      series: [{}, { label: "battery V", stroke: cssVar("--accent", "#4aa3ff"), width: 1.5 }],
      hooks: { draw: [(u) => drawThreshold(u, box, bad)] },
    },
  };
}

/** The low-battery line, drawn on the plot's canvas; its position is kept in
 * ``data-threshold-y`` (CSS px from the plot's top) for tests.
 * @param {uPlot} u @param {HTMLElement} box @param {string} color */
function drawThreshold(u, box, color) {
  const y = u.valToPos(threshold, "y", true);
  if (!Number.isFinite(y)) return;
  const ctx = u.ctx;
  ctx.save();
  ctx.strokeStyle = color;
  ctx.lineWidth = 2 * uPlot.pxRatio;
  ctx.setLineDash([8 * uPlot.pxRatio, 4 * uPlot.pxRatio]);
  ctx.beginPath();
  ctx.moveTo(u.bbox.left, y);
  ctx.lineTo(u.bbox.left + u.bbox.width, y);
  ctx.stroke();
  ctx.restore();
  box.dataset.thresholdY = (u.valToPos(threshold, "y") + u.bbox.top / uPlot.pxRatio).toFixed(1);
  box.dataset.thresholdV = String(threshold);
}

// -- redraw scheduling ------------------------------------------------------------------------

/** Mark the named plots (all if none) for the next redraw: each redraws only when its own
 * data came (PCA: packets, posteriors: terrain, motion and battery: states).
 * @param {...string} names */
function markDirty(...names) {
  for (const p of plots) if (!names.length || names.includes(p.name)) p.dirty = true;
  if (scheduled) return;
  scheduled = true;
  const wait = Math.max(0, lastDraw + 1000 / REDRAW_HZ - performance.now());
  if (wait > 0) setTimeout(() => requestAnimationFrame(redraw), wait);
  else requestAnimationFrame(redraw);
}

function redraw() {
  scheduled = false;
  const t0 = performance.now();
  lastDraw = t0;
  for (const p of plots) {
    if (!p.dirty) continue;
    if (!widths.get(p.box)) continue;  // hidden (no size yet): drawn when it gets one
    p.dirty = false;
    const { opts, data, key } = p.build(p.box);
    if (!p.chart || key !== p.key) {
      // A new set of series (terrains seen): a new chart; otherwise only new data.
      p.chart?.destroy();
      p.chart = new uPlot(opts, data, /** @type {HTMLElement} */ (p.box.querySelector(".plot-area") || p.box));
      p.key = key;
    } else {
      p.chart.setData(data);
    }
  }
  if (benchTimes) {
    benchTimes.push(performance.now() - t0);
    if (benchTimes.length > BENCH_KEEP) benchTimes.splice(0, benchTimes.length - BENCH_KEEP);
  }
}

// -- battery ----------------------------------------------------------------------------------

/** @param {any} s */
function checkBattery(s) {
  const v = s?.battery_v;
  if (typeof v !== "number" || !(v > 0)) return;  // no reading
  const wasLow = battery?.low ?? false;
  const low = wasLow ? v < threshold + BATTERY_HYSTERESIS_V : v < threshold;
  const changed = !battery || battery.low !== low || battery.threshold_v !== threshold;
  battery = { low, voltage_v: v, threshold_v: threshold };
  if (changed) publish("battery", { ...battery });
}

/** @param {string} raw @returns {number | null} a usable threshold in volts, or null */
export function parseThreshold(raw) {
  const v = Number(raw);
  return raw.trim() !== "" && Number.isFinite(v) && v > 0 && v < 1000 ? v : null;
}

function loadThreshold() {
  let raw = null;
  try { raw = localStorage.getItem(BATTERY_KEY); } catch (_) { /* storage off: the default */ }
  return parseThreshold(raw ?? "") ?? BATTERY_DEFAULT_V;
}

// -- the region -------------------------------------------------------------------------------

/** @param {HTMLElement} box @param {string} text */
function setTitle(box, text) {
  const h = box.querySelector("h3");
  if (h && h.textContent !== text) h.textContent = text;
}

/** @param {HTMLElement} root @param {string} name @param {string} title @param {Plot["build"]} build */
function addPlot(root, name, title, build) {
  const box = document.createElement("div");
  box.className = "plot";
  box.id = `plot-${name}`;
  box.innerHTML = `<h3></h3><div class="plot-area"></div>`;
  setTitle(box, title);
  root.append(box);
  plots.push({ name, chart: null, box, key: "", build, dirty: true });
  return box;
}

export function init() {
  const params = new URLSearchParams(location.search);
  if (params.get("plots") === "0") return;
  if (params.get("bench") === "1") benchTimes = /** @type {any} */ (window).__plotsBench = [];
  const region = document.getElementById("plots");
  if (!region) return;
  threshold = loadThreshold();
  region.innerHTML = `<h2>Plots</h2><div class="plots-grid"></div>`;
  const grid = /** @type {HTMLElement} */ (region.querySelector(".plots-grid"));
  addPlot(grid, "pca", "PCA of the packets", buildPca);
  addPlot(grid, "posteriors", "Posteriors, confidence", buildPosteriors);
  addPlot(grid, "motion", "Speed, power, J/m", buildMotion);
  const bat = addPlot(grid, "battery", "Battery", buildBattery);
  const label = document.createElement("label");
  label.className = "plot-threshold";
  label.innerHTML = `low below <input id="battery-low-v" type="number" min="0" max="999" step="0.1"> V`;
  bat.querySelector("h3")?.after(label);
  const input = /** @type {HTMLInputElement} */ (label.querySelector("input"));
  input.value = String(threshold);
  input.addEventListener("input", () => {
    const v = parseThreshold(input.value);
    input.setAttribute("aria-invalid", v === null ? "true" : "false");
    if (v === null) return;  // typing "2" on the way to "21": keep the last good one
    threshold = v;
    try { localStorage.setItem(BATTERY_KEY, String(v)); } catch (_) { /* not kept */ }
    markDirty("battery");  // new data re-ranges the plot, so the line stays on it
    if (battery) checkBattery({ battery_v: battery.voltage_v });
  });
  region.hidden = false;
  // Resizes (layout, rotation): new sizes at the next redraw.
  const ro = new ResizeObserver((entries) => {
    for (const e of entries) widths.set(/** @type {HTMLElement} */ (e.target), e.contentRect.width);
    for (const p of plots) {
      if (!widths.get(p.box)) continue;
      if (p.chart) p.chart.setSize(size(p.box));
      else markDirty(p.name);
    }
  });
  for (const p of plots) ro.observe(p.box);
  subscribe("state", (s, meta) => {
    states.push(s.t_ns / 1e9, [s.speed_mps, s.power_w, s.energy_per_metre_j,
      s.battery_v > 0 ? s.battery_v : null]);
    if (!meta.history) checkBattery(s);
    markDirty("motion", "battery");
  });
  // The theme's colours are read when a chart is built: a theme switch builds them again.
  new MutationObserver(() => {
    for (const p of plots) { p.chart?.destroy(); p.chart = null; }
    markDirty();
  }).observe(document.documentElement, { attributes: true, attributeFilter: ["data-theme"] });
  subscribe("terrain", () => markDirty("posteriors"));
  subscribe("packet", () => markDirty("pca"));
  markDirty();
}
