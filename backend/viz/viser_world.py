"""What the viser view draws around the robot: ground, water, grid and sky.

Every piece is a fixed set of scene nodes made once and then mutated in place, so a run of
any length keeps the scene (and viser's message buffer, which keeps the last message of
every node for late clients) bounded:

- ``Ground``: one batched mesh of ``GROUND_TILES`` boxes, a window from ``GROUND_BEHIND_M``
  behind the robot to ``GROUND_AHEAD_M`` ahead of it along the course axis. When the robot
  crosses a tile the window slides: the tiles are re-placed and recoloured (no node is added
  or removed). Each tile's top is the ground at its x (0 on land, the seabed -depth under
  surf and water) and its colour the terrain there: the course's truth when the course is
  known, else what was underfoot when the robot passed (truth, or the pipeline's estimate).
- ``Water``: one wave mesh over the water (surf and water) in the window, moved so that the
  wave at the robot is at its measured heave, rising or falling as it does.
- a grid (viser's infinite grid) and a sky gradient as the background image.

``ViserScene`` calls them from inside ``server.atomic()``; the trail and the estimate band
are ``backend.viz.viser_trail``.
"""

from __future__ import annotations

import bisect
import math
from collections import OrderedDict
from typing import Any

import numpy as np
import viser

from backend.sim.terrains import get_terrain
from backend.viz import hexapod_geometry as geo
from pipeline.adapt import WATER_TERRAINS

TILE_M = 0.5
GROUND_BEHIND_M = 18.0
GROUND_AHEAD_M = 30.0
GROUND_TILES = int(round((GROUND_BEHIND_M + GROUND_AHEAD_M) / TILE_M))
GROUND_WIDTH_M = 24.0
GROUND_FLOOR_Z_M = -4.0  # bottom of every ground box: below the deepest water's seabed
PAINTED_MAX_TILES = 8000  # ground remembered from the path when no course is known (4 km)
WATER_NX = 121
GRID_SNAP_M = 5.0
WAVE_LENGTH_M = 6.0
IDLE_WAVE_AMPLITUDE_M = 0.03  # the sea still moves while the robot is on land
IDLE_WAVE_PERIOD_S = 7.0
# Water depth when no ground truth says otherwise (the simulator's terrains).
DEFAULT_DEPTH_M = {"surf": 0.5, "water": 3.0}
WATER_COLOR = (50, 130, 200)
SKY_TOP = (22, 34, 58)
SKY_HORIZON = (120, 150, 180)

Patch = tuple[str, float, float]  # terrain, x0, x1 (m along the course)
# The sun from behind-left and above (a directional light shines along its -z axis): a
# rotation of about 40 degrees about an axis between +x and -y tilts it.
_SUN_WXYZ = (0.94, 0.24, -0.24, 0.0)


def default_depth(terrain: str | None) -> float:
    """Water depth of a terrain (m): the simulator's value, 0 for dry land."""
    if terrain not in WATER_TERRAINS:
        return 0.0
    try:
        return float(get_terrain(terrain).depth_m)  # type: ignore[arg-type]
    except (ImportError, ValueError):
        return DEFAULT_DEPTH_M[terrain]  # type: ignore[index]


def ground_top_m(terrain: str | None) -> float:
    """Height (m) of the ground of ``terrain``: 0 on land, the seabed under water."""
    return -default_depth(terrain)


class GroundMap:
    """The terrain at a world x (m along the course axis).

    With course ``patches`` (laid from x = 0) the course is the truth; before its start the
    first terrain and past its end the last one continue (as the simulator does). Without a
    course, ``paint`` records what was underfoot tile by tile as the robot goes (at most
    ``PAINTED_MAX_TILES``, the oldest forgotten first) and unvisited ground is None.
    """

    def __init__(self, patches: list[Patch]) -> None:
        self.patches = patches
        self._starts = [p[1] for p in patches]
        self._painted: OrderedDict[int, str] = OrderedDict()
        self.version = 0

    @property
    def known(self) -> bool:
        return bool(self.patches)

    def terrain_at(self, x_m: float) -> str | None:
        if self.patches:
            i = bisect.bisect_right(self._starts, x_m) - 1
            return self.patches[min(max(i, 0), len(self.patches) - 1)][0]
        return self._painted.get(math.floor(x_m / TILE_M))

    def paint(self, x_m: float, terrain: str | None) -> None:
        """Record ``terrain`` under ``x_m`` (no-op with a course, or for None)."""
        if self.patches or terrain is None or not math.isfinite(x_m):
            return
        i = math.floor(x_m / TILE_M)
        if self._painted.get(i) != terrain:
            self._painted[i] = terrain
            self.version += 1
        self._painted.move_to_end(i)
        while len(self._painted) > PAINTED_MAX_TILES:
            self._painted.popitem(last=False)

    def clear(self) -> None:
        self._painted.clear()
        self.version += 1

    def water_spans(self, lo_m: float, hi_m: float) -> list[tuple[float, float]]:
        """The water (surf or water) stretches within [lo, hi], merged where they touch."""
        spans: list[tuple[float, float]] = []
        if self.patches:
            n = len(self.patches)
            for i, (terrain, x0, x1) in enumerate(self.patches):
                if terrain in WATER_TERRAINS:  # the end patches continue past the course
                    spans.append((-math.inf if i == 0 else x0, math.inf if i == n - 1 else x1))
        else:
            i0, i1 = math.floor(lo_m / TILE_M), math.floor(hi_m / TILE_M)
            for i in range(i0, i1 + 1):
                if self._painted.get(i) in WATER_TERRAINS:
                    spans.append((i * TILE_M, (i + 1) * TILE_M))
        merged: list[tuple[float, float]] = []
        for a, b in spans:
            a, b = max(a, lo_m), min(b, hi_m)
            if b - a <= 1e-6:
                continue
            if merged and a <= merged[-1][1] + 1e-6:
                merged[-1] = (merged[-1][0], max(b, merged[-1][1]))
            else:
                merged.append((a, b))
        return merged


def _unit_box() -> geo.Mesh:
    return geo.box_mesh((1.0, 1.0, 1.0))


class Ground:
    """The ground under and around the robot: ``GROUND_TILES`` boxes in one batched mesh."""

    def __init__(self, scene: Any, ground: GroundMap) -> None:
        self.map = ground
        self._shown: tuple[int, int] | None = None
        n = GROUND_TILES
        v, f = _unit_box()
        self.handle = scene.add_batched_meshes_simple(
            "/world/ground/tiles", v, f,
            batched_wxyzs=np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (n, 1)),
            batched_positions=np.zeros((n, 3), np.float32),
            batched_scales=np.zeros((n, 3), np.float32),
            batched_colors=np.zeros((n, 3), np.uint8), lod="off",
            cast_shadow=False, receive_shadow=False, flat_shading=True)
        self.first_tile = 0
        self.terrains: list[str | None] = [None] * n

    def update(self, x_m: float) -> bool:
        """Slide the window to the robot at world ``x_m`` (m); True if anything was sent."""
        if not math.isfinite(x_m):
            return False
        first = math.floor(x_m / TILE_M) - int(round(GROUND_BEHIND_M / TILE_M))
        key = (first, self.map.version)
        if key == self._shown:
            return False
        self._shown = key
        self.first_tile = first
        xs = (first + np.arange(GROUND_TILES) + 0.5) * TILE_M
        self.terrains = [self.map.terrain_at(float(x)) for x in xs]
        tops = np.array([ground_top_m(t) for t in self.terrains])
        pos = np.stack([xs, np.zeros_like(xs), (tops + GROUND_FLOOR_Z_M) / 2], axis=1)
        scales = np.stack([np.full_like(xs, TILE_M), np.full_like(xs, GROUND_WIDTH_M),
                           tops - GROUND_FLOOR_Z_M], axis=1)
        colors = np.array([geo.terrain_color(t) for t in self.terrains], dtype=np.uint8)
        self.handle.batched_positions = pos.astype(np.float32)
        self.handle.batched_scales = scales.astype(np.float32)
        self.handle.batched_colors = colors
        return True


class Water:
    """The sea surface over the water in the ground window (sea level z = 0).

    One mesh of ``WATER_NX`` x 2 vertices re-laid over the nearest water stretch in view;
    hidden when there is none. The wave under the robot is at its heave (the phase is chosen
    so, and rises or falls with it); on land the sea keeps a gentle swell of its own.
    """

    def __init__(self, scene: Any, ground: GroundMap) -> None:
        self.map = ground
        v, f = geo.grid_mesh(0.0, 1.0, GROUND_WIDTH_M, nx=WATER_NX)
        self.handle = scene.add_mesh_simple(
            "/world/water/surface", v, f, color=WATER_COLOR, opacity=0.5, side="double",
            cast_shadow=False, receive_shadow=False, visible=False)
        self._visible = False
        self._amp_m = IDLE_WAVE_AMPLITUDE_M
        self._last_heave = 0.0
        self.span: tuple[float, float] | None = None

    def _phase(self, x: float, heave_m: float) -> float:
        """Phase (rad) that puts the surface at ``heave_m`` (m) at ``x`` (m)."""
        self._amp_m = max(0.05, 0.999 * self._amp_m, abs(heave_m))
        s = float(np.clip(heave_m / self._amp_m, -1.0, 1.0))
        base = math.asin(s) if heave_m >= self._last_heave else math.pi - math.asin(s)
        self._last_heave = heave_m
        return base - 2 * math.pi / WAVE_LENGTH_M * x

    def update(self, x_m: float, heave_m: float, *, in_water: bool, t_s: float) -> None:
        """Lay the surface near the robot at world ``x_m`` (m) with heave ``heave_m`` (m)."""
        spans = self.map.water_spans(x_m - GROUND_BEHIND_M, x_m + GROUND_AHEAD_M)
        if not spans:
            if self._visible:
                self.handle.visible = self._visible = False
            self.span = None
            return
        # The stretch the robot is in, else the nearest one.
        self.span = min(spans, key=lambda s: 0.0 if s[0] <= x_m <= s[1]
                        else min(abs(s[0] - x_m), abs(s[1] - x_m)))
        if in_water:
            phase = self._phase(x_m, heave_m)
            amp = self._amp_m
        else:
            amp = IDLE_WAVE_AMPLITUDE_M
            phase = 2 * math.pi * t_s / IDLE_WAVE_PERIOD_S
        xs = np.linspace(self.span[0], self.span[1], WATER_NX).repeat(2)
        v = np.array(self.handle.vertices, dtype=np.float32)
        v[:, 0] = xs
        v[:, 2] = geo.wave_surface(xs, level_m=0.0, amplitude_m=amp, phase_rad=phase,
                                   wavelength_m=WAVE_LENGTH_M)
        self.handle.vertices = v
        if not self._visible:
            self.handle.visible = self._visible = True


def sky_image(height: int = 64) -> np.ndarray:
    """A vertical sky gradient ``(height, 2, 3) uint8``: dark at the top, haze at the horizon."""
    t = np.linspace(0.0, 1.0, height)[:, None] ** 1.5
    col = (1 - t) * np.array(SKY_TOP) + t * np.array(SKY_HORIZON)
    return np.repeat(col[:, None, :], 2, axis=1).astype(np.uint8)


def add_backdrop(server: viser.ViserServer) -> Any:
    """The sky (background image), the lights and the grid (just above the land).

    Shadows are off: in software rendering (a laptop without a GPU driver, the tests'
    headless Chromium) the shadow pass costs more than the rest of the frame.
    """
    server.scene.set_background_image(sky_image(), format="png")
    # Lights of our own instead of viser's image-based "warehouse" environment: that loads
    # (and, rendered in software, processes) an HDR image after the page opens, and the
    # scene sat dim for a minute or more until it had; a sky/ground hemisphere and a sun
    # light it the same from the first frame.
    server.scene.configure_environment_map(hdri=None)
    server.scene.configure_default_lights(enabled=False, cast_shadow=False)
    server.scene.add_light_hemisphere("/lights/sky", sky_color=(200, 220, 255),
                                      ground_color=(110, 100, 90), intensity=2.2)
    server.scene.add_light_directional("/lights/sun", intensity=2.4, cast_shadow=False,
                                       wxyz=_SUN_WXYZ)
    return server.scene.add_grid(
        "/world/grid", plane="xy", width=GROUND_WIDTH_M, height=GROUND_WIDTH_M,
        cell_size=1.0, section_size=5.0,
        cell_color=(90, 90, 90), section_color=(50, 50, 50), cell_thickness=0.8,
        section_thickness=1.4, position=(0.0, 0.0, 0.004), shadow_opacity=0.0)


def grid_origin(x_m: float) -> tuple[float, float, float]:
    """Where the grid goes for the robot at world ``x_m``: under it, snapped to whole
    ``GRID_SNAP_M`` so its lines stay put on the ground as it moves."""
    return (GRID_SNAP_M * round(x_m / GRID_SNAP_M), 0.0, 0.004)
