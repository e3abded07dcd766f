// @ts-check
/* Dark (default) or a high-contrast light theme for sunlight; kept in localStorage. */

import { $, setText } from "../util.js";

const KEY = "gaitwise.theme";

/** @param {"dark" | "light"} theme */
function apply(theme) {
  document.documentElement.dataset.theme = theme;
  setText($("theme-toggle"), theme === "light" ? "dark theme" : "light theme");
  $("theme-toggle").setAttribute("aria-pressed", String(theme === "light"));
}

export function init() {
  let theme = "dark";
  try { theme = localStorage.getItem(KEY) === "light" ? "light" : "dark"; } catch (_) { /* no storage */ }
  apply(/** @type {"dark" | "light"} */ (theme));
  $("theme-toggle").onclick = () => {
    const next = document.documentElement.dataset.theme === "light" ? "dark" : "light";
    try { localStorage.setItem(KEY, next); } catch (_) { /* no storage */ }
    apply(next);
  };
}
