// @ts-check
/* The notice area: a short persistent list instead of toasts that overwrite each other.
   The same text again (a warning every second) bumps a count on its line instead of adding
   one; info lines fade after a while, warnings and errors stay until dismissed. */

import { $ } from "./util.js";

/** @typedef {"info" | "warning" | "error"} Level */

const MAX = 6;
const INFO_MS = 12000;
/** @type {Map<string, {li: HTMLLIElement, count: number, timer: number}>} */
const lines = new Map();

/** Show ``text``; returns its line.
 * @param {string} text @param {Level} [level] */
export function notify(text, level = "info") {
  const box = $("notices");
  const key = level + "\u0000" + text;
  const now = new Date().toLocaleTimeString();
  let line = lines.get(key);
  if (line) {
    line.count += 1;
    const count = /** @type {HTMLElement} */ (line.li.querySelector(".count"));
    count.textContent = `×${line.count}`;
    count.hidden = false;
    /** @type {HTMLElement} */ (line.li.querySelector(".when")).textContent = now;
  } else {
    const li = document.createElement("li");
    li.className = `notice ${level}`;
    li.setAttribute("role", level === "info" ? "status" : "alert");
    const msg = document.createElement("span");
    msg.className = "msg";
    msg.textContent = text;
    const count = document.createElement("span");
    count.className = "count";
    count.hidden = true;
    const when = document.createElement("span");
    when.className = "when";
    when.textContent = now;
    const close = document.createElement("button");
    close.className = "dismiss";
    close.type = "button";
    close.title = "dismiss";
    close.setAttribute("aria-label", "dismiss");
    close.textContent = "×";
    close.onclick = () => drop(key);
    li.append(msg, count, when, close);
    line = { li, count: 1, timer: 0 };
    lines.set(key, line);
  }
  box.prepend(line.li);  // the newest on top
  if (level === "info") {
    clearTimeout(line.timer);
    line.timer = window.setTimeout(() => drop(key), INFO_MS);
  }
  while (box.children.length > MAX) {
    const last = /** @type {HTMLElement} */ (box.lastElementChild);
    for (const [k, l] of lines) if (l.li === last) lines.delete(k);
    last.remove();
  }
  box.hidden = false;
  return line.li;
}

/** @param {string} key */
function drop(key) {
  const line = lines.get(key);
  if (!line) return;
  clearTimeout(line.timer);
  line.li.remove();
  lines.delete(key);
  $("notices").hidden = lines.size === 0;
}
