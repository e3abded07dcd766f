"""Control over REST (issue 5 §2, §8): token, lease, override with expiry, walk/swim with
confirmation, halt, and bad input that never changes state but is always audited."""

from __future__ import annotations

import json
from typing import Any

import pytest
from api_harness import AUTH, Harness
from runtime_doubles import FakeEngine, wait

from pipeline.gaits import CATALOGUE

OVERRIDE = "/api/v1/control/override"


def snapshot(h: Harness) -> tuple[Any, ...]:
    s = h.state()
    return (s["gait"], s["mode"], s["control"], s["lease"] and s["lease"]["holder"],
            s["wave_switch_armed"])


def test_watching_needs_no_token_but_commands_do(h: Harness) -> None:
    assert h.client.get("/api/v1/state").status_code == 200
    before = snapshot(h)
    r = h.client.post(OVERRIDE, json={"gait": "B"})
    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
    r = h.client.post(OVERRIDE, json={"gait": "B"}, headers={"Authorization": "Bearer nope"})
    assert r.status_code == 401
    assert snapshot(h) == before
    # Refused for the token: counted and recorded apart, not in the operator's audit log.
    assert [a for a in h.audit() if not a.accepted] == [] and h.refused() == 2


@pytest.mark.parametrize("case", ["no_token", "no_lease", "other_lease", "unknown_gait",
                                  "malformed_json", "bad_field", "extra_field",
                                  "unknown_mode", "bad_expiry"])
def test_bad_commands_change_nothing_and_are_audited(h: Harness, case: str) -> None:
    headers = h.lease("alice")
    before = snapshot(h)
    n_audit = len(h.audit())
    url, kwargs, status = {
        "no_token": (OVERRIDE, {"json": {"gait": "B"}, "headers": {}}, 401),
        "no_lease": (OVERRIDE, {"json": {"gait": "B"}, "headers": AUTH}, 409),
        "other_lease": (OVERRIDE, {"json": {"gait": "B"},
                                   "headers": {**AUTH, "X-Lease-Id": "stale"}}, 409),
        "unknown_gait": (OVERRIDE, {"json": {"gait": "moonwalk"}, "headers": headers}, 422),
        "malformed_json": (OVERRIDE, {"content": b'{"gait": "B"', "headers": {
            **headers, "Content-Type": "application/json"}}, 422),
        "bad_field": (OVERRIDE, {"json": {"gait": 3, "expires_s": "soon"}, "headers": headers},
                      422),
        "extra_field": (OVERRIDE, {"json": {"gait": "B", "speed": 9}, "headers": headers}, 422),
        "unknown_mode": ("/api/v1/control/mode", {"json": {"mode": "fly"}, "headers": headers},
                         422),
        "bad_expiry": (OVERRIDE, {"json": {"gait": "B", "expires_s": -1}, "headers": headers},
                       422),
    }[case]
    r = h.client.post(url, **kwargs)
    assert r.status_code == status, r.text
    body = r.json()
    assert body["command_id"]
    if case == "unknown_gait":
        assert body["valid"] == sorted(CATALOGUE) and "moonwalk" in body["detail"]
    if case == "unknown_mode":
        assert body["valid"] == ["walk", "swim"]
    if case in ("no_lease", "other_lease"):
        assert body["holder"] == "alice" and "alice" in body["detail"]
    assert snapshot(h) == before
    audit = h.audit()
    assert h.source.commands == []
    if status == 401:  # kept apart from the operator's log, and counted
        assert len(audit) == n_audit and h.refused() == 1 and body["code"] == "unauthenticated"
        return
    assert len(audit) == n_audit + 1
    last = audit[-1]
    assert not last.accepted and last.http_status == status and last.refusal
    assert last.command_id == body["command_id"] and last.code == body["code"]


def test_refusals_and_acceptances_go_out_on_the_websocket(h: Harness) -> None:
    with h.client.websocket_connect("/ws?types=command") as ws:
        h.client.post(OVERRIDE, json={"gait": "B"}, headers=AUTH)  # no lease: 409
        headers = h.lease("alice")
        h.client.post(OVERRIDE, json={"gait": "B", "reason": "test"}, headers=headers)
        got = [json.loads(ws.receive_text()) for _ in range(3)]
    assert [m["type"] for m in got] == ["command"] * 3
    assert [(m["data"]["command"], m["data"]["accepted"]) for m in got] == [
        ("override", False), ("lease", True), ("override", True)]
    assert got[0]["data"]["operator"] == "anonymous" and got[1]["data"]["operator"] == "alice"
    last = got[-1]["data"]
    assert last["operator"] == "alice" and last["reason"] == "test"
    assert last["from_state"] == "auto:A" and last["to_state"] == "override:B"


def test_override_then_expiry_back_to_auto_with_countdown(h: Harness) -> None:
    headers = h.lease()
    r = h.client.post(OVERRIDE, json={"gait": "C", "expires_s": 30, "reason": "sand ahead"},
                      headers=headers)
    assert r.status_code == 200 and r.json()["to_state"] == "override:C"
    s = h.state()
    assert s["control"] == "override" and s["gait"] == "C"
    assert 0 < s["override_remaining_s"] <= 30 and s["override_expires_ns"] > 0
    assert h.source.commands == ["C"]
    h.clock.advance(31)
    wait(lambda: h.state()["control"] == "auto")
    expired = [a for a in h.audit() if a.command == "auto"][-1]
    assert expired.operator == "system" and expired.reason == "override expired"
    assert expired.from_state == "override:C"
    wait(lambda: h.state()["gait"] == "A")  # the pipeline's next choice on concrete


def test_lease_is_exclusive_taken_with_force_and_reason_and_expires(h: Harness) -> None:
    alice = h.lease("alice")
    r = h.client.post("/api/v1/control/lease", json={"operator": "bob"}, headers=AUTH)
    assert r.status_code == 409 and r.json()["holder"] == "alice"
    r = h.client.post("/api/v1/control/lease", json={"operator": "bob", "force": True},
                      headers=AUTH)
    assert r.status_code == 422  # force needs a reason
    bob = h.lease("bob", force=True, reason="alice is in the water")
    assert h.state()["lease"]["holder"] == "bob"
    assert h.client.post("/api/v1/control/auto", headers=alice).status_code == 409
    assert h.client.post("/api/v1/control/auto", headers=bob).status_code == 200
    h.clock.advance(8)
    n_audit = len(h.audit())
    assert h.client.post("/api/v1/control/lease/heartbeat", headers=bob).status_code == 200
    assert len(h.audit()) == n_audit  # a heartbeat is no audit event
    h.clock.advance(8)
    assert h.state()["lease"]["holder"] == "bob"  # renewed by the heartbeat
    h.clock.advance(3)
    wait(lambda: h.state()["lease"] is None)
    assert h.client.post("/api/v1/control/auto", headers=bob).status_code == 409
    carol = h.lease("carol")  # an expired lease is free for anyone
    assert h.client.delete("/api/v1/control/lease", headers=carol).status_code == 200
    assert h.state()["lease"] is None


def test_surf_entry_needs_confirmation_on_land_and_not_in_surf(h: Harness) -> None:
    headers = h.lease()
    wait(lambda: h.state()["terrain"] == "concrete")
    r = h.client.post("/api/v1/control/mode", json={"mode": "swim"}, headers=headers)
    assert r.status_code == 409 and r.json()["needs_confirmation"] is True
    assert "needs confirmation" in r.json()["detail"] and h.state()["mode"] == "walk"
    r = h.client.post("/api/v1/control/mode", json={"mode": "swim", "confirm": True},
                      headers=headers)
    assert r.status_code == 200
    s = h.state()
    assert s["mode"] == "swim" and s["gait"] == "swim" and s["control"] == "override"
    r = h.client.post("/api/v1/control/mode", json={"mode": "walk"}, headers=headers)
    assert r.status_code == 200 and h.state()["mode"] == "walk"
    h.engine.terrain = "surf"
    wait(lambda: h.state()["terrain"] == "surf")
    r = h.client.post("/api/v1/control/mode", json={"mode": "swim"}, headers=headers)
    assert r.status_code == 200 and h.state()["mode"] == "swim"


def test_arm_wave_switch_shows_in_state_and_can_be_disarmed(harness_factory: Any) -> None:
    h = harness_factory(engine=FakeEngine("surf"))
    headers = h.lease()
    wait(lambda: h.state()["terrain"] == "surf")
    r = h.client.post("/api/v1/control/arm-wave-switch", json={"mode": "swim"},
                      headers=headers)
    assert r.status_code == 200 and r.json()["result"]["armed"] == "swim:swim"
    assert h.state()["wave_switch_armed"] == "swim:swim"
    assert h.client.delete("/api/v1/control/arm-wave-switch", headers=headers).status_code == 200
    assert h.state()["wave_switch_armed"] is None
    assert h.client.delete("/api/v1/control/arm-wave-switch",
                           headers=headers).status_code == 409


def test_halt_is_always_accepted_with_the_token_and_resume_needs_the_lease(h: Harness) -> None:
    h.lease("alice")
    r = h.client.post("/api/v1/control/halt", json={"reason": "dog on course"},
                      headers={**AUTH, "X-Operator": "bob"})
    assert r.status_code == 200 and r.json()["operator"] == "bob"
    assert h.state()["control"] == "halted" and h.source.halts == 1
    assert h.client.post("/api/v1/control/halt", headers=AUTH).status_code == 200  # again
    r = h.client.post("/api/v1/control/halt", content=b"{oops",
                      headers={**AUTH, "Content-Type": "application/json"})
    assert r.status_code == 200  # a typo in the body never stops a halt
    assert h.client.post("/api/v1/control/halt").status_code == 401  # the token is needed
    assert h.client.post("/api/v1/control/resume", headers=AUTH).status_code == 409
    bob = h.lease("bob", force=True, reason="I halted it")
    assert h.client.post(OVERRIDE, json={"gait": "B"}, headers=bob).status_code == 409
    assert h.client.post("/api/v1/control/resume", headers=bob).status_code == 200
    assert h.state()["control"] == "auto" and h.source.resumes == 1


def test_log_replays_recent_commands_and_events_for_a_new_console(h: Harness) -> None:
    h.client.post(OVERRIDE, json={"gait": "B"})  # 401
    headers = h.lease("alice")
    h.client.post(OVERRIDE, json={"gait": "B", "reason": "log"}, headers=headers)
    log = h.client.get("/api/v1/log").json()
    commands = [m["data"] for m in log if m["type"] == "command"]
    # The refused-unauthenticated override is counted, not in the operator's log.
    assert [(c["command"], c["accepted"], c["http_status"]) for c in commands] == [
        ("lease", True, 200), ("override", True, 200)]
    assert len(h.client.get("/api/v1/log?limit=1").json()) == 1
    assert h.client.get("/api/v1/log?limit=0").status_code == 422


def test_an_override_to_a_gait_the_model_cannot_classify_is_accepted_with_a_note(
        h: Harness) -> None:
    """The operator decides, but is told: packets of a gait without a classifier are
    dropped, so the terrain card would freeze on its last estimate without saying why."""
    from runtime_doubles import unlabelled_bank

    h.engine.bank = unlabelled_bank()  # type: ignore[attr-defined]  # classifiers for B and D
    headers = h.lease()
    r = h.client.post(OVERRIDE, json={"gait": "C"}, headers=headers)
    assert r.status_code == 200 and r.json()["to_state"] == "override:C"
    assert r.json()["result"]["note"] == (
        "the model has no classifier for gait C (it has B, D): the terrain is not "
        "identified while the robot walks C")
    assert h.source.commands == ["C"]
    r = h.client.post(OVERRIDE, json={"gait": "B"}, headers=headers)
    assert r.status_code == 200 and "note" not in r.json()["result"]
    # swimming is not walking on a terrain: no note
    r = h.client.post(OVERRIDE, json={"gait": "swim", "confirm": True}, headers=headers)
    assert r.status_code == 200 and "note" not in r.json()["result"], r.text
    # surf exit lands on the estimate's gait (concrete's A, or wet sand's D before the
    # first estimate) or the one named
    r = h.client.post("/api/v1/control/arm-wave-switch", json={"mode": "walk", "gait": "C"},
                      headers=headers)
    assert r.status_code == 200, r.text
    assert r.json()["result"]["armed"] == "walk:C"
    assert "no classifier for gait C" in r.json()["result"]["note"]
    h.client.delete("/api/v1/control/arm-wave-switch", headers=headers)
    h.engine.bank = unlabelled_bank(("B",))  # type: ignore[attr-defined]  # no A, no D
    r = h.client.post("/api/v1/control/mode", json={"mode": "walk"}, headers=headers)
    assert r.status_code == 200, r.text
    landed = r.json()["to_state"].removeprefix("override:")
    assert landed in ("A", "D"), r.text
    assert r.json()["result"]["note"] == (
        f"the model has no classifier for gait {landed} (it has B): the terrain is not "
        f"identified while the robot walks {landed}")
    r = h.client.post(OVERRIDE, json={"gait": "swim", "confirm": True}, headers=headers)
    r = h.client.post("/api/v1/control/mode", json={"mode": "walk", "gait": "B"},
                      headers=headers)
    assert r.status_code == 200 and "note" not in r.json()["result"], r.text
    del h.engine.bank  # type: ignore[attr-defined]  # an engine without a bank: not said
    r = h.client.post(OVERRIDE, json={"gait": "C"}, headers=headers)
    assert r.status_code == 200 and "note" not in r.json()["result"]
