"""Rerun's gRPC proxy and web viewer, bound to the configured host, as a child process.

The SDK's own ``rr.serve_grpc`` / ``rr.serve_web_viewer`` bind 0.0.0.0 with no host option and
cannot be stopped before the process exits (LIBRARIES.md), which is wrong for a field robot.
So we run the CLI binary that ships in the ``rerun_cli`` wheel directly (not the
``venv/bin/rerun`` wrapper, whose child would be orphaned on kill)::

    rerun --serve-web --bind HOST --port GRPC --web-viewer-port WEB

and read the ports it actually bound from its log (port 0 picks free ones). The SDK then
streams to ``rerun+http://HOST:GRPC/proxy`` and a browser opens ``http://HOST:WEB/?url=...``.

The child gets a private config folder with rerun's analytics switched off, so a field robot
does not phone home and the user's own rerun settings are left alone.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import subprocess
import tempfile
import threading
from collections import deque
from pathlib import Path
from urllib.parse import quote

import rerun_cli

log = logging.getLogger(__name__)

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_GRPC_RE = re.compile(r"Listening for gRPC connections on ([^\s:]+|\[[^\]]+\]):(\d+)")
_WEB_RE = re.compile(r"Hosting a web-viewer at https?://([^\s/:]+|\[[^\]]+\]):(\d+)")


class RerunServerError(RuntimeError):
    """The rerun binary is missing, exited early or did not report its ports in time."""


def rerun_binary() -> Path:
    """Path of the rerun CLI binary inside the installed ``rerun_cli`` package."""
    path = Path(rerun_cli.__file__).parent / "rerun"
    if not path.is_file():
        raise RerunServerError(f"rerun binary not found at {path}")
    return path


class RerunServer:
    """A ``rerun --serve-web`` child process on ``host``.

    Parameters
    ----------
    host : str
        Bind address (``settings.host``; 127.0.0.1 by default).
    grpc_port, web_port : int
        Ports of the gRPC proxy and the web viewer; 0 lets the binary pick free ones.
    memory_limit : str
        The proxy buffers everything for late viewers; cap it (rerun's size syntax).
    """

    def __init__(self, host: str = "127.0.0.1", *, grpc_port: int = 0, web_port: int = 0,
                 memory_limit: str = "256MB") -> None:
        self.host = host
        self._want = (int(grpc_port), int(web_port))
        self.memory_limit = memory_limit
        self.grpc_port: int | None = None
        self.web_port: int | None = None
        self._proc: subprocess.Popen[bytes] | None = None
        self._ready = threading.Event()
        self._lines: deque[str] = deque(maxlen=200)
        self._reader: threading.Thread | None = None
        self._config_dir: str | None = None

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def start(self, *, timeout_s: float = 15.0) -> RerunServer:
        """Launch the binary and wait (bounded) until it reports both ports."""
        if self._proc is not None:
            return self
        cmd = [str(rerun_binary()), "--serve-web", "--bind", self.host,
               "--port", str(self._want[0]), "--web-viewer-port", str(self._want[1]),
               "--server-memory-limit", self.memory_limit]
        self._config_dir = tempfile.mkdtemp(prefix="gaitwise-rerun-")
        cfg = Path(self._config_dir) / "rerun"
        cfg.mkdir()
        (cfg / "analytics.json").write_text(json.dumps({
            "analytics_enabled": False, "analytics_id": "gaitwise", "metadata": {},
            "config_file_path": str(cfg / "analytics.json"),
            "data_dir_path": str(cfg / "analytics")}))
        env = {**os.environ, "NO_COLOR": "1", "RUST_LOG": "info", "TELEMETRY_ENABLED": "false",
               "XDG_CONFIG_HOME": self._config_dir, "XDG_DATA_HOME": self._config_dir}
        # A session of its own: Ctrl-C in the terminal reaches only gaitwise, which then
        # flushes the stream to the viewer before it stops the child by its PID.
        self._proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, env=env, start_new_session=True)
        self._reader = threading.Thread(target=self._read, name="rerun-server-log",
                                        daemon=True)
        self._reader.start()
        if not self._ready.wait(timeout_s) or self.grpc_port is None or self.web_port is None:
            tail = "\n".join(self._lines)
            self.stop()
            raise RerunServerError(
                f"rerun --serve-web on {self.host} did not report its ports within "
                f"{timeout_s} s (ports in use?); its output:\n{tail}")
        log.info("rerun viewer at %s", self.viewer_url)
        return self

    def _read(self) -> None:
        """Drain the child's output (a full pipe would block it) and pick out the ports."""
        proc = self._proc
        assert proc is not None and proc.stdout is not None
        for raw in proc.stdout:
            line = _ANSI.sub("", raw.decode("utf-8", "replace")).rstrip()
            self._lines.append(line)
            if m := _GRPC_RE.search(line):
                self.grpc_port = int(m.group(2))
            if m := _WEB_RE.search(line):
                self.web_port = int(m.group(2))
            if self.grpc_port is not None and self.web_port is not None:
                self._ready.set()
        self._ready.set()  # exited: unblock start(), which then reports the output

    @property
    def grpc_url(self) -> str:
        """The SDK's sink address, ``rerun+http://host:port/proxy``."""
        if self.grpc_port is None:
            raise RerunServerError("RerunServer not started")
        return f"rerun+http://{_url_host(self.host)}:{self.grpc_port}/proxy"

    @property
    def viewer_url(self) -> str:
        """The web viewer, already pointed at this server's gRPC proxy."""
        if self.web_port is None:
            raise RerunServerError("RerunServer not started")
        return (f"http://{_url_host(self.host)}:{self.web_port}/"
                f"?url={quote(self.grpc_url, safe='')}")

    def output(self) -> list[str]:
        """The last lines the binary printed (for diagnostics)."""
        return list(self._lines)

    def stop(self, *, timeout_s: float = 5.0) -> None:
        """Terminate the child by its PID (kill it if it does not go), idempotent."""
        proc, self._proc = self._proc, None
        if self._config_dir is not None:
            shutil.rmtree(self._config_dir, ignore_errors=True)
            self._config_dir = None
        if proc is None:
            return
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout_s)
        if proc.stdout is not None:
            proc.stdout.close()
        if self._reader is not None:
            self._reader.join(timeout=1.0)

    def __enter__(self) -> RerunServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _url_host(host: str) -> str:
    """A bind address as a browser can reach it: wildcards become the loopback name."""
    if host in ("0.0.0.0", "", "::"):
        return "127.0.0.1"
    return f"[{host}]" if ":" in host else host
