"""Text a client sends that cannot be encoded (issue 9 §1): a lone surrogate as a JSON escape
(``"\\ud800"``) or as raw bytes (ED A0 80) must cut off no console and stop no recording.

On the old main an unauthenticated halt with such a reason closed every /ws client (1001),
stopped the recording and turned GET /api/v1/log into a 500: its audit record could not be
serialised and the fan-out dropped every sink.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import pytest
from api_harness import AUTH, Harness
from runtime_doubles import wait

from backend.recording.reader import Recording

HALT = "/api/v1/control/halt"
OVERRIDE = "/api/v1/control/override"
JSON = {"Content-Type": "application/json"}
ESCAPED = b'{"reason":"\\ud800"}'    # the JSON text {"reason":"\ud800"}
RAW = b'{"gait":"\xed\xa0\x80"}'     # a surrogate encoded as (invalid) UTF-8 bytes


def _state_seqs(ws: Any, n: int) -> list[int]:
    """The next ``n`` states' sequence numbers (other messages are read and passed over)."""
    seqs: list[int] = []
    while len(seqs) < n:
        m = json.loads(ws.receive_text())
        if m["type"] == "state":
            seqs.append(m["data"]["seq"])
    return seqs


def _recorded(path: Any) -> int:
    """Messages in the complete chunks of a recording still being written."""
    return Recording.open(path, allow_unfinished=True).message_count


def test_unencodable_text_from_an_unauthenticated_caller_cuts_off_nobody(
        harness_factory: Callable[..., Harness]) -> None:
    h = harness_factory(record=True)
    path = h.runtime.recorder_sink.path
    # Default types: the audit records (``command``) too, as the console asks for them.
    with h.client.websocket_connect("/ws") as watcher:
        before = _state_seqs(watcher, 2)[-1]
        assert h.client.post(HALT, content=ESCAPED, headers=JSON).status_code == 401
        assert h.client.post(OVERRIDE, content=RAW, headers=JSON).status_code == 401
        # The console that was watching still gets fresh states...
        assert _state_seqs(watcher, 20)[-1] > before
        # ...and a new one connects and gets them too.
        with h.client.websocket_connect("/ws") as newcomer:
            assert len(_state_seqs(newcomer, 3)) == 3
        # The recording goes on growing and stays readable.
        n0 = _recorded(path)
        wait(lambda: _recorded(path) > n0 + 50)
    r = h.client.get("/api/v1/log")
    assert r.status_code == 200 and isinstance(r.json(), list)
    assert h.state()["refused_unauthenticated"] == 2
    health = h.client.get("/api/v1/health").json()
    assert {"hub", "recorder"} <= {s["name"] for s in health["sinks"]}
    assert health["dropped_sinks"] == [] and all(s["failed"] == 0 for s in health["sinks"])
    h.client.__exit__(None, None, None)  # finish the recording
    refused = Recording.open(path).messages("/operator/refused")
    assert [m["command"] for m in refused] == ["halt", "override"]
    assert refused[0]["operator"] == "unauthenticated"


def test_halt_with_unencodable_reason_is_accepted_with_the_text_made_safe(h: Harness) -> None:
    r = h.client.post(HALT, content=ESCAPED, headers={**AUTH, **JSON})
    assert r.status_code == 200, r.text
    assert h.state()["control"] == "halted"
    (audit,) = [a for a in h.audit() if a.command == "halt"]
    assert audit.accepted and audit.reason == "\ufffd"
    r = h.client.post(HALT, content=b'{"reason": "\xff\xfe not UTF-8"}', headers={**AUTH, **JSON})
    assert r.status_code == 200, r.text  # a body that is not even UTF-8: still a halt


@pytest.mark.parametrize(("body", "where", "named"), [
    (RAW, "gait", "U+D800"),
    (b'{"gait":"B","reason":"\\ud800"}', "reason", "lone surrogate"),
    (b'{"gait":"B","reason":"bell\\u0007"}', "reason", "U+0007"),
    (b'{"gait":"\xff"}', "body", "not JSON text in UTF-8"),  # FastAPI's bare 400 before
])
def test_a_command_with_unencodable_text_is_refused_422_naming_the_problem(
        h: Harness, body: bytes, where: str, named: str) -> None:
    headers = h.lease("alice")
    r = h.client.post(OVERRIDE, content=body, headers={**headers, **JSON})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    (err,) = [e for e in detail if e["loc"][-1] == where]
    assert named in err["msg"] and "accepted:" in err["msg"] and "Unicode" in err["msg"]
    assert h.state()["control"] == "auto"
    last = h.audit()[-1]  # refused and audited, in the operator's log
    assert (last.command, last.accepted, last.code) == ("override", False, "invalid")
    assert h.client.get("/api/v1/log").status_code == 200


@pytest.mark.parametrize("body", [b"not json", b'{"gait": "B"', b'{"gait": B}'])
def test_a_body_that_is_not_json_says_so_and_what_is_accepted(h: Harness, body: bytes) -> None:
    headers = h.lease("alice")
    r = h.client.post(OVERRIDE, content=body, headers={**headers, **JSON})
    assert r.status_code == 422, r.text
    (err,) = r.json()["detail"]
    assert err["type"] == "json_invalid" and err["msg"].startswith("the body is not valid JSON")
    assert "accepted: a JSON object of" in err["msg"], err  # not pydantic's bare words
    assert h.state()["control"] == "auto"


def test_operator_name_with_control_characters_is_refused(h: Harness) -> None:
    r = h.client.post("/api/v1/control/lease", json={"operator": "eve\x1b[2J"}, headers=AUTH)
    assert r.status_code == 422 and "U+001B" in json.dumps(r.json())
    assert h.state()["lease"] is None


def test_non_ascii_token_and_lease_id_are_refused_not_a_500(h: Harness) -> None:
    # Header bytes arrive as latin-1 text; both are compared with compare_digest, which
    # refuses non-ASCII str: they are compared as bytes.
    r = h.client.post(OVERRIDE, json={"gait": "B"},
                      headers={"Authorization": b"Bearer op-t\xe9ken"})
    assert r.status_code == 401
    h.lease("alice")
    r = h.client.post(OVERRIDE, json={"gait": "B"},
                      headers={**AUTH, "X-Lease-Id": b"\xe9\xa0\x80", "X-Operator": b"\xff"})
    assert r.status_code == 409 and r.json()["holder"] == "alice"
