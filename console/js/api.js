// @ts-check
/* The REST client: the operator token (from sessionStorage), X-Operator and X-Lease-Id on
   every request; refusals become ApiError with the server's stable ``code``
   (backend/core/errors.py HTTP_STATUS), so the console decides on codes, not on prose. A
   request that cannot reach the server is an ApiError with code "unreachable". */

export const API = "/api/v1";
export const PATHS = {
  state: "/state", gaits: "/gaits", terrains: "/terrains", health: "/health",
  history: "/history?seconds=120",
  lease: "/control/lease", heartbeat: "/control/lease/heartbeat",
  override: "/control/override", auto: "/control/auto", mode: "/control/mode",
  arm: "/control/arm-wave-switch", halt: "/control/halt", resume: "/control/resume",
  recordings: "/recordings", recStart: "/recordings/start", recStop: "/recordings/stop",
  replayLoad: "/replay/load", replayPlay: "/replay/play", replayPause: "/replay/pause",
  replaySeek: "/replay/seek", replaySpeed: "/replay/speed",
};
/** @typedef {keyof typeof PATHS} PathKey */

const TOKEN_KEY = "gaitwise.token";
const LEASE_KEY = "gaitwise.lease";

/** @param {string} key */
function readSession(key) {
  try { return sessionStorage.getItem(key); } catch (_) { return null; }
}
/** @param {string} key @param {string | null} value */
function writeSession(key, value) {
  try {
    if (value === null) sessionStorage.removeItem(key); else sessionStorage.setItem(key, value);
  } catch (_) { /* storage disabled: it lasts as long as this page */ }
}

/* The operator token arrives once, in the URL `gaitwise serve` prints. Keep it in this tab's
   session storage (a reload keeps working) and take it out of the address bar at once, so it
   does not stay in the history, a screenshot or a shared link; other parameters stay. */
function takeTokenFromUrl() {
  const url = new URL(location.href);
  const fromUrl = url.searchParams.get("token");
  if (fromUrl) writeSession(TOKEN_KEY, fromUrl);
  if (fromUrl !== null) {
    url.searchParams.delete("token");
    history.replaceState(history.state, "", url.pathname + url.search + url.hash);
  }
  return fromUrl || readSession(TOKEN_KEY) || "";
}

/** Who this console is: token, lease id, operator name (the name input sets it). */
export const session = {
  token: takeTokenFromUrl(),
  /** @type {string | null} */
  leaseId: readSession(LEASE_KEY),
  operator: "",
  /** @param {string | null} id */
  setLease(id) { this.leaseId = id; writeSession(LEASE_KEY, id); },
};

/** A refusal or failure, by code. ``status`` 0: no HTTP answer (code "unreachable"). */
export class ApiError extends Error {
  /** @param {number} status @param {string} code @param {string} message @param {Record<string, any>} [body] */
  constructor(status, code, message, body = {}) {
    super(message);
    this.status = status;
    this.code = code;
    this.body = body;
    /** @type {string | null} */
    this.holder = typeof body.holder === "string" ? body.holder : null;
    this.needsConfirmation = code === "needs_confirmation" || body.needs_confirmation === true;
  }
}

/** The code a body without one stands for (a 422 from validation, a plain 404).
 * @param {number} status */
function codeOfStatus(status) {
  return { 401: "unauthenticated", 403: "cross_origin", 404: "not_found", 422: "invalid" }[status]
    || (status >= 500 ? "server_error" : "refused");
}

/** @param {unknown} detail */
function messageOf(detail) {
  if (typeof detail === "string") return detail;
  if (Array.isArray(detail)) {
    return detail.map((e) => (e && typeof e === "object" && "msg" in e)
      ? `${Array.isArray(e.loc) ? e.loc.join(".") + ": " : ""}${e.msg}` : String(e)).join("; ");
  }
  return detail === undefined ? "" : JSON.stringify(detail);
}

/**
 * @param {string} method
 * @param {PathKey | string} key  a PATHS key or a path under /api/v1
 * @param {unknown} [body]
 * @param {{timeoutMs?: number}} [opts]
 * @returns {Promise<any>}
 */
export async function request(method, key, body, { timeoutMs = 8000 } = {}) {
  /** @type {Record<string, string>} */
  const headers = { "Content-Type": "application/json" };
  if (session.token) headers["Authorization"] = "Bearer " + session.token;
  if (session.leaseId) headers["X-Lease-Id"] = session.leaseId;
  if (session.operator) headers["X-Operator"] = session.operator;
  const path = /** @type {Record<string, string>} */ (PATHS)[key] || key;
  const abort = new AbortController();
  const timer = setTimeout(() => abort.abort(), timeoutMs);
  /** @type {Response} */
  let res;
  try {
    res = await fetch(API + path, {
      method, headers, signal: abort.signal,
      body: body === undefined ? undefined : JSON.stringify(body),
    });
  } catch (_) {
    throw new ApiError(0, "unreachable", "the console server cannot be reached (network down or "
      + "`gaitwise serve` stopped)");
  } finally {
    clearTimeout(timer);
  }
  /** @type {any} */
  let data = null;
  try { data = await res.json(); } catch (_) { data = null; }
  if (!res.ok) {
    const b = data && typeof data === "object" ? data : { detail: res.statusText };
    const code = typeof b.code === "string" && b.code ? b.code : codeOfStatus(res.status);
    throw new ApiError(res.status, code, messageOf(b.detail) || res.statusText, b);
  }
  return data;
}

/** What to tell a person about an error. @param {unknown} err */
export function explain(err) {
  if (err instanceof ApiError) {
    if (err.code === "unauthenticated") {
      return "Not authorised: open the console with the URL (and ?token=) printed by `gaitwise serve`.";
    }
    if (err.code === "unreachable") return "Server unreachable: " + err.message;
    return err.message;
  }
  return err instanceof Error ? err.message : String(err);
}
