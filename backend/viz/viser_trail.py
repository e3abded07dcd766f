"""The path walked, for the viser view: a gait-coloured trail with gait-switch markers, and
the pipeline's terrain estimate as a band beside it.

Both keep a fixed number of points in ring buffers held by a fixed set of nodes (one line
segments node, one batched mesh for the band, ``MARKERS`` posts and labels), so a long run
never adds a node: viser keeps every scene message a late client needs, and a removed node
leaves its remove message there for good. Points are taken every ``TRAIL_STEP_M`` of travel;
what goes to the browser is sent at most every ``FLUSH_S`` seconds (the ring is resent
whole, a few kB).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from backend.viz import hexapod_geometry as geo

TRAIL_STEP_M = 0.25
TRAIL_POINTS = 240  # 60 m of path
MAX_POINTS_PER_TICK = 40  # a longer jump (a seek, a lap restart) starts a new piece
FLUSH_S = 0.5
TRAIL_LIFT_M = 0.02  # over the ground, so it is not hidden in it
TRAIL_SIDE_M = 0.08  # to the robot's right: the way back does not cover the way out
BAND_SIDE_M = 0.55  # the estimate band runs along the robot's left
BAND_WIDTH_M = 0.22
MARKERS = 12
MARKER_HEIGHT_M = 0.6

_POINT = tuple[float, float, float, float]  # x, y, ground z, yaw


class PathTrail:
    """Ring buffers of the path: (point, gait, estimate) every ``TRAIL_STEP_M``."""

    def __init__(self, scene: Any) -> None:
        n = TRAIL_POINTS
        self.points: deque[tuple[_POINT, str | None, str | None, bool]] = deque(maxlen=n)
        self._last: tuple[float, float] | None = None
        self._last_gait: str | None = None
        self._dirty = False
        self._last_flush = -math.inf
        self.switches: deque[int] = deque()  # marker slots, oldest first
        self._next_marker = 0
        self.lines = scene.add_line_segments(
            "/world/trail/line", np.zeros((n - 1, 2, 3), np.float32),
            np.zeros((n - 1, 2, 3), np.uint8), thickness=0.05)
        v, f = geo.box_mesh((1.0, 1.0, 1.0))
        self.band = scene.add_batched_meshes_simple(
            "/world/trail/band", v, f,
            batched_wxyzs=np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (n, 1)),
            batched_positions=np.zeros((n, 3), np.float32),
            batched_scales=np.zeros((n, 3), np.float32),
            batched_colors=np.zeros((n, 3), np.uint8), lod="off", cast_shadow=False)
        pv, pf = geo.box_mesh((0.04, 0.04, MARKER_HEIGHT_M), (0.0, 0.0, MARKER_HEIGHT_M / 2))
        self.posts = scene.add_batched_meshes_simple(
            "/world/trail/switches", pv, pf,
            batched_wxyzs=np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (MARKERS, 1)),
            batched_positions=np.zeros((MARKERS, 3), np.float32),
            batched_scales=np.zeros((MARKERS, 3), np.float32),
            batched_colors=np.zeros((MARKERS, 3), np.uint8), lod="off", cast_shadow=False)
        self._post_pos = np.zeros((MARKERS, 3), np.float32)
        self._post_scale = np.zeros((MARKERS, 3), np.float32)
        self._post_color = np.zeros((MARKERS, 3), np.uint8)
        self.labels = [scene.add_label(f"/world/trail/switch_{i}", "", visible=False,
                                       font_screen_scale=0.7, anchor="bottom-center")
                       for i in range(MARKERS)]
        self.marker_text: list[str] = [""] * MARKERS

    def clear(self) -> None:
        """Forget the path (a new run): the nodes stay, emptied."""
        self.points.clear()
        self._last = None
        self._last_gait = None
        self._post_scale[:] = 0.0
        self.posts.batched_scales = self._post_scale.copy()
        for i, label in enumerate(self.labels):
            if self.marker_text[i]:
                label.visible = False
                self.marker_text[i] = ""
        self._dirty = True

    def update(self, x: float, y: float, ground_z: float, *, yaw_rad: float,
               gait: str | None, estimate: str | None, t_s: float) -> None:
        """Take the robot at world (x, y) (m) on ground at ``ground_z`` (m); flush if due."""
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(ground_z)):
            return
        if gait != self._last_gait and self._last_gait is not None and gait is not None:
            self._mark_switch(x, y, ground_z, self._last_gait, gait)
        if gait is not None:
            self._last_gait = gait
        if self._last is None:
            new = [(x, y, False)]
        else:
            lx, ly = self._last
            dist = math.hypot(x - lx, y - ly)
            if dist < TRAIL_STEP_M:
                new = []
            elif dist > TRAIL_STEP_M * MAX_POINTS_PER_TICK:
                new = [(x, y, False)]  # a jump: do not draw a line across it
            else:
                n = int(dist // TRAIL_STEP_M)
                new = [(lx + (x - lx) * k * TRAIL_STEP_M / dist,
                        ly + (y - ly) * k * TRAIL_STEP_M / dist, True) for k in range(1, n + 1)]
        for px, py, joined in new:
            self.points.append(((px, py, ground_z, yaw_rad), gait, estimate, joined))
            self._last = (px, py)
            self._dirty = True
        if self._dirty and t_s - self._last_flush >= FLUSH_S:
            self.flush(t_s)

    def _mark_switch(self, x: float, y: float, z: float, old: str, new: str) -> None:
        i = self._next_marker
        self._next_marker = (i + 1) % MARKERS
        self._post_pos[i] = (x, y, z)
        self._post_scale[i] = (1.0, 1.0, 1.0)
        self._post_color[i] = geo.gait_color(new)
        self.posts.batched_positions = self._post_pos.copy()
        self.posts.batched_scales = self._post_scale.copy()
        self.posts.batched_colors = self._post_color.copy()
        label = self.labels[i]
        label.position = (x, y, z + MARKER_HEIGHT_M + 0.02)
        text = f"{old} → {new}"
        if self.marker_text[i] != text:
            label.text = text
        if not self.marker_text[i]:
            label.visible = True
        self.marker_text[i] = text

    def _side(self, p: _POINT, offset_m: float) -> tuple[float, float]:
        """A point ``offset_m`` to the left of the path at ``p`` (negative: to the right)."""
        x, y, _, yaw = p
        return x - math.sin(yaw) * offset_m, y + math.cos(yaw) * offset_m

    def flush(self, t_s: float) -> None:
        """Send the rings to the browser (the line and the band, whole)."""
        self._last_flush = t_s
        self._dirty = False
        pts = list(self.points)
        n = TRAIL_POINTS
        seg = np.zeros((n - 1, 2, 3), np.float32)
        seg_col = np.zeros((n - 1, 2, 3), np.uint8)
        for k in range(1, len(pts)):
            (p0, _, _, _), (p1, gait, _, joined) = pts[k - 1], pts[k]
            if not joined:
                continue  # degenerate (zero-length) segment: nothing drawn
            a, b = self._side(p0, -TRAIL_SIDE_M), self._side(p1, -TRAIL_SIDE_M)
            seg[k - 1] = ((a[0], a[1], p0[2] + TRAIL_LIFT_M), (b[0], b[1], p1[2] + TRAIL_LIFT_M))
            seg_col[k - 1] = geo.gait_color(gait)
        self.lines.points = seg
        self.lines.colors = seg_col
        pos = np.zeros((n, 3), np.float32)
        scale = np.zeros((n, 3), np.float32)
        col = np.zeros((n, 3), np.uint8)
        wxyz = np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (n, 1))
        for k, (p, _, estimate, _) in enumerate(pts):
            if estimate is None:
                continue  # no estimate yet: a gap, not a made-up colour
            bx, by = self._side(p, BAND_SIDE_M)
            pos[k] = (bx, by, p[2] + 0.01)
            scale[k] = (TRAIL_STEP_M, BAND_WIDTH_M, 0.02)
            col[k] = geo.terrain_color(estimate)
            wxyz[k] = geo.quat_about_z(p[3])
        self.band.batched_positions = pos
        self.band.batched_wxyzs = wxyz
        self.band.batched_scales = scale
        self.band.batched_colors = col
