"""The viser 3D view: the hexapod walking the course, as a runtime sink.

``ViserScene`` keeps the latest pose, leg angles, terrain and gait from the messages it is
handed (``handle`` only copies numbers, so the loop never waits on it) and a thread of its own
pushes them to viser at ``update_rate_hz(clients)``: 50 Hz for a few browsers, less as more
connect, so the bandwidth stays bounded. All handles are created once and mutated in place;
one tick's changes go out together inside ``server.atomic()``. What is drawn is
``backend.viz.viser_world`` (ground, water, grid, sky) and ``backend.viz.viser_trail`` (the
gait trail, switch posts, estimate band); this module keeps it up to date, and the heavier
parts are rate-limited (ground on crossing a tile, waves 10 Hz, trail 2 Hz, cameras 20 Hz).

Scene tree (x forward along the course axis, z up, sea level z = 0)::

    /world/grid            infinite grid just above the land; a sky gradient behind it all
    /world/ground/tiles    the ground window around the robot (``viser_world.Ground``)
    /world/water/surface   the sea over the water in view, with its waves
    /world/trail/...       path coloured by gait, gait-switch posts, estimate band
    /world/robot           body pose (x, y, yaw, height); body box, legs, labels below it

The simulator's ``x_m`` is distance travelled; the world position comes from the course
(``Course.position_at``: a course that turns comes back over the same ground). The body
stands on its lowest foot (``hexapod_geometry.body_clearance_m``) on land and in the surf,
and floats at the waves' height in deep water. "Follow robot" (on by default) moves each
browser's camera with the robot, keeping the user's own angle and zoom: the look-at point
is pinned to the robot, the camera translated with it.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
from pydantic import BaseModel

from backend.core.settings import Settings
from backend.sim.courses import get_course
from backend.viz import hexapod_geometry as geo
from backend.viz.viser_trail import TRAIL_STEP_M, PathTrail
from backend.viz.viser_world import (
    Ground,
    GroundMap,
    Water,
    add_backdrop,
    default_depth,
    grid_origin,
    ground_top_m,
)
from pipeline.adapt import WATER_TERRAINS

log = logging.getLogger(__name__)

MAX_RATE_HZ = 50.0
MIN_RATE_HZ = 5.0
FULL_RATE_CLIENTS = 3
IDLE_RATE_HZ = 2.0  # nobody watching: keep the scene state fresh for the next browser
WATER_RATE_HZ = 10.0  # the wave mesh is a few kB: not at the full pose rate
CAMERA_RATE_HZ = 20.0
# Where a browser's camera starts, relative to the robot: behind, to its left, above.
CAMERA_OFFSET_M = (-2.6, 1.9, 1.35)
CAMERA_AIM_M = (0.35, 0.0, 0.0)  # look a little ahead of the body
FLOAT_SUBMERGED = 0.35  # share of the body under the surface when it floats


def update_rate_hz(n_clients: int) -> float:
    """Scene update rate for ``n_clients`` browsers, Hz.

    Full 50 Hz up to ``FULL_RATE_CLIENTS``; beyond that the total message rate stays constant
    (50 * 3 / n) down to a floor of 5 Hz, so the view degrades smoothly instead of stalling.
    """
    if n_clients <= 0:
        return IDLE_RATE_HZ
    if n_clients <= FULL_RATE_CLIENTS:
        return MAX_RATE_HZ
    return max(MIN_RATE_HZ, MAX_RATE_HZ * FULL_RATE_CLIENTS / n_clients)


@dataclass
class _Latest:
    """The newest values from the messages, copied in by ``handle``."""

    t_ns: int = 0
    leg_angle_rad: tuple[float, ...] = (0.0,) * 6
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0
    heave_m: float = 0.0
    depth_m: float = 0.0
    truth_terrain: str | None = None
    has_truth: bool = False
    distance_m: float = 0.0
    estimate: str | None = None
    confidence: float | None = None
    gait: str = "?"
    mode: str = "walk"
    control: str = "auto"
    version: int = 0
    run: int = 0


class ViserScene:
    """A runtime sink that renders the robot in viser.

    Parameters
    ----------
    settings : Settings
        ``host`` and ``viser_port`` (0 picks a free port), ``leg_type``.
    course : object, optional
        A course with ``patches`` (each ``terrain`` and ``length_m``, laid end to end from
        x = 0) and optionally ``turn_at_m`` and ``position_at``; without one the ground is
        painted along the path as the robot goes.
    leg_type : {"rhex", "ninja"}, optional
        Overrides ``settings.leg_type``.
    """

    name = "viser"

    def __init__(self, settings: Settings, *, course: Any = None,
                 leg_type: str | None = None) -> None:
        self._settings = settings
        self._leg_type = leg_type or settings.leg_type
        # leg_mesh validates the leg type, with a clear error.
        self._clearance = geo.clearance_table(geo.leg_mesh(self._leg_type)[0])
        self._course = course
        self._patches = (geo.patch_extents(course.patches,
                                           turn_at_m=getattr(course, "turn_at_m", None))
                         if course is not None else [])
        self._lock = threading.Lock()
        self._render_lock = threading.Lock()
        self._latest = _Latest()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._server: viser.ViserServer | None = None
        self._h: dict[str, Any] = {}
        self._map = GroundMap(self._patches)
        self._ground: Ground | None = None
        self._water: Water | None = None
        self._path: PathTrail | None = None
        self._shown: dict[str, Any] = {}
        self._run_shown = 0
        self._next_water = 0.0
        self._next_camera = 0.0
        self._cameras: dict[int, bool] = {}  # client id -> camera placed (the first time)
        self.robot_position: tuple[float, float, float] = (0.0, 0.0, geo.RIDE_HEIGHT_M)
        self._yaw = 0.0
        self.ticks = 0
        self.errors = 0
        self.url: str | None = None

    # -- lifecycle -------------------------------------------------------------------------

    def start(self, *, run_thread: bool = True) -> int:
        """Start the viser server on ``settings.host`` and the update thread; returns the port.

        ``run_thread=False`` leaves updates to explicit ``render_once`` calls (tests).
        """
        if self._server is not None:
            return self._server.get_port()
        server = viser.ViserServer(host=self._settings.host, port=self._settings.viser_port,
                                   label="gaitwise", verbose=False)
        # The share button would ask a public host for a tunnel: never on a field robot.
        server.gui.configure_theme(show_share_button=False, control_width="small",
                                   dark_mode=True)
        # A small floating panel keeps the scene visible when embedded in the console.
        server.gui.main_panel.float(x=-10, y=10, width=210)
        self._server = server
        self._h = self._build(server)
        port = server.get_port()
        self.url = f"http://{self._settings.host}:{port}"
        if run_thread:
            self._thread = threading.Thread(target=self._run, name="viser-scene", daemon=True)
            self._thread.start()
        return port

    def _build(self, server: viser.ViserServer) -> dict[str, Any]:
        """Add every node once (then only mutated); the handles by key."""
        scene = server.scene
        x0 = self._world_xy(0.0)[0]
        server.initial_camera.position = tuple(
            np.add((x0, 0.0, geo.RIDE_HEIGHT_M), CAMERA_OFFSET_M))
        server.initial_camera.look_at = (x0 + CAMERA_AIM_M[0], 0.0, geo.RIDE_HEIGHT_M)
        h: dict[str, Any] = {"world": scene.add_frame("/world", show_axes=False)}
        h["grid"] = add_backdrop(server)
        self._ground = Ground(scene, self._map)
        self._water = Water(scene, self._map)
        self._path = PathTrail(scene)
        self._ground.update(x0)
        h["robot"] = scene.add_frame("/world/robot", show_axes=False,
                                     position=(x0, 0.0, geo.RIDE_HEIGHT_M))
        scene.add_box("/world/robot/body", color=(230, 180, 40), dimensions=geo.BODY_SIZE_M)
        # A dark stripe on the front face shows which way the robot faces.
        scene.add_box("/world/robot/front", color=(40, 40, 40),
                      dimensions=(0.01, geo.BODY_SIZE_M[1] * 0.8, geo.BODY_SIZE_M[2] * 0.5),
                      position=(geo.BODY_SIZE_M[0] / 2 + 0.005, 0.0, 0.0))
        verts, faces = geo.leg_mesh(self._leg_type)
        for i, hip in enumerate(geo.hip_positions()):
            h[f"leg_{i}"] = scene.add_frame(f"/world/robot/leg_{i}", show_axes=False,
                                            position=tuple(hip))
            scene.add_mesh_simple(f"/world/robot/leg_{i}/shape", verts, faces,
                                  color=(50, 50, 55), side="double")
        h["label_terrain"] = scene.add_label("/world/robot/label_terrain", "terrain: ?",
                                             position=(0.0, 0.0, 0.45),
                                             anchor="bottom-center")
        h["label_gait"] = scene.add_label("/world/robot/label_gait", "gait: ?",
                                          position=(0.0, 0.0, 0.33), anchor="bottom-center")
        h["follow"] = server.gui.add_checkbox("Follow robot", initial_value=True)
        reset = server.gui.add_button("Reset view")

        @reset.on_click
        def _(event: Any) -> None:
            if event.client is not None:
                self._cameras.pop(event.client.client_id, None)  # placed afresh next tick

        h["legend"] = server.gui.add_markdown(
            "Trail colour = gait; posts mark gait switches. Ground = terrain "
            + ("(course truth)" if self._map.known else "(as walked)")
            + "; the strip on the robot's left = the pipeline's estimate.")
        h["rate"] = server.gui.add_markdown("")
        return h

    @property
    def port(self) -> int | None:
        """The port viser listens on, or None before ``start``."""
        return None if self._server is None else self._server.get_port()

    @property
    def server(self) -> viser.ViserServer | None:
        return self._server

    def close(self) -> None:
        """Stop the update thread and the viser server (safe to call twice, or unstarted)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._server is not None:
            self._server.stop()
            self._server = None

    def __enter__(self) -> ViserScene:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- sink ------------------------------------------------------------------------------

    def handle(self, topic: str, msg: BaseModel, t_ns: int) -> None:
        """Copy what the view needs from one message (cheap: no viser calls here)."""
        d = self._latest
        with self._lock:
            if topic == "/robot/sensors":
                d.leg_angle_rad = tuple(msg.leg_angle_rad)  # type: ignore[attr-defined]
                d.gait = msg.gait  # type: ignore[attr-defined]
            elif topic == "/robot/truth":
                d.x_m, d.y_m = msg.x_m, msg.y_m  # type: ignore[attr-defined]
                d.yaw_rad = msg.yaw_rad  # type: ignore[attr-defined]
                d.heave_m, d.depth_m = msg.heave_m, msg.depth_m  # type: ignore[attr-defined]
                d.truth_terrain = msg.terrain  # type: ignore[attr-defined]
                d.has_truth = True
            elif topic == "/pipeline/terrain":
                d.estimate = msg.terrain  # type: ignore[attr-defined]
                d.confidence = msg.confidence  # type: ignore[attr-defined]
            elif topic == "state":
                d.gait, d.mode = msg.gait, msg.mode  # type: ignore[attr-defined]
                d.control = msg.control  # type: ignore[attr-defined]
                d.distance_m = msg.distance_m  # type: ignore[attr-defined]
                if msg.terrain is not None:  # type: ignore[attr-defined]
                    d.estimate = msg.terrain  # type: ignore[attr-defined]
                    d.confidence = msg.terrain_confidence  # type: ignore[attr-defined]
                if not d.has_truth and msg.heave_m is not None:  # type: ignore[attr-defined]
                    d.heave_m = msg.heave_m  # type: ignore[attr-defined]
            else:
                return
            if int(t_ns) < d.t_ns - 1_000_000_000:
                # Time jumped back (a replay loaded or seeked): the old trail is stale.
                d.run += 1
                d.t_ns = int(t_ns)
            d.t_ns = max(d.t_ns, int(t_ns))
            d.version += 1

    # -- scene -----------------------------------------------------------------------------

    def _set(self, key: str, handle: Any, attr: str, value: Any) -> None:
        """Assign a handle property only when it changed (each assignment is a message)."""
        if self._shown.get(key) != value:
            setattr(handle, attr, value)
            self._shown[key] = value

    def render_once(self) -> None:
        """Push the latest state to viser now (the update thread calls this each tick)."""
        server = self._server
        if server is None:
            raise RuntimeError("ViserScene.render_once needs start() first")
        with self._render_lock:
            self._render(server)
        self.ticks += 1

    def _world_xy(self, x_m: float) -> tuple[float, float]:
        """World (x, y) of distance ``x_m`` along the course (folded back after a turn)."""
        position_at = getattr(self._course, "position_at", None)
        if position_at is None or not math.isfinite(x_m):
            return x_m, 0.0
        return float(position_at(x_m)), 0.0

    def _render(self, server: viser.ViserServer) -> None:
        with self._lock:
            d = _Latest(**{k: getattr(self._latest, k) for k in _Latest.__dataclass_fields__})
        assert self._ground is not None and self._water is not None and self._path is not None
        h = self._h
        now = time.monotonic()
        if d.has_truth:
            x, y = self._world_xy(d.x_m)
            y += d.y_m
            yaw = d.yaw_rad
        else:
            x, y, yaw = d.distance_m, 0.0, 0.0
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw)):
            return  # a bad message: keep the last good picture
        underfoot = d.truth_terrain if d.has_truth else d.estimate
        terrain_here = underfoot if underfoot is not None else self._map.terrain_at(x)
        ground_z = ground_top_m(terrain_here)
        heave = d.heave_m if math.isfinite(d.heave_m) else 0.0
        if terrain_here == "water" and default_depth("water") > geo.RIDE_HEIGHT_M:
            # Deep water: it floats, heaving with the waves; the legs paddle free.
            z = heave + geo.BODY_SIZE_M[2] * (0.5 - FLOAT_SUBMERGED)
        else:
            # On land and in the surf it stands on its lowest foot: the legs meet the ground.
            # A surf crest lifts it off the bottom (the simulator's heave is the body's);
            # in a trough it stands, so the legs never sink into the seabed.
            lift = max(0.0, heave) if terrain_here in WATER_TERRAINS else 0.0
            z = ground_z + geo.body_clearance_m(self._clearance, d.leg_angle_rad) + lift
        self.robot_position = (x, y, z)
        self._yaw = yaw
        with server.atomic():
            if d.run != self._run_shown:
                self._run_shown = d.run
                self._path.clear()
                self._map.clear()
            self._map.paint(x, underfoot)
            h["robot"].position = (x, y, z)
            h["robot"].wxyz = geo.quat_about_z(yaw)
            for i, a in enumerate(d.leg_angle_rad):
                h[f"leg_{i}"].wxyz = geo.quat_about_y(a)
            conf = "" if d.confidence is None else f" {100 * d.confidence:.0f}%"
            truth = f" (truth {d.truth_terrain})" if d.truth_terrain else ""
            self._set("lt", h["label_terrain"], "text",
                      f"terrain: {d.estimate or '?'}{conf}{truth}")
            self._set("lg", h["label_gait"], "text", f"gait: {d.gait} · {d.mode} · {d.control}")
            self._ground.update(x)
            self._set("grid", h["grid"], "position", grid_origin(x))
            self._path.update(x, y, ground_z, yaw_rad=yaw, gait=d.gait if d.gait != "?" else None,
                              estimate=d.estimate, t_s=now)
            if now >= self._next_water:
                self._next_water = now + 1.0 / WATER_RATE_HZ
                self._water.update(x, heave, in_water=terrain_here in WATER_TERRAINS,
                                   t_s=d.t_ns / 1e9)
            self._follow(server, now)

    def follow_cameras(self) -> None:
        """Move the browsers' cameras with the robot now (the update thread calls this each
        tick, new messages or not, so a browser that just connected is placed at once)."""
        server = self._server
        if server is None:
            raise RuntimeError("ViserScene.follow_cameras needs start() first")
        with self._render_lock, server.atomic():
            self._follow(server, time.monotonic())

    def _follow(self, server: viser.ViserServer, now: float) -> None:
        """Keep each browser's camera on the robot (its own angle and zoom kept), at most
        ``CAMERA_RATE_HZ``."""
        if now < self._next_camera:
            return
        self._next_camera = now + 1.0 / CAMERA_RATE_HZ
        follow = bool(self._h["follow"].value)
        robot = self.robot_position
        target = np.asarray(robot, dtype=np.float64) + CAMERA_AIM_M
        clients = server.get_clients()
        for cid in [c for c in self._cameras if c not in clients]:
            del self._cameras[cid]  # gone
        for cid, client in clients.items():
            cam = client.camera
            if cam.update_timestamp == 0.0:
                continue  # no camera message from this browser yet: nothing to move
            if not self._cameras.get(cid):
                # Behind the robot as it faces now (after a turn, from the other side).
                c, s_ = math.cos(self._yaw), math.sin(self._yaw)
                ox, oy, oz = CAMERA_OFFSET_M
                cam.position = tuple(np.asarray(robot) + (c * ox - s_ * oy, s_ * ox + c * oy, oz))
                cam.look_at = tuple(target)
                self._cameras[cid] = True
                continue
            if not follow:
                continue
            delta = target - np.asarray(cam.look_at, dtype=np.float64)
            if float(np.linalg.norm(delta)) > 0.005:
                # Setting the position moves the look-at point with it (viser 1.1).
                cam.position = tuple(np.asarray(cam.position, dtype=np.float64) + delta)

    # -- thread ----------------------------------------------------------------------------

    def _run(self) -> None:
        last_version = -1
        next_t = time.monotonic()
        while not self._stop.is_set():
            server = self._server
            if server is None:
                return
            n = len(server.get_clients())
            rate = update_rate_hz(n)
            try:
                if self._latest.version != last_version:
                    last_version = self._latest.version
                    self.render_once()
                else:
                    self.follow_cameras()
                self._set("rate", self._h["rate"], "content",
                          f"{n} viewer(s) · {rate:.0f} Hz updates")
            except Exception:  # a rendering bug must not kill the view's thread silently
                self.errors += 1
                if self.errors <= 3 or self.errors % 500 == 0:  # not 50 tracebacks a second
                    log.exception("viser scene update failed (%d so far)", self.errors)
            next_t = max(next_t + 1.0 / rate, time.monotonic())
            self._stop.wait(max(0.0, next_t - time.monotonic()))


def _load_course(name: str | None, seed: int = 0) -> Any:
    """The simulator course of that name, or None (real or imported runs, unknown names)."""
    if not name:
        return None

    try:
        return get_course(name, seed=seed)
    except ValueError:
        log.warning("viser: unknown course %r; painting the ground from the path", name)
        return None


def make_sink(settings: Settings, *, runtime_info: Any) -> ViserScene | None:
    """Factory used by ``backend/api/app.py``: a started ``ViserScene``, or None if disabled.

    The course comes from ``runtime_info.course`` (the simulator's, or the one a recording
    names in its metadata); without one the ground is painted along the path.
    """
    if not settings.viser:
        return None
    course = _load_course(getattr(runtime_info, "course", None),
                          int(getattr(runtime_info, "seed", 0) or 0))
    leg_type = getattr(runtime_info, "leg_type", None) or settings.leg_type
    scene = ViserScene(settings, course=course, leg_type=leg_type)
    scene.start()
    return scene


# TRAIL_STEP_M lives with the trail (viser_trail); re-exported because callers import it here.
__all__ = ["ViserScene", "make_sink", "update_rate_hz", "TRAIL_STEP_M"]
