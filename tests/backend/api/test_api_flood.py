"""A flood of unauthenticated commands (issue 9 §1): 600 of them must neither push the real
operator commands out of GET /api/v1/log nor be recorded in full; they are counted
(``refused_unauthenticated``), named ``unauthenticated`` whatever X-Operator they send, and
recorded rate-limited on /operator/refused (``backend.live.control.RefusalThrottle``).

On the old main 600 such requests (~7 s) left only refusals in the log.
"""

from __future__ import annotations

from collections.abc import Callable
from itertools import cycle, islice

from api_harness import Harness

from backend.recording.reader import Recording

FLOOD = 600
OVERRIDE = "/api/v1/control/override"


def _flood(h: Harness) -> None:
    """600 commands without a valid token, from a caller who calls itself "alice"."""
    shapes = cycle([
        (OVERRIDE, {"json": {"gait": "D"}}),
        ("/api/v1/control/halt", {"json": {"reason": "x" * 400}}),
        ("/api/v1/control/lease", {"json": {"operator": "mallory", "force": True,
                                            "reason": "mine now"}}),
        ("/api/v1/recordings/stop", {}),
        (OVERRIDE, {"content": b"{not json", "headers": {"Content-Type": "application/json"}}),
    ])
    tokens = cycle([{}, {"Authorization": "Bearer guess"}, {"Authorization": "Basic op-token"}])
    for (url, kwargs), auth in islice(zip(shapes, tokens, strict=False), FLOOD):
        headers = {**kwargs.pop("headers", {}), **auth, "X-Operator": "alice"}
        r = h.client.post(url, headers=headers, **kwargs)
        assert r.status_code == 401, (url, r.status_code, r.text)


def test_a_flood_of_unauthenticated_commands_leaves_the_operator_log_intact(
        harness_factory: Callable[..., Harness]) -> None:
    # A lease that outlives the flood (seconds on a loaded machine): the point is the log.
    h = harness_factory(record=True, lease_timeout_s=300.0)
    path = h.runtime.recorder_sink.path
    headers = h.lease("alice")
    assert h.client.post(OVERRIDE, json={"gait": "B", "reason": "before"},
                         headers=headers).status_code == 200
    _flood(h)
    assert h.client.post(OVERRIDE, json={"gait": "C", "reason": "after"},
                         headers=headers).status_code == 200

    log = h.client.get("/api/v1/log").json()
    commands = [m["data"] for m in log if m["type"] == "command"]
    assert [(c["command"], c["operator"], c["reason"]) for c in commands] == [
        ("lease", "alice", ""), ("override", "alice", "before"), ("override", "alice", "after")]
    state = h.state()
    assert state["refused_unauthenticated"] == FLOOD and state["gait"] == "C"
    assert state["lease"]["holder"] == "alice"  # mallory's forced takeover never happened
    throttle = h.runtime.control.refusals

    h.client.__exit__(None, None, None)  # finish the recording
    rec = Recording.open(path)
    refused = rec.messages("/operator/refused")
    assert throttle.burst <= len(refused) < FLOOD  # the first burst in full, then rate-limited
    assert {m["operator"] for m in refused} == {"unauthenticated"}
    assert {m["code"] for m in refused} == {"unauthenticated"}
    assert all(m["http_status"] == 401 and not m["accepted"] for m in refused)
    assert [m["command"] for m in refused[:5]] == ["override", "halt", "lease",
                                                    "recording_stop", "override"]
    # Every refusal is accounted for: written, or counted in the next written record.
    suppressed = sum(m["args"].get("suppressed_before", 0) for m in refused)
    assert len(refused) + suppressed <= FLOOD
    assert throttle.suppressed == FLOOD - len(refused) and throttle.total == FLOOD
    recorded = [(m["command"], m["reason"]) for m in rec.messages("/operator/command")]
    assert recorded == [("lease", ""), ("override", "before"), ("override", "after")]
