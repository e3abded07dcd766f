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
    TRAIL_STEP_M,
    ViserScene,
    make_sink,
    update_rate_hz,
)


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


def test_legs_turn_at_the_measured_angles_and_the_body_follows_truth(
        scene: ViserScene) -> None:
    angles = [0.0, 0.5, 1.0, -1.0, 2.0, math.pi]
    scene.handle("/robot/sensors", _sensors(20_000_000, angles), 20_000_000)
    scene.handle("/robot/truth", _truth(20_000_000, 3.0, yaw=0.3), 20_000_000)
    scene.render_once()
    h = scene._h
    for i, a in enumerate(angles):
        np.testing.assert_allclose(h[f"leg_{i}"].wxyz, geo.quat_about_y(a), atol=1e-6)
    np.testing.assert_allclose(h["robot"].position, (3.0, 0.25, geo.RIDE_HEIGHT_M), atol=1e-6)
    np.testing.assert_allclose(h["robot"].wxyz, geo.quat_about_z(0.3), atol=1e-6)
    # "Follow robot" (on by default) shifts the world so the robot stays in view.
    np.testing.assert_allclose(h["world"].position, (-3.0, -0.25, 0.0), atol=1e-6)
    h["follow"].value = False
    scene.render_once()
    np.testing.assert_allclose(h["world"].position, (0.0, 0.0, 0.0), atol=1e-6)


def test_labels_show_terrain_estimate_truth_and_gait(scene: ViserScene) -> None:
    scene.handle("/robot/truth", _truth(0, 1.0, terrain="grass"), 0)
    scene.handle("/pipeline/terrain", TerrainMsg(t_ns=0, terrain="dry_sand", confidence=0.8,
                                                 strategy="bayes", packets_used=3), 0)
    scene.handle("state", _state(0, gait="C", control="override"), 0)
    scene.render_once()
    assert scene._h["label_terrain"].text == "terrain: dry_sand 80% (truth grass)"
    assert scene._h["label_gait"].text == "gait: C · walk · override"


def test_trail_is_laid_along_the_path_coloured_by_the_estimate(scene: ViserScene) -> None:
    scene.handle("/pipeline/terrain", TerrainMsg(t_ns=0, terrain="grass", confidence=0.9,
                                                 strategy="bayes", packets_used=3), 0)
    for i in range(41):  # 2 m in 5 cm steps
        t = i * 20_000_000
        scene.handle("/robot/truth", _truth(t, 0.05 * i), t)
        scene.render_once()
    tiles = len(scene._trail.tiles)
    assert tiles == pytest.approx(2.0 / TRAIL_STEP_M + 1, abs=1)
    color = tuple(int(c) for c in scene._trail.tiles[-1][0].color)
    assert color == geo.terrain_color("grass")


def test_surf_waves_move_the_water_and_the_body(scene: ViserScene) -> None:
    # The beach's surf patch; heave from truth moves the body and the water surface.
    ext = geo.patch_extents(get_course("beach").patches, turn_at_m=get_course("beach").turn_at_m)
    i_surf, (_, x0, x1) = next((i, e) for i, e in enumerate(ext) if e[0] == "surf")
    water = scene._h[f"water_{i_surf}"]
    x = (x0 + x1) / 2
    zs, bodies = [], []
    for k, heave in enumerate([0.0, 0.3, 0.45, 0.3, 0.0, -0.3]):
        t = k * 500_000_000
        scene.handle("/robot/truth", _truth(t, x, terrain="surf", heave=heave, depth=0.5), t)
        scene.render_once()
        zs.append(np.asarray(water.vertices)[:, 2].copy())
        bodies.append(float(scene._h["robot"].position[2]))
    assert np.ptp(np.stack(zs), axis=0).max() > 0.2  # the surface moved
    # Body height = seabed (-depth) + ride height + heave: it follows the waves.
    np.testing.assert_allclose(np.diff(bodies), np.diff([0.0, 0.3, 0.45, 0.3, 0.0, -0.3]),
                               atol=1e-6)
    assert bodies[0] == pytest.approx(-0.5 + geo.RIDE_HEIGHT_M, abs=1e-6)


def test_without_a_course_the_ground_is_painted_from_the_path() -> None:
    s = ViserScene(Settings(viser_port=0), leg_type="ninja")
    s.start(run_thread=False)
    try:
        for i in range(11):
            t = i * 20_000_000
            s.handle("/robot/truth", _truth(t, 0.1 * i, terrain="wet_sand"), t)
            s.render_once()
        assert len(s._trail.tiles) >= 4
        ground = s._trail.tiles[-1][1]  # (belief tile, ground tile)
        assert tuple(int(c) for c in ground.color) == geo.terrain_color("wet_sand")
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
    for i in range(21):
        t = 10_000_000_000 + i * 20_000_000
        scene.handle("/robot/truth", _truth(t, 0.05 * i), t)
        scene.render_once()
    assert len(scene._trail.tiles) >= 4
    scene.handle("/robot/truth", _truth(0, 0.0), 0)  # a replay starts from its beginning
    scene.render_once()
    assert len(scene._trail.tiles) == 1  # only the first tile of the new run


def test_a_slow_tick_still_fills_the_trail_without_gaps(scene: ViserScene) -> None:
    scene.handle("/robot/truth", _truth(0, 0.0), 0)
    scene.render_once()
    scene.handle("/robot/truth", _truth(1_000_000_000, 2.0), 1_000_000_000)  # 2 m in one tick
    scene.render_once()
    xs = [float(tiles[0].position[0]) for tiles in scene._trail.tiles]
    np.testing.assert_allclose(np.diff(xs), TRAIL_STEP_M, atol=1e-6)
    assert xs[-1] == pytest.approx(2.0)


def test_a_long_walk_keeps_the_trail_and_the_server_buffer_bounded(
        scene: ViserScene, monkeypatch: pytest.MonkeyPatch) -> None:
    """viser keeps a remove message for every node ever removed: a trail that laid new tiles
    and removed old ones grew the server's memory without bound (issue 9 §2)."""
    from backend.viz import viser_world

    TRAIL_MAX_TILES = 25  # a short trail: the same code path, fewer ticks
    monkeypatch.setattr(viser_world, "TRAIL_MAX_TILES", TRAIL_MAX_TILES)
    buffer = scene.server._websock_server._broadcast_buffer  # type: ignore[union-attr]

    def walk(tiles: int, start: int) -> None:
        for i in range(start, start + tiles):
            t = i * 20_000_000
            scene.handle("/robot/truth", _truth(t, TRAIL_STEP_M * i), t)
            scene.render_once()

    walk(TRAIL_MAX_TILES + 1, 0)
    full = len(buffer.message_from_id)
    walk(2 * TRAIL_MAX_TILES, TRAIL_MAX_TILES + 1)
    assert len(scene._trail.tiles) == TRAIL_MAX_TILES
    assert len(buffer.message_from_id) <= full + 10
    newest = scene._trail.tiles[-1][0]
    assert float(newest.position[0]) == pytest.approx(TRAIL_STEP_M * (3 * TRAIL_MAX_TILES))
