"""Rerun's gRPC proxy and web viewer, bound to the configured host, as a child process.

The SDK's own ``rr.serve_grpc`` / ``rr.serve_web_viewer`` bind 0.0.0.0 with no host option and
cannot be stopped before the process exits (LIBRARIES.md), which is wrong for a field robot.
So we run the CLI binary that ships in the ``rerun_cli`` wheel directly (not the
``venv/bin/rerun`` wrapper, whose child would be orphaned on kill)::

    rerun --serve-web --bind HOST --port GRPC --web-viewer-port WEB

and read the ports it actually bound from its log (port 0 picks free ones). The SDK then
streams to ``rerun+http://HOST:GRPC/proxy`` and a browser opens ``http://HOST:WEB/?url=...``.

The child gets a private config folder with rerun's analytics switched off (and
``RERUN_ANALYTICS=0`` in its environment only), so a field robot does not phone home and the
user's own rerun settings are left alone.

The web viewer runs in the browser, and there it reached outside by itself (checked in
headless Chromium, rerun 0.41): Google Fonts from its ``index.html``, api.github.com (update
check), app.rerun.io (examples manifest) and tel.rerun.io (its analytics: the wasm build posts
them with no switch to turn them off, ``re_analytics/src/web/pipeline.rs``). So the browser is
not sent to the child's own web server: ``ViewerFront`` (``backend/viz/rerun_front.py``, a
small HTTP server of ours on the web port) serves the child's viewer files with the page
rewritten (no font links; no welcome screen; the update check off; a local, empty examples
manifest) and a Content-Security-Policy that lets the page talk to its own origin and the
gRPC port only, so whatever else the wasm tries never leaves the browser. The child's own web
server listens on a free port of ``host`` that nothing links to.

The child dies with gaitwise, also on ``kill -9`` (``backend/viz/processes.py``: the
parent-death signal). Its environment names the gaitwise process that started it
(``GAITWISE_RERUN_OWNER``), so a rerun left over on our port by a gaitwise that died anyway
(an older version, another OS) is recognised, stopped and replaced with one line on stderr;
a port held by anything else is an error that says by what and which flag picks another.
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
import time
from collections import deque
from pathlib import Path
from urllib.parse import quote

import rerun_cli

from backend.viz import processes
from backend.viz.rerun_front import ViewerFront

log = logging.getLogger(__name__)

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_GRPC_RE = re.compile(r"Listening for gRPC connections on ([^\s:]+|\[[^\]]+\]):(\d+)")
_WEB_RE = re.compile(r"Hosting a web-viewer at https?://([^\s/:]+|\[[^\]]+\]):(\d+)")


OWNER_ENV = "GAITWISE_RERUN_OWNER"
_CONFIG_PREFIX = "gaitwise-rerun-"
_PORT_FLAGS = {"gRPC": "--rerun-port (GAITWISE_RERUN_PORT)",
               "web viewer": "--rerun-web-port (GAITWISE_RERUN_WEB_PORT)"}


class RerunServerError(RuntimeError):
    """The rerun binary is missing, exited early, did not report its ports in time, or a
    port it needs is held by another program."""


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
        self._child_web_port: int | None = None
        self._front: ViewerFront | None = None

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def start(self, *, timeout_s: float = 15.0) -> RerunServer:
        """Launch the binary and wait (bounded) until it reports both ports."""
        if self._proc is not None:
            return self
        for what, port in zip(_PORT_FLAGS, self._want, strict=True):
            if port:
                self._free_port(what, port)
        cmd = [str(rerun_binary()), "--serve-web", "--bind", self.host,
               "--port", str(self._want[0]), "--web-viewer-port", "0",
               "--server-memory-limit", self.memory_limit]
        self._config_dir = tempfile.mkdtemp(prefix=_CONFIG_PREFIX)
        cfg = Path(self._config_dir) / "rerun"
        cfg.mkdir()
        (cfg / "analytics.json").write_text(json.dumps({
            "analytics_enabled": False, "analytics_id": "gaitwise", "metadata": {},
            "config_file_path": str(cfg / "analytics.json"),
            "data_dir_path": str(cfg / "analytics")}))
        env = {**os.environ, "NO_COLOR": "1", "RUST_LOG": "info", "TELEMETRY_ENABLED": "false",
               "RERUN_ANALYTICS": "0",
               "XDG_CONFIG_HOME": self._config_dir, "XDG_DATA_HOME": self._config_dir,
               OWNER_ENV: str(os.getpid())}
        # A session of its own: Ctrl-C in the terminal reaches only gaitwise, which then
        # flushes the stream to the viewer before it stops the child by its PID. It dies
        # with gaitwise however gaitwise ends (processes.spawn).
        self._proc = processes.spawn(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, env=env, start_new_session=True)
        self._reader = threading.Thread(target=self._read, name="rerun-server-log",
                                        daemon=True)
        self._reader.start()
        if not self._ready.wait(timeout_s) or self.grpc_port is None or \
                self._child_web_port is None:
            tail = "\n".join(self._lines)
            self.stop()
            raise RerunServerError(
                f"rerun --serve-web on {self.host} did not report its ports within "
                f"{timeout_s} s (ports in use?); its output:\n{tail}")
        try:
            self._front = ViewerFront(self.host, self._want[1], upstream_port=self._child_web_port,
                                      grpc_port=self.grpc_port).start()
        except OSError as exc:
            self.stop()
            raise RerunServerError(
                f"rerun web viewer port {self._want[1]} on {self.host}: {exc.strerror or exc}; "
                f"choose a free one with {_PORT_FLAGS['web viewer']}") from None
        self.web_port = self._front.port
        log.info("rerun viewer at %s", self.viewer_url)
        return self

    def _free_port(self, what: str, port: int) -> None:
        """Make ``port`` free for the child: replace a stale rerun of ours, else say who has it.

        Stale: a rerun started by gaitwise (our marker in its environment) whose gaitwise is
        gone — it was re-parented, or (older versions, no marker) its parent is not gaitwise.
        """
        if not processes.port_in_use(self.host, port):
            return
        holders = [processes.process_info(pid) for pid in processes.port_holders(port)]
        flag = _PORT_FLAGS[what]
        if not holders:
            raise RerunServerError(
                f"rerun {what} port {port} on {self.host} is in use by another program; "
                f"choose a free one with {flag}")
        for info in holders:
            if not _is_stale_rerun(info):
                owned = OWNER_ENV in info.environ or _CONFIG_PREFIX in info.environ.get(
                    "XDG_CONFIG_HOME", "")
                who = ("the rerun of another running gaitwise "
                       f"(pid {info.environ.get(OWNER_ENV, info.ppid)})" if owned
                       else info.describe())
                raise RerunServerError(
                    f"rerun {what} port {port} on {self.host} is in use by {who}; choose "
                    f"a free one with {flag}")
        for info in holders:
            if not processes.terminate(info.pid):
                raise RerunServerError(
                    f"rerun {what} port {port}: could not stop the stale rerun (pid "
                    f"{info.pid}) holding it; stop it by hand or choose a port with {flag}")
        log.warning("gaitwise: replaced a stale rerun (pid %s) left on port %s by a gaitwise "
                    "that is gone", ", ".join(str(i.pid) for i in holders), port)
        deadline = time.monotonic() + 5.0
        while processes.port_in_use(self.host, port) and time.monotonic() < deadline:
            time.sleep(0.05)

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
                self._child_web_port = int(m.group(2))
            if self.grpc_port is not None and self._child_web_port is not None:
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
        front, self._front = self._front, None
        if front is not None:
            front.stop()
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


def _is_stale_rerun(info: processes.ProcessInfo) -> bool:
    """A rerun started by gaitwise whose gaitwise is gone (see ``RerunServer._free_port``)."""
    env = info.environ
    if OWNER_ENV not in env and _CONFIG_PREFIX not in env.get("XDG_CONFIG_HOME", ""):
        return False
    owner = env.get(OWNER_ENV)
    if owner is not None:
        return not owner.isdigit() or int(owner) != info.ppid or not processes.alive(info.ppid)
    parent = processes.process_info(info.ppid)
    return not processes.alive(info.ppid) or not parent.comm.startswith(("python", "gaitwise"))


def _url_host(host: str) -> str:
    """A bind address as a browser can reach it: wildcards become the loopback name."""
    if host in ("0.0.0.0", "", "::"):
        return "127.0.0.1"
    return f"[{host}]" if ":" in host else host
