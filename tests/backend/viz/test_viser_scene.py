"""The viser sink: binds the configured host, share button off, handles follow the messages."""

from __future__ import annotations

import math
import socket
from typing import Any

import numpy as np
import pytest
import viser

from backend.core.schemas import SensorsMsg, StateMsg, TerrainMsg, TruthMsg
from backend.core.settings import Settings
from backend.live.sinks import RuntimeInfo, Sink
from backend.sim.courses import get_course
from backend.viz import hexapod_geometry as geo
from backend.viz.viser_scene import (
    CAMERA_AIM_M,
    CAMERA_OFFSET_M,
    TRAIL_STEP_M,
    ViserScene,
    make_sink,
    update_rate_hz,
)
from backend.viz.viser_trail import BAND_SIDE_M, MARKERS, TRAIL_POINTS
from backend.viz.viser_world import TILE_M


def _sensors(t_ns: int, angles: list[float], gait: str = "B") -> SensorsMsg:
    return SensorsMsg(t_ns=t_ns, leg_angle_rad=angles, motor_current_a=[0.5] * 6,
                      accel_mps2=[0.0, 0.0, 9.81], gyro_radps=[0.0] * 3, battery_v=24.0,
                      battery_a=2.0, gait=gait)


def _truth(t_ns: int, x: float, *, terrain: str = "grass", yaw: float = 0.0,
           heave: float = 0.0, depth: float = 0.0) -> TruthMsg:
    return TruthMsg(t_ns=t_ns, terrain=terrain, x_m=x, y_m=0.25, yaw_rad=yaw, speed_mps=0.8,
                    depth_m=depth, heave_m=heave)


def _state(t_ns: int, **kw: Any) -> StateMsg:
    base = dict(t_ns=t_ns, source="sim:beach", running=True, stalled=False, gait="B",
                mode="walk", fc_hz=1.703, control="auto")
    base.update(kw)
    return StateMsg(**base)


@pytest.fixture
def scene() -> Any:
    s = ViserScene(Settings(host="127.0.0.1", viser_port=0), course=get_course("beach"))
    s.start(run_thread=False)
    yield s
    s.close()


def test_update_rate_full_for_a_few_clients_then_constant_total() -> None:
    assert update_rate_hz(1) == update_rate_hz(3) == 50.0
    rates = [update_rate_hz(n) for n in range(1, 60)]
    assert all(a >= b for a, b in zip(rates, rates[1:], strict=False))  # smooth, never up
    # Between the full-rate and the floor region, clients x rate (total messages) is constant.
    assert {round(n * update_rate_hz(n), 6) for n in range(3, 31)} == {150.0}
    assert update_rate_hz(1000) == 5.0
    assert 0 < update_rate_hz(0) < 50.0  # nobody watching: idle, but the scene stays fresh


def test_binds_the_configured_host_and_hides_the_share_button(
        monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[dict[str, Any]] = []
    original = viser.GuiApi.configure_theme

    def spy(self: Any, **kw: Any) -> None:
        calls.append(kw)
        original(self, **kw)

    monkeypatch.setattr(viser.GuiApi, "configure_theme", spy)
    s = ViserScene(Settings(host="127.0.0.1", viser_port=0))
    try:
        port = s.start(run_thread=False)
        assert s.url == f"http://127.0.0.1:{port}"
        assert s.server is not None and s.server.get_host() == "127.0.0.1"
        socket.create_connection(("127.0.0.1", port), timeout=2).close()
        assert calls and all(c.get("show_share_button") is False for c in calls)
    finally:
        s.close()
    assert s.server is None
    s.close()  # idempotent


def test_is_a_sink_and_ignores_unknown_topics(scene: ViserScene) -> None:
    assert isinstance(scene, Sink)
    version = scene._latest.version
    scene.handle("/pipeline/packet", _state(0), 0)  # not rendered: nothing changes
    assert scene._latest.version == version


def _nodes(scene: ViserScene) -> int:
    return len(scene.server.scene._handle_from_node_name)  # type: ignore[union-attr]


def _lowest_leg_point_z(scene: ViserScene) -> float:
    """World z of the lowest point of the six leg meshes as posed now (no yaw tilt)."""
    verts = geo.leg_mesh("rhex")[0].astype(np.float64)
    body_z = float(scene._h["robot"].position[2])
    lows = []
    for i, hip in enumerate(geo.hip_positions()):
        w, _, qy, _ = scene._h[f"leg_{i}"].wxyz
        angle = 2 * math.atan2(qy, w)
        lows.append(body_z + hip[2] + geo.rotate_y(verts, angle)[:, 2].min())
    return min(lows)


def test_legs_turn_at_the_measured_angles_and_meet_the_ground(scene: ViserScene) -> None:
    angles = [0.0, 0.5, 1.0, -1.0, 2.0, math.pi]
    scene.handle("/robot/sensors", _sensors(20_000_000, angles), 20_000_000)
    scene.handle("/robot/truth", _truth(20_000_000, 3.0, yaw=0.3), 20_000_000)
    scene.render_once()
    h = scene._h
    for i, a in enumerate(angles):
        np.testing.assert_allclose(h[f"leg_{i}"].wxyz, geo.quat_about_y(a), atol=1e-6)
    np.testing.assert_allclose(h["robot"].position[:2], (3.0, 0.25), atol=1e-6)
    np.testing.assert_allclose(h["robot"].wxyz, geo.quat_about_z(0.3), atol=1e-6)
    # The lowest foot stands on the ground (z = 0 on the beach's concrete), whatever the
    # angles: not floating over it, not sunk into it.
    rng = np.random.default_rng(0)
    for k in range(10):
        t = (k + 2) * 20_000_000
        scene.handle("/robot/sensors", _sensors(t, list(rng.uniform(-3, 3, 6))), t)
        scene.render_once()
        assert _lowest_leg_point_z(scene) == pytest.approx(0.0, abs=2e-3)


def test_the_world_stays_put_and_the_ground_is_under_the_robot(scene: ViserScene) -> None:
    scene.handle("/robot/truth", _truth(0, 9.0, terrain="grass"), 0)
    scene.render_once()
    np.testing.assert_allclose(scene._h["world"].position, (0.0, 0.0, 0.0))
    ground = scene._ground
    assert ground is not None
    i = math.floor(9.0 / TILE_M) - ground.first_tile
    assert ground.terrains[i] == "grass"  # beach: concrete 0-8 m, grass 8-16 m
    pos = np.asarray(ground.handle.batched_positions)
    assert pos[:, 0].min() < 9.0 - 10 and pos[:, 0].max() > 9.0 + 20  # behind and ahead


def test_after_the_turn_and_the_lap_the_robot_walks_on_ground() -> None:
    """surf-drill turns at 23 m and ends at 46 m where it began; the old view put the robot
    at x = distance, past the end of the drawn ground, facing backwards."""
    course = get_course("surf-drill")
    s = ViserScene(Settings(viser_port=0), course=course)
    s.start(run_thread=False)
    try:
        for k, (x, terrain) in enumerate([(20.0, "water"), (44.0, "wet_sand"),
                                          (52.0, "wet_sand")]):
            t = k * 20_000_000
            yaw = float(course.yaw_at(x))
            s.handle("/robot/truth", _truth(t, x, terrain=terrain, yaw=yaw), t)
            s.render_once()
            world_x = float(course.position_at(x))
            assert s.robot_position[0] == pytest.approx(world_x)
            ground = s._ground
            assert ground is not None
            under = ground.terrains[math.floor(world_x / TILE_M) - ground.first_tile]
            assert under == terrain
    finally:
        s.close()


class _FakeCamera:
    """viser's camera contract: setting the position moves the look-at point with it."""

    def __init__(self) -> None:
        self.update_timestamp = 1.0
        self.position = np.array([0.0, -5.0, 3.0])
        self.look_at = np.zeros(3)

    def __setattr__(self, name: str, value: Any) -> None:
        value = np.asarray(value, dtype=np.float64) if name != "update_timestamp" else value
        if name == "position" and "position" in self.__dict__:
            object.__setattr__(self, "look_at", self.look_at + value - self.position)
        object.__setattr__(self, name, value)


class _FakeClient:
    def __init__(self) -> None:
        self.camera = _FakeCamera()


def test_the_camera_follows_the_robot_keeping_the_users_angle(
        scene: ViserScene, monkeypatch: pytest.MonkeyPatch) -> None:
    client = _FakeClient()
    monkeypatch.setattr(scene.server, "get_clients", lambda: {1: client})

    def step(t: int, x: float) -> np.ndarray:
        scene.handle("/robot/truth", _truth(t, x), t)
        scene._next_camera = -math.inf  # past the 20 Hz rate limit
        scene.render_once()
        return np.asarray(scene.robot_position)

    robot = step(0, 2.0)
    cam = client.camera
    np.testing.assert_allclose(cam.look_at, robot + CAMERA_AIM_M, atol=1e-9)
    np.testing.assert_allclose(cam.position, robot + CAMERA_OFFSET_M, atol=1e-9)
    # The user orbits and zooms: the follow keeps that offset and moves it with the robot.
    object.__setattr__(cam, "position", cam.look_at + np.array([1.0, -4.0, 2.0]))
    for k, x in enumerate([2.5, 3.0, 12.0]):  # 12: a seek, far ahead
        robot = step((k + 1) * 20_000_000, x)
        np.testing.assert_allclose(cam.look_at, robot + CAMERA_AIM_M, atol=1e-9)
        np.testing.assert_allclose(cam.position - cam.look_at, (1.0, -4.0, 2.0), atol=1e-9)
    # Follow off: the camera stays where the user left it.
    scene._h["follow"].value = False
    before = cam.position.copy()
    step(10**9, 20.0)
    np.testing.assert_allclose(cam.position, before)


def test_labels_show_terrain_estimate_truth_and_gait(scene: ViserScene) -> None:
    scene.handle("/robot/truth", _truth(0, 1.0, terrain="grass"), 0)
    scene.handle("/pipeline/terrain", TerrainMsg(t_ns=0, terrain="dry_sand", confidence=0.8,
                                                 strategy="bayes", packets_used=3), 0)
    scene.handle("state", _state(0, gait="C", control="override"), 0)
    scene.render_once()
    assert scene._h["label_terrain"].text == "terrain: dry_sand 80% (truth grass)"
    assert scene._h["label_gait"].text == "gait: C · walk · override"


def _walk(scene: ViserScene, x0: float, x1: float, *, step: float = 0.05, t0: int = 0,
          gait: str = "B", terrain: str = "grass", estimate: str | None = "grass") -> int:
    """Walk from x0 to x1 (m) in ``step`` steps at 50 Hz; returns the next t_ns."""
    if estimate is not None:
        scene.handle("/pipeline/terrain", TerrainMsg(
            t_ns=t0, terrain=estimate, confidence=0.9, strategy="bayes", packets_used=3), t0)
    t = t0
    for x in np.arange(x0, x1 + 1e-9, step):
        scene.handle("/robot/sensors", _sensors(t, [0.0] * 6, gait=gait), t)
        scene.handle("/robot/truth", _truth(t, float(x), terrain=terrain), t)
        scene.render_once()
        t += 20_000_000
    assert scene._path is not None
    scene._path.flush(math.inf)
    return t


def test_trail_is_coloured_by_gait_with_a_marker_at_the_switch(scene: ViserScene) -> None:
    t = _walk(scene, 0.0, 2.0, gait="B")
    t = _walk(scene, 2.05, 4.0, gait="C", t0=t)
    path = scene._path
    assert path is not None
    assert len(path.points) == pytest.approx(4.0 / TRAIL_STEP_M + 1, abs=1)
    seg = np.asarray(path.lines.points)
    colors = np.asarray(path.lines.colors)
    drawn = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1) > 0
    xs = seg[drawn, 1, 0]
    cols = {tuple(int(c) for c in col) for col in colors[drawn][xs < 1.9, 0]}
    assert cols == {geo.gait_color("B")}
    cols = {tuple(int(c) for c in col) for col in colors[drawn][xs > 2.2, 0]}
    assert cols == {geo.gait_color("C")}
    # One switch: one post (at x = 2.05, coloured as the new gait) and its label.
    scales = np.asarray(path.posts.batched_scales)
    shown = np.flatnonzero(scales[:, 2] > 0)
    assert len(shown) == 1
    assert float(np.asarray(path.posts.batched_positions)[shown[0], 0]) == pytest.approx(2.05)
    assert tuple(int(c) for c in np.asarray(path.posts.batched_colors)[shown[0]]) == (
        geo.gait_color("C"))
    assert [t for t in path.marker_text if t] == ["B → C"]


def test_the_estimate_band_runs_beside_the_path_coloured_by_the_estimate(
        scene: ViserScene) -> None:
    _walk(scene, 0.0, 2.0, estimate="dry_sand")
    path = scene._path
    assert path is not None
    scales = np.asarray(path.band.batched_scales)
    shown = scales[:, 0] > 0
    assert shown.sum() == len(path.points)
    pos = np.asarray(path.band.batched_positions)[shown]
    # Beside the path (the truth's y is 0.25 m; the band is to the robot's left).
    np.testing.assert_allclose(pos[:, 1], 0.25 + BAND_SIDE_M, atol=1e-6)
    cols = {tuple(int(c) for c in col) for col in np.asarray(path.band.batched_colors)[shown]}
    assert cols == {geo.terrain_color("dry_sand")}


def test_surf_waves_move_the_water_and_lift_the_body_off_the_bottom(
        scene: ViserScene) -> None:
    ext = geo.patch_extents(get_course("beach").patches, turn_at_m=get_course("beach").turn_at_m)
    _, x0, x1 = next(e for e in ext if e[0] == "surf")
    water = scene._water
    assert water is not None
    x = (x0 + x1) / 2
    zs, bodies = [], []
    heaves = [0.0, 0.3, 0.45, 0.3, 0.0, -0.3]
    for k, heave in enumerate(heaves):
        t = k * 500_000_000
        scene._next_water = 0.0  # the wave mesh is rate-limited to 10 Hz: this is 2 Hz
        scene.handle("/robot/truth", _truth(t, x, terrain="surf", heave=heave,
                                            depth=0.5 + heave), t)
        scene.render_once()
        zs.append(np.asarray(water.handle.vertices)[:, 2].copy())
        bodies.append(float(scene._h["robot"].position[2]))
    assert water.handle.visible
    assert np.ptp(np.stack(zs), axis=0).max() > 0.2  # the surface moved
    # The surface under the robot is at its heave.
    vx = np.asarray(water.handle.vertices)[:, 0]
    assert float(np.interp(x, vx[::2], zs[-1][::2])) == pytest.approx(-0.3, abs=0.02)
    # On a crest the wave lifts it; in a trough it stands on the seabed (-0.5 m).
    stand = -0.5 + geo.body_clearance_m(scene._clearance, [0.0] * 6)
    np.testing.assert_allclose(bodies, [stand + max(0.0, h) for h in heaves], atol=1e-6)


def test_without_a_course_the_ground_is_painted_from_the_path() -> None:
    s = ViserScene(Settings(viser_port=0), leg_type="ninja")
    s.start(run_thread=False)
    try:
        for i in range(11):
            t = i * 20_000_000
            s.handle("/robot/truth", _truth(t, 0.1 * i, terrain="wet_sand"), t)
            s.render_once()
        ground = s._ground
        assert ground is not None
        i = math.floor(1.0 / TILE_M) - ground.first_tile
        assert ground.terrains[i] == "wet_sand"
        assert ground.terrains[-1] is None  # not walked yet: unknown, grey
        colors = np.asarray(ground.handle.batched_colors)
        assert tuple(int(c) for c in colors[i]) == geo.terrain_color("wet_sand")
    finally:
        s.close()


def test_update_thread_pushes_new_messages(scene: ViserScene) -> None:
    scene.close()
    s = ViserScene(Settings(viser_port=0), course=None)
    s.start()
    try:
        s.handle("/robot/truth", _truth(0, 4.0), 0)
        for _ in range(300):  # bounded wait for the thread's next tick (idle rate 2 Hz)
            if s._h["robot"].position[0] == pytest.approx(4.0):
                break
            s._stop.wait(0.02)
        assert s._h["robot"].position[0] == pytest.approx(4.0)
        assert s.ticks >= 1
    finally:
        s.close()


def test_make_sink_uses_the_runtime_course_and_the_viser_flag() -> None:
    info = RuntimeInfo(source="sim:beach", course="beach", seed=0, leg_type="ninja")
    assert make_sink(Settings(viser=False, viser_port=0), runtime_info=info) is None
    sink = make_sink(Settings(viser_port=0), runtime_info=info)
    assert isinstance(sink, ViserScene)
    try:
        assert sink.url and sink.port
        assert [p[0] for p in sink._patches][:2] == ["concrete", "grass"]
    finally:
        sink.close()
    unknown = RuntimeInfo(source="replay:x.mcap", course="atlantis", seed=0, leg_type="rhex")
    sink = make_sink(Settings(viser_port=0), runtime_info=unknown)
    assert sink is not None
    try:
        assert sink._patches == []
    finally:
        sink.close()


def test_a_jump_back_in_time_clears_the_stale_trail(scene: ViserScene) -> None:
    _walk(scene, 0.0, 1.0, t0=10_000_000_000)
    assert scene._path is not None and len(scene._path.points) >= 4
    scene.handle("/robot/truth", _truth(0, 0.0), 0)  # a replay starts from its beginning
    scene.render_once()
    assert len(scene._path.points) == 1  # only the first point of the new run


def test_a_slow_tick_still_fills_the_trail_without_gaps(scene: ViserScene) -> None:
    scene.handle("/robot/truth", _truth(0, 0.0), 0)
    scene.render_once()
    scene.handle("/robot/truth", _truth(1_000_000_000, 2.0), 1_000_000_000)  # 2 m in one tick
    scene.render_once()
    assert scene._path is not None
    xs = [p[0][0] for p in scene._path.points]
    np.testing.assert_allclose(np.diff(xs), TRAIL_STEP_M, atol=1e-6)
    assert xs[-1] == pytest.approx(2.0)


def test_a_long_walk_keeps_the_scene_and_the_server_buffer_bounded(
        scene: ViserScene) -> None:
    """viser keeps the last message of every node for late clients, and a removed node's
    remove message for good: the scene must mutate a fixed set of nodes (issue 9 §2,
    issue 12: ground tiles recycled as the robot advances)."""
    buffer = scene.server._websock_server._broadcast_buffer  # type: ignore[union-attr]
    t, x, gaits = 0, 0.0, ["B", "C"]

    def walk(pieces: range) -> None:
        nonlocal t, x
        for k in pieces:  # 10 m each, a gait switch at each start
            t = _walk(scene, x, x + 10.0, step=0.25, t0=t, gait=gaits[k % 2])
            x += 10.25

    walk(range(MARKERS + 2))  # every marker slot used once, the trail ring full
    nodes, messages = _nodes(scene), len(buffer.message_from_id)
    assert scene._path is not None and len(scene._path.points) == TRAIL_POINTS
    walk(range(MARKERS + 2, 3 * MARKERS + 4))  # 260 m more: nothing grows
    assert _nodes(scene) == nodes
    assert len(buffer.message_from_id) <= messages
