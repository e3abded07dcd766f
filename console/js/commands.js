// @ts-check
/* Operator commands: send, and on a ``needs_confirmation`` refusal ask the operator and send
   again with confirm. Outcomes go to the notice area. */

import { ApiError, explain, request } from "./api.js";
import { confirmDialog } from "./dialog.js";
import { notify } from "./notices.js";

/** The server's wording ends with API advice ("send confirm=true"): say it for people.
 * @param {string} message */
function confirmText(message) {
  const why = message.replace(/^needs confirmation:\s*/i, "")
    .replace(/[;,.]?\s*send confirm=true\.?\s*$/i, "");
  return why.charAt(0).toUpperCase() + why.slice(1) + ". Do it anyway?";
}

/** An accepted command's notice; one the server accepted with a note (an override to a
 * gait the model has no classifier for) says it, as a warning.
 * @param {string} label @param {string} how @param {any} r */
function notifyAccepted(label, how, r) {
  const note = r && r.result && typeof r.result.note === "string" ? r.result.note : "";
  if (note) notify(`${label}: ${how}, but ${note}`, "warning");
  else notify(`${label}: ${how}`);
}

/**
 * @param {import("./api.js").PathKey} key @param {Record<string, unknown>} body @param {string} label
 * @returns {Promise<any>} the result, or null when refused or cancelled
 */
export async function command(key, body, label) {
  try {
    const r = await request("POST", key, body);
    notifyAccepted(label, "accepted", r);
    return r;
  } catch (err) {
    if (err instanceof ApiError && err.needsConfirmation) {
      const ok = await confirmDialog("Confirm " + label, confirmText(err.message));
      if (!ok) { notify(`${label}: cancelled`); return null; }
      try {
        const r = await request("POST", key, { ...body, confirm: true });
        notifyAccepted(label, "accepted (confirmed)", r);
        return r;
      } catch (err2) { notify(`${label}: ${explain(err2)}`, "error"); return null; }
    }
    notify(`${label}: ${explain(err)}`, "error");
    return null;
  }
}
