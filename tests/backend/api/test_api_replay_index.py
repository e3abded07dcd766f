"""GET /api/v1/replay/index (issue 12): the loaded recording's whole timeline, or a clear 409."""

from __future__ import annotations

from pathlib import Path

from api_harness import Harness

from backend.recording.synthetic import write_run


def test_no_replay_loaded_is_a_clear_409(h: Harness) -> None:
    r = h.client.get("/api/v1/replay/index")
    assert r.status_code == 409, r.text
    assert r.json()["code"] == "no_replay"
    assert "POST /api/v1/replay/load" in r.json()["detail"]


def test_the_index_of_a_loaded_replay_covers_the_whole_run_and_is_cached(
        h: Harness, tmp_path: Path) -> None:
    write_run(tmp_path / "short.mcap", n=500)  # 9.98 s, switch A -> D at 5 s
    headers = h.lease()
    r = h.client.post("/api/v1/replay/load", json={"name": "short.mcap", "paused": True},
                      headers=headers)
    assert r.status_code == 200, r.text
    r = h.client.get("/api/v1/replay/index")  # anyone may read it: no token
    assert r.status_code == 200, r.text
    ix = r.json()
    assert ix["name"] == "short.mcap" and abs(ix["duration_s"] - 9.98) < 1e-6
    assert [s["terrain"] for s in ix["truth"]] == ["concrete", "wet_sand"]
    assert [(m["kind"], m["label"]) for m in ix["markers"]] == [("gait", "gait A → D")]
    assert abs(ix["markers"][0]["t_s"] - 5.0) < 1e-6
    assert ix["complete"] is True and ix["thinned"] is False and ix["max_bands"] == 2000
    again = h.client.get("/api/v1/replay/index").json()
    assert again["cached"] is True and again["markers"] == ix["markers"]


def test_a_recording_gone_from_disk_is_never_a_500(h: Harness, tmp_path: Path) -> None:
    write_run(tmp_path / "gone.mcap", n=100)
    headers = h.lease()
    assert h.client.post("/api/v1/replay/load", json={"name": "gone.mcap", "paused": True},
                         headers=headers).status_code == 200
    (tmp_path / "gone.mcap").unlink()
    r = h.client.get("/api/v1/replay/index")
    assert r.status_code in (200, 409), r.text  # the warm-up may have built it already
    if r.status_code == 409:
        assert "no longer on disk" in r.json()["detail"]
