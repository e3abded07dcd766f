"""/ws under hostile clients: one that never reads is dropped while the others go on; a
frame /ws does not take is one log line (no traceback), and the hub survives it."""

from __future__ import annotations

import base64
import logging
import os
import socket
import struct
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import uvicorn
from api_harness import Harness, make_settings
from runtime_doubles import FakeEngine, FakeSource, wait
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from backend.api import wsserver
from backend.api.app import create_app
from backend.api.hub import MAX_BAD_FRAMES

HUB_LOG = "backend.api.hub"


class Server:
    """The console's own server config (``wsserver.server_config``) on a fast fake source."""

    def __init__(self, tmp_path: Path, **settings: Any) -> None:
        self.source = FakeSource(period_s=0.005)
        self.app = create_app(make_settings(tmp_path, **settings),
                              source_factory=lambda s: (self.source, "fake"),
                              engine_factory=lambda s: FakeEngine("grass"))
        self.server = uvicorn.Server(wsserver.server_config(self.app, host="127.0.0.1", port=0))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> Server:
        self.thread.start()
        wait(lambda: self.server.started)
        self.port = self.server.servers[0].sockets[0].getsockname()[1]
        self.url = f"ws://127.0.0.1:{self.port}/ws"
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)

    def ws_stats(self) -> dict[str, Any]:
        return self.app.state.ctx.hub.stats()  # type: ignore[no-any-return]


@pytest.fixture
def server(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Server]:
    # A small socket send buffer, so a client that never reads fills it in a moment.
    monkeypatch.setattr(wsserver, "WS_SNDBUF", 4096)
    with Server(tmp_path, ws_queue_size=8, ws_stall_s=0.2, state_rate_hz=50.0) as s:
        yield s


def never_reading_client(port: int) -> socket.socket:
    """A raw socket that does the WebSocket handshake and then never reads again."""
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.settimeout(5)
    s.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET /ws?types=all HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket"
               f"\r\nConnection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
               "Sec-WebSocket-Version: 13\r\n\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:
        head += s.recv(1)  # byte by byte: nothing past the handshake is read
    assert head.startswith(b"HTTP/1.1 101")
    return s


def established(s: socket.socket) -> bool:
    """TCP state (Linux TCP_INFO) without reading: ESTABLISHED is 1."""
    return struct.unpack("B", s.getsockopt(socket.IPPROTO_TCP, socket.TCP_INFO, 8)[:1])[0] == 1


class Reader(threading.Thread):
    def __init__(self, url: str) -> None:
        super().__init__(daemon=True)
        self.ws = connect(url)
        self.count = 0
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except ConnectionClosed:
                return
            self.count += 1

    def close(self) -> None:
        self.stop.set()
        self.join(timeout=2)
        self.ws.close()


def test_a_client_that_never_reads_is_dropped_and_a_reader_keeps_receiving(
        server: Server) -> None:
    reader = Reader(server.url + "?types=all")
    reader.start()
    stalled = never_reading_client(server.port)
    try:
        wait(lambda: server.ws_stats()["clients"] == 2)
        # Its socket buffers fill, its send blocks, its queue fills: dropped stall_s later.
        wait(lambda: server.ws_stats()["slow_dropped"] == 1, timeout_s=30)
        stats = server.ws_stats()
        assert stats["clients"] == 1 and stats["full_to_drop_ms"]["max"] >= 200
        wait(lambda: not established(stalled))  # reset by the server, not left lingering
        n = reader.count
        wait(lambda: reader.count > n + 50)  # the reader goes on
        assert reader.is_alive() and server.ws_stats()["slow_dropped"] == 1
    finally:
        stalled.close()
        reader.close()


def test_an_oversized_frame_closes_with_1009_and_one_log_line(
        server: Server, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING)
    with connect(server.url + "?types=state", max_size=None) as ws:
        ws.send("x" * (wsserver.WS_MAX_SIZE + 1))
        with pytest.raises(ConnectionClosed) as closed:
            while True:
                ws.recv(timeout=5)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1009
    wait(lambda: server.ws_stats()["bad_frames"] == 1)
    lines = [r for r in caplog.records if r.name == HUB_LOG]
    assert len(lines) == 1 and "size limit" in lines[0].getMessage()
    assert not any(r.exc_info for r in caplog.records)
    with connect(server.url + "?types=state") as ws:  # the hub survives
        assert '"type":"state"' in ws.recv(timeout=5)


def _until_closed(ws: Any) -> dict[str, Any]:
    for _ in range(10_000):
        msg: dict[str, Any] = ws.receive()
        if msg["type"] == "websocket.close":
            return msg
    raise AssertionError("the server did not close the connection")


def test_bad_frames_are_one_line_each_text_is_ignored_binary_closes_1003(
        h: Harness, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING)
    with h.client.websocket_connect("/ws?types=state") as ws:
        ws.send_text("{not json")
        ws.send_text('{"type": "launch_missiles"}')
        ws.send_text("[1, 2]")
        ws.receive_text()
        wait(lambda: h.client.app.state.ctx.hub.stats()["bad_frames"] == 3)  # type: ignore[attr-defined]
        assert '"type":"state"' in ws.receive_text()  # kept: it still gets the state
        ws.send_bytes(b"\x00\xff garbage")
        assert _until_closed(ws)["code"] == 1003
    lines = [r.getMessage() for r in caplog.records if r.name == HUB_LOG]
    assert len(lines) == 4 and all("\n" not in line for line in lines)
    assert "not JSON" in lines[0] and "'launch_missiles'" in lines[1]
    assert "not a {\"type\": ...} message" in lines[2] and "binary" in lines[3]
    assert not any(r.exc_info for r in caplog.records)
    with h.client.websocket_connect("/ws?types=state") as ws:  # the hub survives
        assert '"type":"state"' in ws.receive_text()


def test_a_client_that_keeps_sending_bad_frames_is_closed_with_1008(
        h: Harness, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING)
    with h.client.websocket_connect("/ws?types=state") as ws:
        for i in range(MAX_BAD_FRAMES):
            ws.send_text(f"garbage {i}")
        assert _until_closed(ws)["code"] == 1008
    lines = [r.getMessage() for r in caplog.records if r.name == HUB_LOG]
    assert len(lines) == MAX_BAD_FRAMES and "closing (1008)" in lines[-1]
    assert not any(r.exc_info for r in caplog.records)
