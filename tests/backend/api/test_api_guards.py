"""DNS rebinding and cross-origin requests (issue 9 §1): the console answers only to its own
host names, and takes commands and /ws connections only from its own pages (or from clients
that send no Origin: curl, the CLI, these tests).

On the old main every Host was served and /ws accepted any Origin: a page at evil.example
rebound to 127.0.0.1 could read everything and send commands through the operator's browser.
"""

from __future__ import annotations

import http.client
import json
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import uvicorn
from api_harness import Harness, make_settings
from runtime_doubles import FakeEngine, FakeSource, wait
from starlette.testclient import WebSocketDenialResponse
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from backend.api.app import create_app
from backend.cli import build_parser
from backend.commands.serve import settings_from_args

OVERRIDE = "/api/v1/control/override"
EVIL = "http://evil.example"


def test_a_forged_host_is_refused_400_saying_what_is_accepted(h: Harness) -> None:
    for host in ("evil.example", "evil.example:8000", "127.0.0.1.evil.example", "bad host"):
        r = h.client.get("/api/v1/state", headers={"Host": host})
        assert r.status_code == 400, host
        body = r.json()
        assert body["code"] == "bad_host" and "--allowed-host" in body["detail"]
        assert "127.0.0.1, localhost, [::1]" in body["detail"]
    # The console page itself and /ws are guarded the same way.
    assert h.client.get("/", headers={"Host": "evil.example"}).status_code == 400
    with pytest.raises(WebSocketDenialResponse) as denied:
        with h.client.websocket_connect("/ws", headers={"Host": "evil.example"}):
            pass
    assert denied.value.status_code == 400


@pytest.mark.parametrize("host", ["127.0.0.1", "127.0.0.1:8000", "localhost", "LOCALHOST:1234",
                                  "[::1]", "[::1]:8000", "testserver"])
def test_loopback_names_with_or_without_port_are_served(h: Harness, host: str) -> None:
    assert h.client.get("/api/v1/state", headers={"Host": host}).status_code == 200


def test_the_bound_host_and_allowed_hosts_are_served(
        harness_factory: Callable[..., Harness]) -> None:
    h = harness_factory(host="192.168.7.2",
                        allowed_hosts=["testserver", "Robot.LAN", "*.field.lan"])
    for host in ("192.168.7.2", "192.168.7.2:8000", "robot.lan:8000", "cam.field.lan"):
        assert h.client.get("/api/v1/state", headers={"Host": host}).status_code == 200, host
    for host in ("192.168.7.3", "evil.lan", "robot.lan.evil.example"):
        assert h.client.get("/api/v1/state", headers={"Host": host}).status_code == 400, host


def test_bound_to_every_interface_any_address_is_served_but_only_known_names(
        harness_factory: Callable[..., Harness]) -> None:
    h = harness_factory(host="0.0.0.0")
    for host in ("10.1.2.3:8000", "192.168.7.2", "[fe80::1]:8000", "localhost:8000"):
        assert h.client.get("/api/v1/state", headers={"Host": host}).status_code == 200, host
    r = h.client.get("/api/v1/state", headers={"Host": "robot.lan:8000"})
    assert r.status_code == 400 and "any IP address" in r.json()["detail"]


def test_a_command_from_a_foreign_page_is_refused_403_and_audited(h: Harness) -> None:
    headers = h.lease("alice")
    before = h.state()["control"]
    for origin in (EVIL, "http://testserver:8080", "ftp://testserver", "null",
                   "http://localhost.evil.example", "file://", "http://testserver/x"):
        r = h.client.post(OVERRIDE, json={"gait": "B"}, headers={**headers, "Origin": origin})
        assert r.status_code == 403, origin
        assert r.json()["code"] == "cross_origin" and "Origin" in r.json()["detail"]
    r = h.client.post("/api/v1/control/halt", headers={**headers, "Origin": EVIL})
    assert r.status_code == 403  # halt too: a foreign page must not stop the robot either
    assert h.state()["control"] == before and h.source.commands == []
    refused = [a for a in h.audit() if a.code == "cross_origin"]
    assert len(refused) == 8 and all(a.http_status == 403 and a.operator == "alice"
                                     for a in refused)
    assert refused[0].args["origin"] == EVIL and refused[-1].command == "halt"


def test_a_foreign_page_without_the_token_is_refused_403_and_kept_apart(h: Harness) -> None:
    n_audit = len(h.audit())
    r = h.client.post(OVERRIDE, json={"gait": "B"}, headers={"Origin": EVIL})
    assert r.status_code == 403 and r.json()["code"] == "cross_origin"
    assert len(h.audit()) == n_audit and h.refused() == 1
    r = h.client.post(OVERRIDE, content=b"{not json", headers={"Origin": EVIL})
    assert r.status_code == 403  # checked before the body is even parsed
    # Not a command (no route): still refused, nothing to audit.
    assert h.client.post("/api/v1/nothing", headers={"Origin": EVIL}).status_code == 403


def test_the_consoles_own_pages_and_clients_without_origin_may_command(h: Harness) -> None:
    headers = h.lease("alice")
    for extra in ({"Origin": "http://testserver"}, {"Origin": "http://TESTSERVER:80"},
                  {"Origin": "http://127.0.0.1:8000", "Host": "127.0.0.1:8000"},
                  {"Origin": "http://localhost:8000", "Host": "127.0.0.1:8000"}, {}):
        r = h.client.post(OVERRIDE, json={"gait": "B"}, headers={**headers, **extra})
        assert r.status_code == 200, (extra, r.text)
    # Watching is never refused for its Origin: a foreign page cannot read the answer anyway.
    assert h.client.get("/api/v1/state", headers={"Origin": EVIL}).status_code == 200


def test_ws_from_a_foreign_page_is_refused_403_and_from_the_console_served(h: Harness) -> None:
    for origin in (EVIL, "http://testserver:9999", "null"):
        with pytest.raises(WebSocketDenialResponse) as denied:
            with h.client.websocket_connect("/ws", headers={"Origin": origin}):
                pass
        assert denied.value.status_code == 403
        assert denied.value.json()["code"] == "cross_origin"
    for headers in ({"Origin": "http://testserver"}, {}):
        with h.client.websocket_connect("/ws?types=state", headers=headers) as ws:
            assert json.loads(ws.receive_text())["type"] == "state"


def test_allowed_host_flag_repeats_and_reads_gaitwise_allowed_hosts(
        monkeypatch: pytest.MonkeyPatch) -> None:
    parse = build_parser().parse_args
    s = settings_from_args(parse(["serve", "--allowed-host", "robot.lan",
                                  "--allowed-host", "10.0.0.9", "--allowed-host", "::1"]))
    assert s.allowed_hosts == ["robot.lan", "10.0.0.9", "[::1]"]
    monkeypatch.setenv("GAITWISE_ALLOWED_HOSTS", "a.lan, B.lan")
    assert settings_from_args(parse(["serve"])).allowed_hosts == ["a.lan", "b.lan"]
    for bad in ("*", "http://robot.lan", "robot.lan:8000"):
        with pytest.raises(ValueError, match="allowed_hosts"):
            settings_from_args(parse(["serve", "--allowed-host", bad]))


# -- a real server: the checks as a browser's requests meet them ---------------------------

@pytest.fixture
def server(tmp_path: Path) -> Iterator[int]:
    source = FakeSource(period_s=0.02)
    app = create_app(make_settings(tmp_path, host="127.0.0.1", state_rate_hz=20.0),
                     source_factory=lambda s: (source, "fake"),
                     engine_factory=lambda s: FakeEngine())
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning",
                                        ws="websockets-sansio"))
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    try:
        wait(lambda: srv.started)
        yield srv.servers[0].sockets[0].getsockname()[1]
    finally:
        srv.should_exit = True
        thread.join(timeout=10)


def _get(port: int, host: str) -> tuple[int, Any]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    try:
        conn.putrequest("GET", "/api/v1/health", skip_host=True)
        conn.putheader("Host", host)
        conn.endheaders()
        r = conn.getresponse()
        return r.status, json.loads(r.read())
    finally:
        conn.close()


def test_a_real_server_refuses_a_rebound_host_and_a_foreign_websocket(server: int) -> None:
    port = server
    assert _get(port, f"127.0.0.1:{port}")[0] == 200
    assert _get(port, f"localhost:{port}")[0] == 200
    status, body = _get(port, f"evil.example:{port}")
    assert status == 400 and body["code"] == "bad_host"
    with pytest.raises(InvalidStatus) as refused:
        connect(f"ws://127.0.0.1:{port}/ws", origin=EVIL, open_timeout=5)
    assert refused.value.response.status_code == 403
    assert json.loads(refused.value.response.body)["code"] == "cross_origin"
    own = f"http://127.0.0.1:{port}"
    with connect(f"ws://127.0.0.1:{port}/ws?types=state", origin=own, open_timeout=5) as ws:
        assert json.loads(ws.recv(timeout=5))["type"] == "state"
