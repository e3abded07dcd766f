"""Replay timeline (issue 12, bug 1): a finished replay plays and seeks again, loops, steps."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from api_harness import Harness
from runtime_doubles import wait

from backend.recording.synthetic import write_run


def _load(h: Harness, tmp_path: Path, *, n: int = 200, **body: Any) -> dict[str, str]:
    write_run(tmp_path / "short.mcap", n=n)  # n frames at 50 Hz
    headers = h.lease()
    r = h.client.post("/api/v1/replay/load",
                      json={"name": "short.mcap", "speed": 20.0, **body}, headers=headers)
    assert r.status_code == 200, r.text
    return headers


def _replay(h: Harness) -> dict[str, Any]:
    replay = h.state()["replay"]
    assert replay is not None
    return dict(replay)


def test_a_finished_replay_plays_again_from_the_start(h: Harness, tmp_path: Path) -> None:
    headers = _load(h, tmp_path)
    # The source ends first, then the loop takes the end: both, before pressing Play.
    wait(lambda: _replay(h)["ended"] is True and h.state()["running"] is False)
    frames = h.runtime.frames
    r = h.client.post("/api/v1/replay/play", headers=headers)
    assert r.status_code == 200 and r.json()["accepted"] is True, r.text
    assert r.json()["result"]["ended"] is False
    wait(lambda: h.runtime.frames > frames + 20)  # it moves again
    wait(lambda: _replay(h)["ended"] is True)  # and reaches the end once more


def test_a_seek_after_the_end_plays_on_from_there(h: Harness, tmp_path: Path) -> None:
    headers = _load(h, tmp_path)
    wait(lambda: _replay(h)["ended"] is True)
    frames = h.runtime.frames
    r = h.client.post("/api/v1/replay/seek", json={"t_s": 1.0}, headers=headers)
    assert r.status_code == 200, r.text
    assert r.json()["result"]["ended"] is False
    wait(lambda: h.runtime.frames > frames + 20)
    wait(lambda: _replay(h)["position_ns"] > 1_400_000_000)
    assert h.state()["running"] or _replay(h)["ended"]


def test_loop_set_after_the_end_then_play_plays_and_loops(h: Harness, tmp_path: Path) -> None:
    headers = _load(h, tmp_path)
    wait(lambda: _replay(h)["ended"] is True and h.state()["running"] is False)
    assert h.client.post("/api/v1/replay/loop", json={"on": True},
                         headers=headers).status_code == 200
    assert h.client.post("/api/v1/replay/play", headers=headers).status_code == 200
    wait(lambda: _replay(h)["loop_index"] >= 1)


def test_loop_starts_the_replay_again_at_its_end(h: Harness, tmp_path: Path) -> None:
    headers = _load(h, tmp_path)
    r = h.client.post("/api/v1/replay/loop", json={"on": True}, headers=headers)
    assert r.status_code == 200 and r.json()["result"]["loop"] is True, r.text
    wait(lambda: _replay(h)["loop_index"] >= 1)
    assert _replay(h)["ended"] is False
    assert h.client.post("/api/v1/replay/loop", json={"on": "yes"},
                         headers=headers).status_code == 422


def test_step_moves_one_leg_cycle_and_pauses(h: Harness, tmp_path: Path) -> None:
    headers = _load(h, tmp_path, n=500, paused=True)
    assert h.client.post("/api/v1/replay/seek", json={"t_s": 5.0},
                         headers=headers).status_code == 200
    edges = h.runtime.source.cycle_boundaries_ns()
    assert len(edges) >= 3
    r = h.client.post("/api/v1/replay/step", json={"cycles": 1}, headers=headers)
    assert r.status_code == 200, r.text
    fwd = r.json()["result"]
    assert fwd["paused"] is True
    after = edges[edges > 5_000_000_000][0]
    assert 0 <= fwd["position_ns"] - after < 20_000_000  # the first frame at the boundary
    r = h.client.post("/api/v1/replay/step", json={"cycles": -1}, headers=headers)
    back = r.json()["result"]["position_ns"]
    before = edges[edges < after][-1]
    assert 0 <= back - before < 20_000_000
    for bad in (0, 2, "1", 1.5):
        r = h.client.post("/api/v1/replay/step", json={"cycles": bad}, headers=headers)
        assert r.status_code == 422, bad
