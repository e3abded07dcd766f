"""Shared alarm acknowledgements (issue 12): token needed, audited, on /ws, listed for pages."""

from __future__ import annotations

from api_harness import AUTH, Harness


def test_an_operator_acks_an_alarm_for_every_page_without_the_lease(h: Harness) -> None:
    other = h.lease("bob")  # someone else drives: acknowledging does not need the lease
    assert other
    r = h.client.post("/api/v1/alarms/ack", json={"alarm": "sensor:imu", "raised_at_ns": 5},
                      headers={**AUTH, "X-Operator": "ana"})
    assert r.status_code == 200, r.text
    assert r.json()["command"] == "alarm_ack" and r.json()["operator"] == "ana"
    record = [m for m in h.audit() if m.command == "alarm_ack"]
    assert len(record) == 1 and record[0].args == {"alarm": "sensor:imu", "raised_at_ns": 5}
    acks = h.client.get("/api/v1/alarms/acks").json()  # a watcher may read them
    assert [(a["alarm"], a["operator"], a["raised_at_ns"]) for a in acks] == [
        ("sensor:imu", "ana", 5)]


def test_a_watcher_cannot_ack_and_bad_ids_are_named(h: Harness) -> None:
    r = h.client.post("/api/v1/alarms/ack", json={"alarm": "battery"})
    assert r.status_code == 401 and r.json()["code"] == "unauthenticated"
    for body in ({"alarm": "Battery!"}, {"alarm": "x" * 200}, {"alarm": 3},
                 {"alarm": "battery", "raised_at_ns": "5"}, {"alarm": "battery", "x": 1}):
        r = h.client.post("/api/v1/alarms/ack", json=body, headers=AUTH)
        assert r.status_code == 422, (body, r.text)
    assert h.client.get("/api/v1/alarms/acks").json() == []
    assert not [m for m in h.audit() if m.command == "alarm_ack" and m.accepted]


def test_the_latest_ack_per_alarm_is_kept_and_bounded(h: Harness) -> None:
    for i in range(70):
        assert h.client.post("/api/v1/alarms/ack", json={"alarm": f"sensor:s{i}"},
                             headers=AUTH).status_code == 200
    h.client.post("/api/v1/alarms/ack", json={"alarm": "sensor:s69"}, headers=AUTH)
    acks = h.client.get("/api/v1/alarms/acks").json()
    assert len(acks) == 64 and acks[-1]["alarm"] == "sensor:s69"
    assert len({a["alarm"] for a in acks}) == 64


def test_the_event_log_says_which_alarm_was_acknowledged(h: Harness) -> None:
    h.client.post("/api/v1/alarms/ack", json={"alarm": "sensor:imu", "raised_at_ns": 5},
                  headers={**AUTH, "X-Operator": "ana"})
    texts = [r["text"] for r in h.client.get("/api/v1/log").json()]
    assert "acknowledge the sensor:imu alarm by ana - accepted" in texts
