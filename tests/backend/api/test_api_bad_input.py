"""Bad replay input over REST: a 4xx with a code, audited, never a 500."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pytest
from api_harness import Harness

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "recording"))

from test_recording_bad_times import write_overflowing  # noqa: E402

from backend.recording.synthetic import write_run  # noqa: E402


def _refused_and_audited(h: Harness, response: Any, command: str) -> dict[str, Any]:
    assert response.status_code == 422, response.text
    body = response.json()
    assert body["code"] == "invalid"
    last = h.audit()[-1]
    assert last.command == command and not last.accepted and last.http_status == 422
    assert last.command_id == body["command_id"]
    return body


def test_loading_a_file_with_times_past_int64_is_refused_and_audited(
        h: Harness, tmp_path: Path) -> None:
    write_overflowing(tmp_path / "big.mcap")
    headers = h.lease()
    r = h.client.post("/api/v1/replay/load", json={"name": "big.mcap"}, headers=headers)
    body = _refused_and_audited(h, r, "replay_load")
    assert "/robot/sensors message 50" in body["detail"] and "int64" in body["detail"]
    assert h.state()["source"] == "fake"  # the running source was kept


@pytest.fixture
def replaying(h: Harness, tmp_path: Path) -> tuple[Harness, dict[str, str]]:
    write_run(tmp_path / "run.mcap", n=500)  # 9.98 s
    headers = h.lease()
    r = h.client.post("/api/v1/replay/load", json={"name": "run.mcap", "paused": True},
                      headers=headers)
    assert r.status_code == 200, r.text
    return h, headers


# Python's json (and so FastAPI) reads Infinity and NaN; a client can send them.
@pytest.mark.parametrize("raw", ["Infinity", "-Infinity", "NaN", "1e308", "-1", "10.5",
                                 '"5"', "true", "null"])
def test_seek_refuses_what_is_not_a_time_inside_the_recording(
        replaying: tuple[Harness, dict[str, str]], raw: str) -> None:
    h, headers = replaying
    before = h.state()["replay"]["seek_count"]
    r = h.client.post("/api/v1/replay/seek", content=f'{{"t_s": {raw}}}',
                      headers={**headers, "Content-Type": "application/json"})
    body = _refused_and_audited(h, r, "replay_seek")
    text = str(body["detail"])
    assert "0..9.980" in text or "number" in text, text
    assert h.state()["replay"]["seek_count"] == before


def test_seek_names_the_accepted_range(replaying: tuple[Harness, dict[str, str]]) -> None:
    h, headers = replaying
    for raw in ("Infinity", "NaN", "1e308", "10.5"):
        r = h.client.post("/api/v1/replay/seek", content=f'{{"t_s": {raw}}}',
                          headers={**headers, "Content-Type": "application/json"})
        assert "0..9.980 s" in str(r.json()["detail"]), (raw, r.json())
    # An integer is a number of seconds too.
    ok = h.client.post("/api/v1/replay/seek", json={"t_s": 5}, headers=headers)
    assert ok.status_code == 200, ok.text


@pytest.mark.parametrize("raw", ["Infinity", "NaN", "1e308", "0", '"2"', "true", "null"])
def test_speed_refuses_non_numbers_and_non_finite_rates(
        replaying: tuple[Harness, dict[str, str]], raw: str) -> None:
    h, headers = replaying
    r = h.client.post("/api/v1/replay/speed", content=f'{{"x": {raw}}}',
                      headers={**headers, "Content-Type": "application/json"})
    body = _refused_and_audited(h, r, "replay_speed")
    assert "0.1..20" in str(body["detail"]), body
    assert h.state()["replay"]["speed"] == 1.0


@pytest.mark.parametrize("raw", ["Infinity", "NaN", '"2"', "true"])
def test_load_refuses_a_non_number_speed(h: Harness, tmp_path: Path, raw: str) -> None:
    write_run(tmp_path / "run.mcap", n=100)
    headers = h.lease()
    r = h.client.post("/api/v1/replay/load", content=f'{{"name": "run.mcap", "speed": {raw}}}',
                      headers={**headers, "Content-Type": "application/json"})
    body = _refused_and_audited(h, r, "replay_load")
    assert "0.1..20" in str(body["detail"]), body
    assert h.state()["source"] == "fake"
