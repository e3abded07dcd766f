// @ts-check
/* Small DOM and formatting helpers shared by every view. */

/** The element with this id (the page and the modules are checked to agree: test_console_static).
 * @param {string} id
 * @returns {HTMLElement} */
export function $(id) {
  const el = document.getElementById(id);
  if (!el) throw new Error(`the page has no #${id}`);
  return el;
}

/** @param {string} id */
export const input = (id) => /** @type {HTMLInputElement} */ ($(id));
/** @param {string} id */
export const select = (id) => /** @type {HTMLSelectElement} */ ($(id));
/** @param {string} id */
export const button = (id) => /** @type {HTMLButtonElement} */ ($(id));
/** @param {string} id */
export const canvas = (id) => /** @type {HTMLCanvasElement} */ ($(id));
/** @param {string} id */
export const iframe = (id) => /** @type {HTMLIFrameElement} */ ($(id));
/** @param {string} id */
export const dialog = (id) => /** @type {HTMLDialogElement} */ ($(id));

/** Write text only when it changed (states come at 20 Hz: no needless layout work).
 * @param {HTMLElement} el @param {string} text */
export function setText(el, text) {
  if (el.textContent !== text) el.textContent = text;
}

/** @param {HTMLElement} el @param {string} cls */
export function setClass(el, cls) {
  if (el.className !== cls) el.className = cls;
}

/** @param {number | null | undefined} v @param {number} [d] */
export const fmt = (v, d = 2) =>
  (v === null || v === undefined || Number.isNaN(v)) ? "–" : Number(v).toFixed(d);

// The pipeline's name for ground that fits no trained terrain (pipeline/adapt.py UNKNOWN_TERRAIN).
export const UNKNOWN_TERRAIN = "unknown";

/** @param {string | null | undefined} t */
export const pretty = (t) =>
  t === UNKNOWN_TERRAIN ? "unknown terrain" : (t ? String(t).replace(/_/g, " ") : "?");

/** Run time as m:ss.s, or wall-clock time for wall-clock stamps.
 * @param {number} tNs */
export function clock(tNs) {
  const s = tNs / 1e9;
  if (s > 1e8) return new Date(tNs / 1e6).toLocaleTimeString();
  const m = Math.floor(s / 60);
  return `${m}:${(s - 60 * m).toFixed(1).padStart(4, "0")}`;
}

/** A CSS custom property of the current theme (canvases follow the theme).
 * @param {string} name @param {string} fallback */
export function cssVar(name, fallback) {
  const v = getComputedStyle(document.documentElement).getPropertyValue(name).trim();
  return v || fallback;
}

/** True when the source says it logs no leg angle (an IMU-only robot's log: state
 * ``sensors`` without "leg_angle"); false when it logs one or does not say.
 * @param {{sensors?: string[] | null} | null | undefined} s */
export function legless(s) {
  return Array.isArray(s?.sensors) && !s.sensors.includes("leg_angle");
}
