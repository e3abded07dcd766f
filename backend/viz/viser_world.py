"""What the viser view draws around the robot: the static scene, the trail, the waves.

``build_scene`` adds every handle once (``ViserScene`` then mutates them in place);
``Trail`` lays tiles along the path as the robot goes (the belief strip, and the ground
itself when no course is known); ``Waves`` moves the water surface of surf and water patches
so it meets the robot at its measured heave. All are called by ``ViserScene`` from inside
``server.atomic()``.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np
import viser

from backend.sim.terrains import get_terrain
from backend.viz import hexapod_geometry as geo
from pipeline.adapt import WATER_TERRAINS

TRAIL_STEP_M = 0.25
TRAIL_MAX_TILES = 400
MAX_TILES_PER_TICK = 40
WATER_WIDTH_M = 4.0
GROUND_WIDTH_M = 3.0
# Water depth when no ground truth says otherwise (the simulator's terrains).
DEFAULT_DEPTH_M = {"surf": 0.5, "water": 3.0}
WAVE_LENGTH_M = 6.0
_LOCAL_WATER_HALF_M = 3.0  # the sheet that travels with the robot when no course is known
_LOCAL_WATER_NX = 25

Patch = tuple[str, float, float]  # terrain, x0, x1 (m along the course)


def default_depth(terrain: str | None) -> float:
    """Water depth of a terrain (m): the simulator's value, 0 for dry land."""
    if terrain not in WATER_TERRAINS:
        return 0.0
    try:

        return float(get_terrain(terrain).depth_m)  # type: ignore[arg-type]
    except (ImportError, ValueError):
        return DEFAULT_DEPTH_M[terrain]  # type: ignore[index]


def build_scene(server: viser.ViserServer, patches: list[Patch],
                leg_type: str) -> dict[str, Any]:
    """Add the whole scene (ground, water, robot, labels, GUI) once; the handles by key.

    Keys: ``world``, ``robot``, ``leg_0`` .. ``leg_5``, ``label_terrain``, ``label_gait``,
    ``follow`` (checkbox), ``rate`` (markdown), ``water_<i>`` per water patch, or
    ``water_local`` without a course.
    """
    scene = server.scene
    h: dict[str, Any] = {}
    server.initial_camera.position = (-1.6, -1.5, 1.0)
    server.initial_camera.look_at = (0.3, 0.0, 0.2)
    h["world"] = scene.add_frame("/world", show_axes=False)
    length = patches[-1][2] if patches else 0.0
    scene.add_grid("/world/grid", width=max(20.0, length + 10.0), height=GROUND_WIDTH_M * 4,
                   position=(length / 2, 0.0, -0.002), cell_size=0.5, section_size=5.0,
                   cell_color=(70, 70, 80), section_color=(100, 100, 110))
    for i, (terrain, x0, x1) in enumerate(patches):
        ground_z = -default_depth(terrain)
        scene.add_box(f"/world/ground/patch_{i}", color=geo.terrain_color(terrain),
                      dimensions=(x1 - x0, GROUND_WIDTH_M, 0.02),
                      position=((x0 + x1) / 2, 0.0, ground_z - 0.01), cast_shadow=False)
        scene.add_label(f"/world/ground/patch_{i}/name", terrain.replace("_", " "),
                        position=(-(x1 - x0) / 2 + 0.3, GROUND_WIDTH_M / 2, 0.05),
                        font_screen_scale=0.8)
        if terrain in WATER_TERRAINS:
            v, f = geo.grid_mesh(x0, x1, WATER_WIDTH_M, nx=max(8, int((x1 - x0) / 0.25)))
            h[f"water_{i}"] = scene.add_mesh_simple(
                f"/world/water/surface_{i}", v, f, color=(60, 140, 200), opacity=0.55,
                side="double", cast_shadow=False, receive_shadow=False)
    if not patches:
        # No course: one water sheet that travels with the robot when it is in the water.
        v, f = geo.grid_mesh(-_LOCAL_WATER_HALF_M, _LOCAL_WATER_HALF_M, WATER_WIDTH_M,
                             nx=_LOCAL_WATER_NX)
        h["water_local"] = scene.add_mesh_simple(
            "/world/water/surface_local", v, f, color=(60, 140, 200), opacity=0.55,
            side="double", cast_shadow=False, receive_shadow=False, visible=False)
    h["robot"] = scene.add_frame("/world/robot", show_axes=False,
                                 position=(0.0, 0.0, geo.RIDE_HEIGHT_M))
    scene.add_box("/world/robot/body", color=(230, 180, 40), dimensions=geo.BODY_SIZE_M)
    # A dark stripe on the front face shows which way the robot faces.
    scene.add_box("/world/robot/front", color=(40, 40, 40),
                  dimensions=(0.01, geo.BODY_SIZE_M[1] * 0.8, geo.BODY_SIZE_M[2] * 0.5),
                  position=(geo.BODY_SIZE_M[0] / 2 + 0.005, 0.0, 0.0))
    verts, faces = geo.leg_mesh(leg_type)
    for i, hip in enumerate(geo.hip_positions()):
        h[f"leg_{i}"] = scene.add_frame(f"/world/robot/leg_{i}", show_axes=False,
                                        position=tuple(hip))
        scene.add_mesh_simple(f"/world/robot/leg_{i}/shape", verts, faces,
                              color=(50, 50, 55), side="double")
    h["label_terrain"] = scene.add_label("/world/robot/label_terrain", "terrain: ?",
                                         position=(0.0, 0.0, 0.45), anchor="bottom-center")
    h["label_gait"] = scene.add_label("/world/robot/label_gait", "gait: ?",
                                      position=(0.0, 0.0, 0.33), anchor="bottom-center")
    h["follow"] = server.gui.add_checkbox("Follow robot", initial_value=True)
    h["rate"] = server.gui.add_markdown("")
    return h


class Trail:
    """Tiles along the path: a belief strip coloured by the terrain estimate, plus ground
    tiles coloured by the terrain underfoot when there is no course to draw.

    ``tiles`` holds (belief tile, [ground tile]) handles, oldest first, at most
    ``TRAIL_MAX_TILES``. Once full, the oldest tile is moved and recoloured in place to be
    the newest: viser keeps every scene message a late client needs, and a removed node
    leaves its remove message there for good, so laying a new tile and removing the oldest
    grew the server's memory with every tile (about 0.6 MB/min, idle, bench/bench_soak.py).
    Tile names are slot numbers, so a new run after ``clear`` reuses them too.
    """

    def __init__(self, *, paint_ground: bool) -> None:
        self.paint_ground = paint_ground
        self.tiles: deque[tuple[Any, ...]] = deque()
        self._last = (math.nan, math.nan)

    def clear(self) -> None:
        """Remove every tile (a new run: the old path is stale)."""
        while self.tiles:
            for old in self.tiles.popleft():
                old.remove()
        self._last = (math.nan, math.nan)

    def update(self, scene: Any, x: float, y: float, ground_z: float, *, yaw_rad: float,
               estimate: str | None, ground: str | None) -> None:
        """Lay a tile every ``TRAIL_STEP_M`` of travel since the last one (m, world frame).

        Tiles fill the whole way since the last call (the idle rate is slow), up to
        ``MAX_TILES_PER_TICK``; a longer jump (a seek) starts the trail again where it lands.
        """
        if not (math.isfinite(x) and math.isfinite(y)):
            return
        lx, ly = self._last
        dist = math.hypot(x - lx, y - ly) if math.isfinite(lx) else math.inf
        if dist < TRAIL_STEP_M:
            return
        if dist > TRAIL_STEP_M * MAX_TILES_PER_TICK:
            points = [(x, y)]
        else:
            n = int(dist // TRAIL_STEP_M)
            points = [(lx + (x - lx) * k * TRAIL_STEP_M / dist,
                       ly + (y - ly) * k * TRAIL_STEP_M / dist) for k in range(1, n + 1)]
        self._last = points[-1]
        yaw = geo.quat_about_z(yaw_rad)
        belief, under = geo.terrain_color(estimate), geo.terrain_color(ground)
        for px, py in points:
            belief_at, ground_at = (px, py, ground_z + 0.006), (px, py, ground_z - 0.01)
            if len(self.tiles) >= TRAIL_MAX_TILES:  # full: the oldest becomes the newest
                handles = self.tiles.popleft()
                for h, color, at in zip(handles, (belief, under), (belief_at, ground_at),
                                        strict=False):
                    h.position, h.wxyz, h.color = at, yaw, color
                self.tiles.append(handles)
                continue
            n = len(self.tiles)
            new = [scene.add_box(
                f"/world/belief/tile_{n}", color=belief,
                dimensions=(TRAIL_STEP_M, 0.12, 0.01), wxyz=yaw, position=belief_at,
                cast_shadow=False)]
            if self.paint_ground:
                new.append(scene.add_box(
                    f"/world/ground/trail_{n}", color=under,
                    dimensions=(TRAIL_STEP_M, GROUND_WIDTH_M, 0.02), wxyz=yaw,
                    position=ground_at, cast_shadow=False))
            self.tiles.append(tuple(new))


class Waves:
    """The water surface of the course's water patches (or of the local sheet), moved so
    the wave under the robot is at its measured heave, rising or falling as it does."""

    def __init__(self, patches: list[Patch], handles: dict[str, Any]) -> None:
        self._patches = patches
        self._h = handles
        self._amp_m = 0.05
        self._last_heave = 0.0
        self._local_visible: bool | None = None

    def _phase(self, x: float, heave_m: float) -> float:
        """Phase (rad) that puts the surface at ``heave_m`` (m) at ``x`` (m)."""
        self._amp_m = max(0.05, 0.999 * self._amp_m, abs(heave_m))
        s = float(np.clip(heave_m / self._amp_m, -1.0, 1.0))
        base = math.asin(s) if heave_m >= self._last_heave else math.pi - math.asin(s)
        self._last_heave = heave_m
        return base - 2 * math.pi / WAVE_LENGTH_M * x

    def update(self, x: float, heave_m: float, *, in_water: bool) -> None:
        """Move the surfaces near the robot at ``x`` (m), heave ``heave_m`` (m)."""
        phase = self._phase(x, heave_m) if in_water else 0.0
        for i, (terrain, x0, x1) in enumerate(self._patches):
            if terrain not in WATER_TERRAINS:
                continue
            if not (in_water and x0 - 3.0 <= x < x1 + 3.0):
                continue
            handle = self._h[f"water_{i}"]
            v = np.array(handle.vertices, dtype=np.float32)
            v[:, 2] = geo.wave_surface(v[:, 0], level_m=0.0, amplitude_m=self._amp_m,
                                       phase_rad=phase)
            handle.vertices = v
        local = self._h.get("water_local")
        if local is None:
            return
        if self._local_visible != in_water:  # each assignment is a message: only on change
            local.visible = in_water
            self._local_visible = in_water
        if in_water:
            v = np.array(local.vertices, dtype=np.float32)
            xs = np.linspace(-_LOCAL_WATER_HALF_M, _LOCAL_WATER_HALF_M,
                             _LOCAL_WATER_NX).repeat(2) + x
            v[:, 0] = xs
            v[:, 2] = geo.wave_surface(xs, level_m=0.0, amplitude_m=self._amp_m,
                                       phase_rad=phase)
            local.vertices = v
