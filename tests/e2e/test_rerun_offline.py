"""The rerun web viewer the console links to works offline (issue 12).

The page is opened as the console's "rerun" link gives it, and kept open until the viewer
runs and shows the live recording: by then the viewer has made its start-up requests (on
rerun 0.41 without gaitwise's front: Google Fonts, api.github.com, app.rerun.io's examples
manifest and tel.rerun.io's analytics). The conftest's guard aborts and lists every request
that leaves 127.0.0.1, the viewer's and its workers' alike; none may.

Slow (a 43 MB wasm compiled and run in software rendering): bounded waits, no sleeps.
"""

from __future__ import annotations

import re
import time
from typing import Any
from urllib.parse import urlparse

import pytest
from playwright.sync_api import expect

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

VIEWER_S = 240.0  # wasm download, compile and first data under load (2 cores, ~6 workers)
Browser = Any  # conftest.Browser
LiveServer = Any  # conftest.LiveServer


def _until(pred: Any, timeout_s: float, what: str) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.2)
    pytest.fail(f"{what}: not within {timeout_s} s")


def _has_recording(page: Any) -> bool:
    """The viewer has started and holds the gaitwise recording (its Viewer Control state
    names ``Recording:gaitwise:...`` once data arrived)."""
    raw = page.evaluate("() => window._handle ? Array.from(window._handle.viewer_state())"
                        " : null")
    return raw is not None and b"Recording:gaitwise" in bytes(raw)


def test_the_rerun_viewer_asks_nothing_outside_127_0_0_1(browser: Browser,
                                                          live_server: LiveServer) -> None:
    console = browser.new_page(block_origin=live_server.viser_origin)
    console.goto(f"{live_server.base_url}/", wait_until="domcontentloaded")
    link = console.locator("#rerun-link")
    expect(link).to_be_visible(timeout=60_000)
    url = link.get_attribute("href")
    assert url and urlparse(url).hostname == "127.0.0.1", url
    console.close()

    viewer = browser.new_page()
    response = viewer.goto(url, wait_until="domcontentloaded")
    assert response is not None and response.ok
    # The page itself: no web fonts, and a policy that keeps the wasm's own fetches local.
    html = viewer.content()
    assert not re.search(r"fonts\.(googleapis|gstatic)\.com", html)
    csp = response.headers.get("content-security-policy", "")
    assert "connect-src 'self'" in csp, csp
    _until(lambda: _has_recording(viewer), VIEWER_S, "the rerun viewer showing the live run")
    assert browser.outside == [], browser.outside
    # On a software rasterizer the page draws at half resolution (rerun_front._RENDER_SCALE).
    scale, renderer = viewer.evaluate("""() => {
        const gl = document.createElement("canvas").getContext("webgl2");
        const info = gl && gl.getExtension("WEBGL_debug_renderer_info");
        return [window.gaitwiseRenderScale,
                gl ? String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL
                                                 : gl.RENDERER)) : ""];
    }""")
    software = bool(re.search(r"swiftshader|llvmpipe|softpipe|software", renderer, re.I))
    assert scale == (0.5 if software else 1), (scale, renderer)
