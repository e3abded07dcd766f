"""The viser 3D view: the hexapod walking the course, as a runtime sink.

``ViserScene`` keeps the latest pose, leg angles, terrain and gait from the messages it is
handed (``handle`` only copies numbers, so the loop never waits on it) and a thread of its own
pushes them to viser at ``update_rate_hz(clients)``: 50 Hz for a few browsers, less as more
connect, so the bandwidth stays bounded. All handles are created once and mutated in place;
one tick's changes go out together inside ``server.atomic()``. What is drawn (scene, trail,
waves) is ``backend.viz.viser_world``; this module keeps it up to date.

Scene tree (x forward along the course, z up)::

    /world                 shifted by -robot x/y when "follow robot" is on
    /world/ground/patch_i  course patches coloured by true terrain (when the course is known)
    /world/ground/trail_i  tiles along the path: truth if known, else the estimate
    /world/belief/tile_i   narrow strip along the path coloured by the terrain estimate
    /world/water/surface_i wave surface over surf and water (sea level z = 0, the seabed
                           of a water patch lies at -depth)
    /world/robot           body pose (x, y, yaw, heave); body box, legs, labels below it
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

import viser
from pydantic import BaseModel

from backend.core.settings import Settings
from backend.sim.courses import get_course
from backend.viz import hexapod_geometry as geo
from backend.viz.viser_world import TRAIL_STEP_M, Trail, Waves, build_scene, default_depth
from pipeline.adapt import WATER_TERRAINS

log = logging.getLogger(__name__)

MAX_RATE_HZ = 50.0
MIN_RATE_HZ = 5.0
FULL_RATE_CLIENTS = 3
IDLE_RATE_HZ = 2.0  # nobody watching: keep the scene state fresh for the next browser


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
        x = 0); without one the ground is painted along the path as the robot goes.
    leg_type : {"rhex", "ninja"}, optional
        Overrides ``settings.leg_type``.
    """

    name = "viser"

    def __init__(self, settings: Settings, *, course: Any = None,
                 leg_type: str | None = None) -> None:
        self._settings = settings
        self._leg_type = leg_type or settings.leg_type
        geo.leg_mesh(self._leg_type)  # validate early, with the clear error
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
        self._trail = Trail(paint_ground=not self._patches)
        self._waves: Waves | None = None
        self._shown: dict[str, Any] = {}
        self._run_shown = 0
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
        self._h = build_scene(server, self._patches, self._leg_type)
        self._waves = Waves(self._patches, self._h)
        port = server.get_port()
        self.url = f"http://{self._settings.host}:{port}"
        if run_thread:
            self._thread = threading.Thread(target=self._run, name="viser-scene", daemon=True)
            self._thread.start()
        return port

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

    def _render(self, server: viser.ViserServer) -> None:
        with self._lock:
            d = _Latest(**{k: getattr(self._latest, k) for k in _Latest.__dataclass_fields__})
        h = self._h
        x = d.x_m if d.has_truth else d.distance_m
        y = d.y_m if d.has_truth else 0.0
        terrain_here = self._terrain_at(x, d)
        depth = self._depth_here(x, d) if terrain_here in WATER_TERRAINS else 0.0
        # Sea level is z = 0: under water the ground lies at -depth.
        z = -depth + geo.body_height_m(terrain=terrain_here, depth_m=depth, heave_m=d.heave_m)
        with server.atomic():
            if d.run != self._run_shown:
                self._run_shown = d.run
                self._trail.clear()
            h["robot"].position = (x, y, z)
            h["robot"].wxyz = geo.quat_about_z(d.yaw_rad)
            for i, a in enumerate(d.leg_angle_rad):
                h[f"leg_{i}"].wxyz = geo.quat_about_y(a)
            follow = bool(h["follow"].value)
            self._set("world", h["world"], "position", (-x, -y, 0.0) if follow else (0, 0, 0))
            conf = "" if d.confidence is None else f" {100 * d.confidence:.0f}%"
            truth = f" (truth {d.truth_terrain})" if d.truth_terrain else ""
            self._set("lt", h["label_terrain"], "text",
                      f"terrain: {d.estimate or '?'}{conf}{truth}")
            self._set("lg", h["label_gait"], "text", f"gait: {d.gait} · {d.mode} · {d.control}")
            self._trail.update(server.scene, x, y, -depth, yaw_rad=d.yaw_rad,
                               estimate=d.estimate,
                               ground=d.truth_terrain if d.has_truth else d.estimate)
            if self._waves is not None:
                self._waves.update(x, d.heave_m, in_water=terrain_here in WATER_TERRAINS)

    def _terrain_at(self, x: float, d: _Latest) -> str | None:
        if d.has_truth:
            return d.truth_terrain
        for terrain, x0, x1 in self._patches:
            if x0 <= x < x1:
                return terrain
        return d.estimate

    def _depth_here(self, x: float, d: _Latest) -> float:
        if d.has_truth and d.depth_m > 0:
            return d.depth_m
        return default_depth(self._terrain_at(x, d))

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


# TRAIL_STEP_M moved to viser_world with the trail; re-exported because callers import it here.
__all__ = ["ViserScene", "make_sink", "update_rate_hz", "TRAIL_STEP_M"]
