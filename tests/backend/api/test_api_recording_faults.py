"""Disk full over the API: state and health show the recorder failed (reason, path), and
POST /recordings/start records again, to a new file, optionally in another folder."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from api_harness import Harness
from runtime_doubles import FillableDisk
from runtime_doubles import wait as wait_for


def test_after_disk_full_state_and_health_show_it_and_start_records_again(
        harness_factory: Callable[..., Harness], tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    disk = FillableDisk().install(monkeypatch)
    h = harness_factory(record=True)
    headers = h.lease()
    first = h.runtime.recorder_sink.path
    wait_for(lambda: h.runtime.recorder_sink.recorder.messages_kept > 0)
    disk.fill()
    wait_for(lambda: (h.state()["recorder"] or {}).get("status") == "failed")
    state = h.state()
    assert state["recording"] is None
    assert state["recorder"]["path"] == str(first) and "ENOSPC" in state["recorder"]["reason"]
    health = h.client.get("/api/v1/health").json()
    assert health["recorder"]["status"] == "failed" and health["recorder"]["path"] == str(first)
    assert "No space left on device" in health["recorder"]["reason"]

    disk.full = False
    other = tmp_path / "usb-stick"
    other.mkdir()
    r = h.client.post("/api/v1/recordings/start", json={"folder": str(other)}, headers=headers)
    assert r.status_code == 200, r.text
    second = Path(r.json()["result"]["path"])
    assert second.parent == other and second != first and disk.opened[-1] == second
    state = h.state()
    assert state["recorder"]["status"] == "recording" and state["recording"] == second.name
    # A running recording (that has not failed) still refuses a second start.
    r = h.client.post("/api/v1/recordings/start", json={}, headers=headers)
    assert r.status_code == 409 and "already recording" in r.json()["detail"]


@pytest.mark.parametrize(("folder", "status", "says"), [
    ("relative/dir", 422, "absolute path"),
    ("/no/such/folder/here", 409, "does not exist"),
    ("/etc/passwd", 409, "not a folder"),
    ("/tmp/a\u0000b", 422, "character"),
])
def test_start_refuses_a_folder_it_cannot_record_to(h: Harness, folder: str, status: int,
                                                    says: str) -> None:
    headers = h.lease()
    r = h.client.post("/api/v1/recordings/start", json={"folder": folder}, headers=headers)
    assert r.status_code == status, r.text
    assert says in r.text
    assert h.runtime.recorder_sink is None and h.state()["recorder"] is None


@pytest.mark.parametrize(("source_name", "part"), [
    ("sim:beach", "-surf_drill-0-"), ("replay:run1.mcap", "-replay-0-"),
    ("robot:aqua-rhex@tcp/127.0.0.1:7447", "-robot-0-"), ("fake", "-run-0-")])
def test_a_new_recordings_name_says_what_runs_now(tmp_path: Path, source_name: str,
                                                  part: str) -> None:
    """The simulator's course, a replay (also one loaded over REST) or the live robot,
    whose runs were named "replay"."""
    from types import SimpleNamespace

    from backend.api.routes.recordings import new_recording_path
    from backend.core.settings import Settings

    ctx = SimpleNamespace(settings=Settings(course="surf-drill", recordings_dir=tmp_path),
                          runtime=SimpleNamespace(source_name=source_name))
    path = new_recording_path(ctx)
    assert path.parent == tmp_path and part in path.name and path.suffix == ".mcap"
