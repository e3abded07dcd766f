"""A real console server (uvicorn in a thread on 127.0.0.1, port 0) and a headless Chromium.

The browser is Debian's chromium driven by Playwright (Playwright's own browser download
does not work here; ``make test`` installs chromium). Every request leaving 127.0.0.1 is
aborted and remembered, so a test can assert that the console loads nothing from outside.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass, field
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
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


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Under pytest-xdist (``make test`` runs ``-n 2 --dist loadgroup``) every browser test
    goes to one worker: they share one Chromium (the session's ``chromium``), and two would
    not fit beside the other worker on a 2-core machine."""
    here = Path(__file__).parent
    for item in items:
        if item.path.is_relative_to(here):
            item.add_marker(pytest.mark.xdist_group("browser"))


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
def serve(tmp_path_factory: pytest.TempPathFactory, models_dir: Path, *, course: str = "beach",
          sinks: bool = True, **overrides: Any) -> Iterator[LiveServer]:
    """The real app on the simulator running ``course`` (real time, 50 Hz).

    ``sinks``: also the recorder, viser and rerun on free ports (False: the console alone,
    lighter on this 2-core machine for a test that only drives the controls).
    ``models_dir`` holds the default model (the session's ``default_model_dir``), so no
    server trains its own. ``overrides``: more settings, e.g. ``source="robot",
    connect=[...]`` for the live robot link.
    """
    import uvicorn

    from backend.api.app import create_app
    from backend.core.settings import Settings

    recordings = tmp_path_factory.mktemp("recordings")
    # stall_timeout_s: on a loaded CI machine the simulator thread can miss half a second,
    # and a stall halts the legs; these tests drive the console, not stall handling (the
    # runtime tests cover that), so a scheduling hiccup must not halt the robot under them.
    settings = Settings(host="127.0.0.1", port=0, viser_port=0, rerun_port=0, rerun_web_port=0,
                        token=TOKEN, course=course, seed=0, recordings_dir=recordings,
                        models_dir=models_dir, record=sinks, viser=sinks, rerun=sinks,
                        lease_timeout_s=30.0, stall_timeout_s=3.0, state_rate_hz=20.0,
                        **overrides)
    app = create_app(settings)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning",
                                           lifespan="on"))
    thread = threading.Thread(target=server.run, name="uvicorn-e2e", daemon=True)
    thread.start()
    deadline = time.monotonic() + 120  # bounded: the lifespan loads the model, starts sinks
    while not server.started and thread.is_alive() and time.monotonic() < deadline:
        time.sleep(0.05)
    if not server.started:
        _free_to_stop(server, thread)
        pytest.fail("the console server did not start within 120 s")
    port = server.servers[0].sockets[0].getsockname()[1]
    base = f"http://127.0.0.1:{port}"
    for _ in range(600):  # bounded: viser and rerun start alongside the loop
        with urllib.request.urlopen(f"{base}/api/v1/health", timeout=30) as r:
            health = json.load(r)
        if not health.get("starting"):
            break
        time.sleep(0.1)
    live = LiveServer(base, TOKEN, app, recordings, health)
    try:
        yield live
    finally:
        _free_to_stop(server, thread)


@pytest.fixture(scope="module")
def live_server(tmp_path_factory: pytest.TempPathFactory,
                default_model_dir: Path) -> Iterator[LiveServer]:
    """The real app (simulator on the beach course, recorder, viser and rerun), shared by
    the tests of a module that only watch it: none takes the lease, commands anything
    that is accepted, stops the recording or loads a replay (those use ``fresh_server``
    or ``console_server``), so their order does not matter."""
    with serve(tmp_path_factory, default_model_dir, course="beach") as live:
        yield live


@pytest.fixture
def fresh_server(tmp_path_factory: pytest.TempPathFactory,
                 default_model_dir: Path) -> Iterator[LiveServer]:
    """A new server with every sink for one test that changes it (lease, recording, source),
    starting at the beginning of the beach course."""
    with serve(tmp_path_factory, default_model_dir, course="beach") as live:
        yield live


@pytest.fixture
def console_server(tmp_path_factory: pytest.TempPathFactory,
                   default_model_dir: Path) -> Iterator[LiveServer]:
    """The console alone (no recorder, viser or rerun) on a new beach run, for one test that
    drives the controls: no lease held, auto, walking on concrete."""
    with serve(tmp_path_factory, default_model_dir, course="beach", sinks=False) as live:
        yield live


@pytest.fixture
def surf_drill_server(tmp_path_factory: pytest.TempPathFactory,
                      default_model_dir: Path) -> Iterator[LiveServer]:
    """The console alone on the ``surf-drill`` course: the surf is ~5 s of wet sand away.

    Function-scoped so that its simulator stops when the test ends.
    """
    with serve(tmp_path_factory, default_model_dir, course="surf-drill", sinks=False) as live:
        yield live


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def robot_console_server(tmp_path_factory: pytest.TempPathFactory, default_model_dir: Path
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
        with serve(tmp_path_factory, default_model_dir, sinks=False, source="robot",
                   connect=[f"tcp/127.0.0.1:{port}"]) as live:
            yield proc, live
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


@dataclass
class Browser:
    """One test's view of the shared Chromium: its own tabs (closed when the test ends, so
    no console of an earlier test keeps streaming state on this 2-core machine) and the
    requests to outside 127.0.0.1 made while it ran."""

    context: object
    # (url, asked by the console page itself rather than an embedded view)
    outside: list[tuple[str, bool]] = field(default_factory=list)
    pages: list[Any] = field(default_factory=list)

    def new_page(self, *, block_origin: str | None = None) -> Any:
        """A new tab; requests to ``block_origin`` are aborted.

        The embedded viser view renders WebGL in software (SwiftShader) in the console's own
        renderer process and starves it on this 2-core machine, so interaction tests block
        it (the iframe is still there) and one test looks at the page with the view loaded.
        """
        page = self.context.new_page()  # type: ignore[attr-defined]
        self.pages.append(page)
        if block_origin:
            page.route(f"{block_origin}/**", lambda route: route.abort())
        return page

    def close(self) -> None:
        for page in self.pages:
            with contextlib.suppress(Exception):  # already closed, or the browser is gone
                page.close()
        self.pages.clear()


@dataclass
class _Chromium:
    context: object
    current: Browser | None = None


@pytest.fixture(scope="module")
def chromium(tmp_path_factory: pytest.TempPathFactory) -> Iterator[_Chromium]:
    """A fresh-profile headless Chromium for the browser tests; requests to anything but
    127.0.0.1 are aborted and listed on the running test's ``Browser``.

    One per module, not per session: Playwright's sync API keeps an asyncio loop running in
    the main thread while it is open, and every later test's ``asyncio.run`` then fails
    ("cannot be called from a running event loop": tests/backend/test_hub.py after the
    browser tests, as pytest-xdist may order them). ("package" scope would be the session
    here: tests/e2e is not a package.) A launch costs a second or two.
    """
    if shutil.which("chromium") is None and not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: run `make browser` (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    # A page screenshot first waits for document.fonts.ready in the page's renderer; with the
    # software-GL view starving that renderer under load the wait itself timed out (issue 9
    # §4). The console asks for system fonts only (test_console_static checks: no
    # @font-face), so there is nothing to wait for. Read by the Playwright driver process
    # started below.
    os.environ.setdefault("PW_TEST_SCREENSHOT_NO_FONTS_READY", "1")
    profile = tmp_path_factory.mktemp("chromium-profile")
    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(profile), executable_path=CHROMIUM, headless=True, args=LAUNCH_ARGS,
            viewport={"width": 1280, "height": 800})
        shared = _Chromium(context)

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
                if shared.current is not None:
                    shared.current.outside.append((url, main))
                route.abort()  # type: ignore[attr-defined]

        context.route("**/*", guard)
        try:
            yield shared
        finally:
            context.close()


@pytest.fixture
def browser(chromium: _Chromium) -> Iterator[Browser]:
    """The shared Chromium, seen by one test (its tabs, its outside requests)."""
    b = Browser(chromium.context)
    chromium.current = b
    try:
        yield b
    finally:
        b.close()
        chromium.current = None


class _QuietStatic(SimpleHTTPRequestHandler):
    def log_message(self, *args: Any) -> None:  # no request log on the test's stderr
        pass


@pytest.fixture
def static_console() -> Iterator[str]:
    """The console's static files from a plain local HTTP server (no backend): a test routes
    /api/v1 and /ws itself (``FakeBackend`` in test_console_v2.py).

    ``GAITWISE_E2E_CONSOLE=DIR`` serves another console instead (e.g. an older one checked
    out from git, to see that a bug's test fails on it)."""
    folder = os.environ.get("GAITWISE_E2E_CONSOLE") or str(ROOT / "console")
    handler = functools.partial(_QuietStatic, directory=folder)
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.1},
                              daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)
