"""The rerun web viewer child process: bound to the configured host, stopped by its PID."""

from __future__ import annotations

import os
import urllib.request
from pathlib import Path

import pytest

from backend.core.schemas import OperatorEventMsg
from backend.core.settings import Settings
from backend.viz.rerun_server import RerunServer, RerunServerError, _url_host, rerun_binary
from backend.viz.rerun_stream import RerunStream


def _listen_addresses(port: int) -> set[str]:
    """Local IPv4 addresses listening on ``port`` (from /proc/net/tcp, state 0A = LISTEN)."""
    out = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        addr, p = local.split(":")
        if state == "0A" and int(p, 16) == port:
            out.add(".".join(str(int(addr[i:i + 2], 16)) for i in (6, 4, 2, 0)))
    return out


def test_binds_only_the_configured_host_and_serves_the_viewer() -> None:
    server = RerunServer("127.0.0.1", grpc_port=0, web_port=0).start()
    try:
        assert server.grpc_port and server.web_port and server.pid
        assert _listen_addresses(server.grpc_port) == {"127.0.0.1"}
        assert _listen_addresses(server.web_port) == {"127.0.0.1"}
        assert server.viewer_url.startswith(f"http://127.0.0.1:{server.web_port}/?url=rerun")
        assert f"127.0.0.1%3A{server.grpc_port}%2Fproxy" in server.viewer_url
        with urllib.request.urlopen(server.viewer_url, timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read(4096).lower()
        # Its private config has analytics off: no first-run analytics banner.
        assert not any("usage data" in line for line in server.output())
        pid = server.pid
    finally:
        server.stop()
    # The binary itself (not a wrapper) was started and is gone now: no orphan.
    assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(
        f"/proc/{pid}/status").read_text().lower()
    server.stop()  # idempotent


def test_the_binary_is_the_one_in_the_wheel() -> None:
    path = rerun_binary()
    assert path.parent.name == "rerun_cli" and os.access(path, os.X_OK)


def test_a_busy_port_is_a_clear_error() -> None:
    first = RerunServer("127.0.0.1", grpc_port=0, web_port=0).start()
    try:
        clash = RerunServer("127.0.0.1", grpc_port=first.grpc_port or 0, web_port=0)
        with pytest.raises(RerunServerError, match="did not report its ports"):
            clash.start(timeout_s=5.0)
        assert clash.pid is None
    finally:
        first.stop()


def test_stream_serves_live_and_saves(tmp_path: Path) -> None:
    stream = RerunStream(Settings(rerun_port=0, rerun_web_port=0, recordings_dir=tmp_path),
                         rrd_path=tmp_path / "live.rrd", serve=True)
    assert stream.server is not None
    ports = stream.ports
    assert ports["grpc"] and ports["web"]
    assert _listen_addresses(ports["grpc"]) == {"127.0.0.1"}
    stream.handle("/operator/event", OperatorEventMsg(t_ns=0, kind="test", message="hi"), 0)
    stream.close()
    assert stream.server.pid is None
    assert (tmp_path / "live.rrd").stat().st_size > 0


def test_wildcard_hosts_are_linked_by_loopback() -> None:
    assert _url_host("0.0.0.0") == "127.0.0.1"
    assert _url_host("::1") == "[::1]"
    assert _url_host("192.168.1.20") == "192.168.1.20"
