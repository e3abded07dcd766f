// @ts-check
/* The confirmation dialog (the native <dialog>). */

import { $, dialog, input } from "./util.js";

/**
 * @param {string} title @param {string} text
 * @param {{askReason?: boolean}} [opts]
 * @returns {Promise<boolean | string | null>} ok, or the reason given (null: cancelled)
 */
export function confirmDialog(title, text, { askReason = false } = {}) {
  const dlg = dialog("confirm");
  $("confirm-title").textContent = title;
  $("confirm-text").textContent = text;
  $("confirm-reason-row").hidden = !askReason;
  input("confirm-reason").value = "";
  return new Promise((resolve) => {
    const done = () => {
      dlg.removeEventListener("close", done);
      const ok = dlg.returnValue === "ok";
      resolve(askReason ? (ok ? input("confirm-reason").value.trim() || null : null) : ok);
    };
    dlg.addEventListener("close", done);
    dlg.returnValue = "";
    dlg.showModal();
  });
}
