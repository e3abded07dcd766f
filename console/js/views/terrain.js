// @ts-check
/* The terrain card: estimate, confidence, truth, unknown terrain, and the 120 s timeline
   (truth on top, the estimate below with height = confidence). */

import { ring, subscribe } from "../store.js";
import { terrainColor, UNKNOWN_COLOR } from "../terrains.js";
import { $, canvas, cssVar, pretty, setText, UNKNOWN_TERRAIN } from "../util.js";

export const TIMELINE_S = 120;

/** @param {import("../contracts").State} s */
function render(s) {
  const now = $("terrain-now");
  setText(now, pretty(s.terrain));
  now.style.color = s.terrain ? terrainColor(s.terrain) : "";
  setText($("terrain-conf"), s.terrain_confidence == null ? "–" : `${Math.round(100 * s.terrain_confidence)}%`);
  $("terrain-conf-bar").style.width = `${100 * (s.terrain_confidence || 0)}%`;
  setText($("terrain-truth"), s.truth_terrain ? pretty(s.truth_terrain) : "unknown (no ground truth)");
  const unknown = s.terrain === UNKNOWN_TERRAIN;
  $("terrain-card").classList.toggle("terrain-unknown", unknown);
  const note = $("terrain-unknown");
  note.hidden = !unknown;
  setText(note, unknown
    ? `fits no trained terrain (see "Why this gait")${s.terrain_nearest ? `; the classifiers would say ${pretty(s.terrain_nearest)}` : ""}${s.terrain_unknown_reason ? ` (${s.terrain_unknown_reason})` : ""}`
    : "");
}

/** @type {CanvasPattern | null} */
let unknownPatternCache = null;
/** @param {CanvasRenderingContext2D} ctx */
function unknownPattern(ctx) {
  // Grey diagonal stripes: "unknown terrain" on the timeline, unlike any terrain's colour.
  if (unknownPatternCache) return unknownPatternCache;
  const c = document.createElement("canvas");
  c.width = c.height = 8;
  const g = /** @type {CanvasRenderingContext2D} */ (c.getContext("2d"));
  g.fillStyle = UNKNOWN_COLOR; g.fillRect(0, 0, 8, 8);
  g.strokeStyle = "rgb(230,230,235)"; g.lineWidth = 2;
  g.beginPath(); g.moveTo(0, 8); g.lineTo(8, 0); g.stroke();
  unknownPatternCache = ctx.createPattern(c, "repeat");
  return unknownPatternCache;
}

export function draw() {
  const cv = canvas("timeline");
  const ctx = cv.getContext("2d");
  if (!ctx || !cv.clientWidth) return;
  const dpr = devicePixelRatio;
  const w = cv.width = cv.clientWidth * dpr, h = cv.height = 70 * dpr;
  ctx.clearRect(0, 0, w, h);
  const states = ring("state");
  if (states.length < 2) return;
  const t1 = states[states.length - 1].t_ns / 1e9, t0 = t1 - TIMELINE_S;
  const x = (/** @type {number} */ t) => (t - t0) / TIMELINE_S * w;
  const mid = h * 0.4;
  let i = states.length - 1;
  while (i > 0 && states[i - 1].t_ns / 1e9 >= t0) i--;
  for (; i < states.length - 1; i++) {
    const s = states[i];
    const xa = x(s.t_ns / 1e9), xb = x(states[i + 1].t_ns / 1e9) + 1;
    ctx.fillStyle = s.truth_terrain ? terrainColor(s.truth_terrain) : cssVar("--line", "#222");
    ctx.fillRect(xa, 0, xb - xa, mid - 3 * dpr);
    const est = s.terrain;
    if (est) {
      const bh = (h - mid) * Math.max(0.1, s.terrain_confidence || 0);
      ctx.fillStyle = est === UNKNOWN_TERRAIN ? (unknownPattern(ctx) || UNKNOWN_COLOR) : terrainColor(est);
      ctx.fillRect(xa, h - bh, xb - xa, bh);
      // Unknown is not a wrong name: no error mark.
      if (s.truth_terrain && est !== s.truth_terrain && est !== UNKNOWN_TERRAIN) {
        ctx.fillStyle = "rgba(229,72,77,.9)";
        ctx.fillRect(xa, mid - 3 * dpr, xb - xa, 3 * dpr);
      }
    }
  }
  ctx.fillStyle = cssVar("--muted", "#9aa0aa");
  ctx.font = `${10 * dpr}px sans-serif`;
  ctx.fillText(`-${TIMELINE_S} s`, 2, h - 2);
}

export function init() {
  subscribe("state", (s, meta) => { if (!meta.history) render(s); });
}
