"""GET /api/v1/recordings: newest first, paged (issue 12, bug 4: with 52 older files the
current and newer runs vanished behind the 50 oldest)."""

from __future__ import annotations

from pathlib import Path

from api_harness import Harness
from runtime_doubles import wait


def _old_files(folder: Path, n: int) -> list[str]:
    names = [f"2020010{1 + i // 30}T0000{i % 30:02d}Z-beach-0-{i:08x}.mcap" for i in range(n)]
    for name in names:
        (folder / name).write_bytes(b"not an mcap")  # listed as broken; enough to count
    return names


def test_the_current_recording_is_first_among_52_older_ones(h: Harness, tmp_path: Path) -> None:
    old = _old_files(tmp_path, 52)
    headers = h.lease()
    r = h.client.post("/api/v1/recordings/start", headers=headers)
    assert r.status_code == 200, r.text
    now = r.json()["result"]["name"]
    n0 = h.runtime.frames
    wait(lambda: h.runtime.frames > n0 + 5)
    body = h.client.get("/api/v1/recordings").json()
    assert body["total"] == 53 and body["offset"] == 0 and body["limit"] == 50
    assert len(body["items"]) == 50
    first = body["items"][0]
    assert first["name"] == now and first["recording_now"] is True
    assert [row["name"] for row in body["items"][1:]] == sorted(old, reverse=True)[:49]
    rest = h.client.get("/api/v1/recordings", params={"offset": 50, "limit": 50}).json()
    assert [row["name"] for row in rest["items"]] == sorted(old, reverse=True)[49:]
    assert rest["total"] == 53 and rest["offset"] == 50
    page = h.client.get("/api/v1/recordings", params={"limit": 1}).json()
    assert [row["name"] for row in page["items"]] == [now]


def test_paging_refuses_bad_limits_and_offsets(h: Harness, tmp_path: Path) -> None:
    for params in ({"limit": 0}, {"limit": 501}, {"limit": "ten"}, {"offset": -1},
                   {"limit": "1e9"}):
        r = h.client.get("/api/v1/recordings", params=params)
        assert r.status_code == 422, params
        assert next(iter(params)) in r.text
    empty = h.client.get("/api/v1/recordings", params={"offset": 400}).json()
    assert empty == {"items": [], "total": 0, "offset": 400, "limit": 50}
