// @ts-check
/* gaitwise console: the entry module. Watches /ws (ws.js -> store.js -> views/*), sends
   operator commands over REST (api.js). No libraries, no build, nothing fetched from outside
   the backend that served this page. */

import { request, session } from "./api.js";
import { notify } from "./notices.js";
import { publish } from "./store.js";
import { useTerrainList } from "./terrains.js";
import * as ws from "./ws.js";
import * as gait from "./views/gait.js";
import * as halt from "./views/halt.js";
import * as header from "./views/header.js";
import * as lease from "./views/lease.js";
import * as link from "./views/link.js";
import * as log from "./views/eventlog.js";
import * as namestretch from "./views/namestretch.js";
import * as power from "./views/power.js";
import * as presence from "./views/presence.js";
import * as recordings from "./views/recordings.js";
import * as replay from "./views/replay.js";
import * as surf from "./views/surf.js";
import * as terrain from "./views/terrain.js";
import * as theme from "./views/theme.js";
import * as view3d from "./views/view3d.js";
import * as plots from "./views/plots.js";
import * as alarms from "./views/alarms.js";
import * as timeline from "./views/timeline.js";

async function loadTerrains() {
  try { useTerrainList(await request("GET", "terrains")); } catch (_) { /* the built-in palette */ }
}

async function main() {
  for (const view of [theme, header, halt, lease, gait, terrain, surf, power, link, log,
    recordings, replay, presence, view3d, namestretch]) view.init();
  plots.init();
  for (const view of [alarms, timeline]) view.init();
  if (!session.token) {
    notify("No operator token: watching only. Open the URL printed by `gaitwise serve` to control.", "warning");
  }
  await Promise.all([gait.loadGaits(), view3d.loadHealth(), recordings.load(), loadTerrains()]);
  try { publish("state", await request("GET", "state")); } catch (_) { /* the socket brings it */ }
  ws.start();
  setInterval(() => { terrain.draw(); surf.draw(); }, 250);
}

if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", main);
else main();
