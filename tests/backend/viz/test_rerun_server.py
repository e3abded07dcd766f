"""The rerun web viewer child process: bound to the configured host, stopped by its PID."""

from __future__ import annotations

import logging
import os
import socket
import subprocess
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from backend.core.schemas import OperatorEventMsg
from backend.core.settings import Settings
from backend.viz import processes
from backend.viz.rerun_front import SOFTWARE_RENDER_SCALE, rewrite_index
from backend.viz.rerun_server import (
    OWNER_ENV,
    RerunServer,
    RerunServerError,
    _url_host,
    rerun_binary,
)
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


def test_a_port_held_by_another_running_console_is_a_clear_error() -> None:
    first = RerunServer("127.0.0.1", grpc_port=0, web_port=0).start()
    try:
        clash = RerunServer("127.0.0.1", grpc_port=first.grpc_port or 0, web_port=0)
        # Its owner (this process) is alive: not stale, so it is left alone and named.
        with pytest.raises(RerunServerError, match=r"another running gaitwise .*--rerun-port"):
            clash.start(timeout_s=5.0)
        assert clash.pid is None
        assert first.pid is not None and processes.alive(first.pid)
    finally:
        first.stop()


def test_a_port_held_by_another_program_names_it_and_the_flag() -> None:
    with socket.socket() as other:
        other.bind(("127.0.0.1", 0))
        other.listen()
        port = other.getsockname()[1]
        clash = RerunServer("127.0.0.1", grpc_port=0, web_port=port)
        with pytest.raises(RerunServerError,
                           match=rf"port {port} .* in use by .*pid {os.getpid()}.*"
                                 r"--rerun-web-port"):
            clash.start(timeout_s=5.0)
        assert clash.pid is None


def test_a_stale_rerun_on_our_port_is_replaced(caplog: pytest.LogCaptureFixture) -> None:
    """A rerun a dead gaitwise left behind (its owner marker names a process that is not
    its parent) is stopped, and ours starts on the same port."""
    grpc = _free_port()
    env = {**os.environ, OWNER_ENV: "999999999"}
    stale = subprocess.Popen(
        [str(rerun_binary()), "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc),
         "--web-viewer-port", "0"], env=env, stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(200):  # bounded: until the stale one listens
            if processes.port_in_use("127.0.0.1", grpc):
                break
            time.sleep(0.05)
        assert processes.port_holders(grpc) == [stale.pid]
        with caplog.at_level(logging.WARNING), \
                RerunServer("127.0.0.1", grpc_port=grpc, web_port=0) as ours:
            assert stale.wait(timeout=10) is not None
            assert ours.grpc_port == grpc and processes.port_holders(grpc) == [ours.pid]
        assert [r.getMessage() for r in caplog.records if "stale rerun" in r.getMessage()] == [
            f"gaitwise: replaced a stale rerun (pid {stale.pid}) left on port {grpc} by a "
            "gaitwise that is gone"]
    finally:
        if stale.poll() is None:
            stale.kill()
            stale.wait()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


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


def test_the_viewer_page_is_served_offline() -> None:
    """Issue 12: the browser gets the viewer from our front: no font links, no welcome
    screen or update check, a policy that keeps its fetches on the page's own origin and the
    gRPC port; the viewer's files are passed through; bad requests get a clear status."""
    server = RerunServer("127.0.0.1", grpc_port=0, web_port=0).start()
    try:
        base = f"http://127.0.0.1:{server.web_port}"
        with urllib.request.urlopen(server.viewer_url, timeout=10) as r:
            page = r.read().decode()
            csp = r.headers["Content-Security-Policy"]
        assert "fonts.googleapis.com" not in page and "fonts.gstatic.com" not in page
        assert "hide_welcome_screen: true" in page
        assert "check_for_updates_on_startup: false" in page
        assert "connect-src 'self'" in csp and f":{server.grpc_port}" in csp
        assert "default-src 'self'" in csp
        with urllib.request.urlopen(f"{base}/examples_manifest.json", timeout=10) as r:
            assert r.read() == b"[]"
        with urllib.request.urlopen(f"{base}/re_viewer.js", timeout=10) as r:
            assert r.status == 200 and b"WebHandle" in r.read()
            assert "Content-Security-Policy" in r.headers
        for bad, status in (("/../etc/passwd", 400), ("/%2e%2e/x", 400)):
            with pytest.raises(urllib.error.HTTPError) as err:
                urllib.request.urlopen(base + bad, timeout=10)
            assert err.value.code == status, bad
        req = urllib.request.Request(base + "/", data=b"x", method="POST")
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(req, timeout=10)
        assert err.value.code == 501
    finally:
        server.stop()


def test_rewriting_the_viewer_page_says_what_it_could_not_rewrite() -> None:
    html, missing = rewrite_index('<html><link href="https://fonts.googleapis.com/css2?x" '
                                  'rel="stylesheet" /><body></body></html>')
    assert "googleapis" not in html
    assert missing == ["head", "hide_welcome_screen", "manifest_url"]


def test_the_viewer_page_draws_at_a_lower_resolution_on_a_software_rasterizer() -> None:
    """Issue 12: in software rendering the viewer's frames cost in proportion to its pixels
    and it takes in data only between frames; the page lowers its resolution there (the
    script runs first in <head>, before the viewer reads devicePixelRatio)."""
    html, missing = rewrite_index('<html><head lang="en"><script src="re_viewer.js"></script>'
                                  "</head><body></body></html>")
    head = html.index('<head lang="en">')
    script = html.index("devicePixelRatio")
    assert head < script < html.index("re_viewer.js")
    assert "swiftshader|llvmpipe" in html and f"scale = {SOFTWARE_RENDER_SCALE};" in html
    assert "head" not in missing
