// @ts-check
/* Motion and power. */

import { subscribe } from "../store.js";
import { $, fmt, setText } from "../util.js";

/** @param {import("../contracts").State} s */
function render(s) {
  setText($("speed"), fmt(s.speed_mps));
  setText($("distance"), fmt(s.distance_m, 1));
  setText($("power"), fmt(s.power_w, 1));
  setText($("epm"), fmt(s.energy_per_metre_j, 1));
  setText($("battery-v"), fmt(s.battery_v, 1));
  setText($("battery-a"), fmt(s.battery_a, 2));
  setText($("energy"), fmt(s.energy_j, 0));
}

export function init() {
  subscribe("state", (s, meta) => { if (!meta.history) render(s); });
}
