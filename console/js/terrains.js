// @ts-check
/* Terrain colours: the one place in the console. Same palette as the 3D view
   (backend/viz/hexapod_geometry.py TERRAIN_COLORS; test_console_static checks they agree).
   If GET /api/v1/terrains ever carries a ``color`` per terrain, that wins. */

/** @type {Record<string, string>} */
export const TERRAIN_COLORS = {
  concrete: "rgb(150,150,150)", tile: "rgb(200,196,186)", grass: "rgb(84,150,62)",
  dry_sand: "rgb(226,200,140)", wet_sand: "rgb(166,136,90)", surf: "rgb(120,170,170)",
  water: "rgb(40,90,150)",
};
export const UNKNOWN_COLOR = "rgb(110,110,120)";

/** @param {string | null | undefined} t */
export const terrainColor = (t) => (t && TERRAIN_COLORS[t]) || UNKNOWN_COLOR;

/** Take colours from the API's terrain list when it has them.
 * @param {unknown} list */
export function useTerrainList(list) {
  if (!Array.isArray(list)) return;
  for (const t of list) {
    if (!t || typeof t.name !== "string") continue;
    const c = t.color;
    if (typeof c === "string") TERRAIN_COLORS[t.name] = c;
    else if (Array.isArray(c) && c.length >= 3) TERRAIN_COLORS[t.name] = `rgb(${c.slice(0, 3).join(",")})`;
  }
}
