"""A real console server (uvicorn in a thread on 127.0.0.1, port 0) and a headless Chromium.

The browser is Debian's chromium driven by Playwright (Playwright's own browser download
does not work here; ``make test`` installs chromium). Every request leaving 127.0.0.1 is
aborted and remembered, so a test can assert that the console loads nothing from outside.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import pytest

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"
LAUNCH_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
               "--disable-component-update", "--disable-sync", "--no-first-run"]
TOKEN = "e2e-operator-token"
ARTIFACTS = Path(__file__).parent / "artifacts"  # git-ignored


@dataclass
class LiveServer:
    base_url: str
    token: str
    app: object
    recordings_dir: Path
    health: dict[str, Any]

    @property
    def viser_origin(self) -> str | None:
        url = self.health.get("viser_url")
        if not url:
            return None
        u = urlparse(url)
        return f"{u.scheme}://{u.netloc}"


def _free_to_stop(server: object, thread: threading.Thread) -> None:
    server.should_exit = True  # type: ignore[attr-defined]
    thread.join(timeout=20)


@contextlib.contextmanager
def serve(tmp_path_factory: pytest.TempPathFactory, *, course: str = "beach",
          sinks: bool = True, **overrides: Any) -> Iterator[LiveServer]:
    """The real app on the simulator running ``course`` (real time, 50 Hz).

    ``sinks``: also the recorder, viser and rerun on free ports (False: the console alone,
    lighter on this 2-core machine for a test that only drives the controls). ``overrides``:
    more settings, e.g. ``source="robot", connect=[...]`` for the live robot link.
    """
    import uvicorn

    from backend.api.app import create_app
    from backend.core.settings import Settings

    recordings = tmp_path_factory.mktemp("recordings")
    # The console's default model comes from the per-user cache that `gaitwise serve` uses
    # (keyed by its recipe): trained once per machine (~10 s), then loaded.
    settings = Settings(host="127.0.0.1", port=0, viser_port=0, rerun_port=0, rerun_web_port=0,
                        token=TOKEN, course=course, seed=0, recordings_dir=recordings,
                        record=sinks, viser=sinks, rerun=sinks, lease_timeout_s=30.0,
                        state_rate_hz=20.0, **overrides)
    app = create_app(settings)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning",
                                           lifespan="on"))
    thread = threading.Thread(target=server.run, name="uvicorn-e2e", daemon=True)
    thread.start()
    for _ in range(600):  # bounded wait: up to ~60 s for the lifespan (pipeline, sinks)
        if server.started or not thread.is_alive():
            break
        time.sleep(0.1)
    if not server.started:
        _free_to_stop(server, thread)
        pytest.fail("the console server did not start")
    port = server.servers[0].sockets[0].getsockname()[1]
    base = f"http://127.0.0.1:{port}"
    with urllib.request.urlopen(f"{base}/api/v1/health", timeout=10) as r:
        health = json.load(r)
    live = LiveServer(base, TOKEN, app, recordings, health)
    try:
        yield live
    finally:
        _free_to_stop(server, thread)


@pytest.fixture(scope="module")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    """The real app (simulator on the beach course, recorder, viser and rerun)."""
    with serve(tmp_path_factory, course="beach") as live:
        yield live


@pytest.fixture(scope="module")
def console_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    """The console alone on the beach course (no recorder, viser or rerun): for tests that
    only drive the page and its commands."""
    with serve(tmp_path_factory, course="beach", sinks=False) as live:
        yield live


@pytest.fixture
def surf_drill_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    """The console alone on the ``surf-drill`` course: the surf is ~5 s of wet sand away.

    Function-scoped so that its simulator stops when the test ends.
    """
    with serve(tmp_path_factory, course="surf-drill", sinks=False) as live:
        yield live


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def robot_console_server(tmp_path_factory: pytest.TempPathFactory
                         ) -> Iterator[tuple[subprocess.Popen[str], LiveServer]]:
    """robot-sim as its own process on a free loopback port, and the console on it
    (``source=robot``, no recorder, viser or rerun)."""
    port = _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "backend.cli", "robot-sim", "--listen", f"tcp/127.0.0.1:{port}",
         "--json"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert proc.stdout is not None
        assert json.loads(proc.stdout.readline())["ready"], "robot-sim did not start"
        with serve(tmp_path_factory, sinks=False, source="robot",
                   connect=[f"tcp/127.0.0.1:{port}"]) as live:
            yield proc, live
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


@dataclass
class Browser:
    context: object
    # (url, asked by the console page itself rather than an embedded view)
    outside: list[tuple[str, bool]] = field(default_factory=list)

    def new_page(self, *, block_origin: str | None = None) -> Any:
        """A new tab; requests to ``block_origin`` are aborted.

        The embedded viser view renders WebGL in software (SwiftShader) in the console's own
        renderer process and starves it on this 2-core machine, so interaction tests block
        it (the iframe is still there) and one test looks at the page with the view loaded.
        """
        page = self.context.new_page()  # type: ignore[attr-defined]
        if block_origin:
            page.route(f"{block_origin}/**", lambda route: route.abort())
        return page


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Browser]:
    """A fresh-profile headless Chromium; requests to anything but 127.0.0.1 are aborted."""
    if shutil.which("chromium") is None and not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: run `make browser` (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    profile = tmp_path_factory.mktemp("chromium-profile")
    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(profile), executable_path=CHROMIUM, headless=True, args=LAUNCH_ARGS,
            viewport={"width": 1280, "height": 800})
        b = Browser(context)

        def guard(route: object) -> None:
            url = route.request.url  # type: ignore[attr-defined]
            host = urlparse(url).hostname
            if url.startswith(("data:", "blob:", "about:")) or host in ("127.0.0.1", "localhost"):
                route.continue_()  # type: ignore[attr-defined]
            else:
                try:
                    main = route.request.frame.parent_frame is None  # type: ignore[attr-defined]
                except Exception:  # a worker's request has no frame
                    main = False
                b.outside.append((url, main))
                route.abort()  # type: ignore[attr-defined]

        context.route("**/*", guard)
        try:
            yield b
        finally:
            context.close()
