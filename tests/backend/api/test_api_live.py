"""A real uvicorn server with several WebSocket clients (and one that never reads)."""

from __future__ import annotations

import json
import statistics
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import uvicorn
from api_harness import AUTH, TOKEN, make_settings
from runtime_doubles import FakeEngine, FakeSource, wait
from websockets.sync.client import ClientConnection, connect

from backend.api.app import create_app
from backend.core.schemas import StateMsg, WsMessage


class LiveServer:
    def __init__(self, tmp_path: Path) -> None:
        self.source = FakeSource(period_s=0.02)  # 50 Hz, like the paced simulator
        # The default queue (256): the raw 50 Hz streams go out in bursts with the next flush
        # (<= 0.1 s), and reader threads sharing this process with the server lag under load.
        settings = make_settings(tmp_path, state_rate_hz=20.0, ws_queue_size=256)
        self.app = create_app(settings, source_factory=lambda s: (self.source, "fake"),
                              engine_factory=lambda s: FakeEngine("grass"))
        self.server = uvicorn.Server(uvicorn.Config(self.app, host="127.0.0.1", port=0,
                                                    log_level="warning", ws="websockets-sansio"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> LiveServer:
        self.thread.start()
        wait(lambda: self.server.started)
        self.port = self.server.servers[0].sockets[0].getsockname()[1]
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)

    def post(self, path: str, body: dict[str, Any], headers: dict[str, str]) -> Any:
        req = urllib.request.Request(
            f"http://127.0.0.1:{self.port}{path}", data=json.dumps(body).encode(),
            headers={**headers, "Content-Type": "application/json"}, method="POST")
        with urllib.request.urlopen(req, timeout=5) as r:
            return json.loads(r.read())

    def get(self, path: str) -> Any:
        with urllib.request.urlopen(f"http://127.0.0.1:{self.port}{path}", timeout=5) as r:
            return json.loads(r.read())


class Reader(threading.Thread):
    """Reads a WebSocket until told to stop, keeping every message."""

    def __init__(self, ws: ClientConnection) -> None:
        super().__init__(daemon=True)
        self.ws = ws
        self.messages: list[WsMessage] = []
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                text = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:
                return
            self.messages.append(WsMessage.model_validate_json(text))

    def of(self, kind: str) -> list[dict[str, Any]]:
        return [m.data for m in list(self.messages) if m.type == kind]


@pytest.fixture
def live(tmp_path: Path) -> Iterator[LiveServer]:
    with LiveServer(tmp_path) as server:
        yield server


def test_several_clients_get_typed_state_and_events_and_a_silent_one_blocks_nobody(
        live: LiveServer) -> None:
    url = f"ws://127.0.0.1:{live.port}/ws"
    silent = connect(url, max_queue=1, close_timeout=0.5)  # never reads: buffers fill
    readers = [Reader(connect(url + "?types=all")) for _ in range(3)] + [Reader(connect(url))]
    only_commands = Reader(connect(url + "?types=command"))
    for r in (*readers, only_commands):
        r.start()
    try:
        wait(lambda: all(len(r.of("state")) >= 10 for r in readers))
        assert live.get("/api/v1/health")["ws"]["clients"] == 6
        lease = live.post("/api/v1/control/lease", {"operator": "alice"}, AUTH)
        headers = {**AUTH, "X-Lease-Id": lease["result"]["lease_id"]}
        live.post("/api/v1/control/override", {"gait": "C", "reason": "live"}, headers)
        for r in readers:
            wait(lambda r=r: any(s["gait"] == "C" and s["control"] == "override"
                                 for s in r.of("state")))
        wait(lambda: len(only_commands.of("command")) >= 2)
        n = [len(r.messages) for r in readers]
        wait(lambda: all(len(r.messages) > k + 50 for r, k in zip(readers, n, strict=True)))
    finally:
        for r in (*readers, only_commands):
            r.stop.set()
            r.join(timeout=2)
            r.ws.close()
        silent.close()
    for r in readers[:3]:
        types = {m.type for m in r.messages}
        assert {"state", "sensors", "truth", "power", "terrain", "gait", "command"} <= types
    # By default: the state and the events, not the raw 50 Hz streams.
    default = {m.type for m in readers[3].messages}
    assert {"state", "terrain", "gait", "command"} <= default
    assert not default & {"sensors", "truth", "power"}
    for r in readers:
        states = [StateMsg.model_validate(s) for s in r.of("state")]
        seqs = [s.seq for s in states]
        assert seqs == sorted(seqs)
        # >= 10 Hz in source time (the typical spacing; one late state is no failure).
        gaps = [(b.t_ns - a.t_ns) / 1e9 for a, b in zip(states, states[1:], strict=False)]
        assert statistics.median(gaps) <= 0.1
        commands = r.of("command")
        assert [(c["command"], c["accepted"]) for c in commands] == [("lease", True),
                                                                      ("override", True)]
    assert {m.type for m in only_commands.messages} == {"command"}
    # Every sensor frame reached every reader in order: nothing dropped while they kept up.
    for r in readers[:3]:
        t = [s["t_ns"] for s in r.of("sensors")]
        assert t == sorted(t) and all(b - a == 20_000_000 for a, b in zip(t, t[1:],
                                                                          strict=False))


def test_server_binds_loopback_and_stops_cleanly(live: LiveServer) -> None:
    sock = live.server.servers[0].sockets[0].getsockname()
    assert sock[0] == "127.0.0.1"
    assert live.get("/api/v1/state")["source"] == "fake"
    assert TOKEN not in json.dumps(live.get("/api/v1/state"))
    live.server.should_exit = True
    live.thread.join(timeout=10)
    assert not live.thread.is_alive() and live.source.exited
    time.sleep(0)  # the fixture's exit is then a no-op
