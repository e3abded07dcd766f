"""The console in a real headless Chromium against the real backend (simulator on the beach).

One operator session, as on the beach: open the console URL with its token, take the lease,
override the gait and watch the state and the audit log follow, enter the surf (walk -> swim,
confirmed because the terrain is still land), halt and resume; a second operator takes the
lease over with a reason. On the short ``surf-drill`` course the real surf entry and exit: in
the surf, neither asks for confirmation. Screenshots at 1280x800 and tablet size go to
tests/e2e/artifacts/. Waits are Playwright expectations (bounded), never wall-clock assertions.

Each test sets up what it needs, so any one passes alone and in any order: a test that takes
the lease, stops the recording or loads a replay gets its own server (``console_server``, or
``fresh_server`` with every sink); the tests that only watch share ``live_server``.
"""

from __future__ import annotations

import json
import re
import time
import urllib.error
import urllib.request
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import Error as PlaywrightError
from playwright.sync_api import Page, expect

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

WAIT_MS = 20_000
# The embedded 3D view renders in software GL inside the console's renderer process: on a
# loaded 2-core machine its first frames (scripts, shaders) take tens of seconds. Bounded.
VIEW_MS = 120_000
SHOT_MS = 30_000  # a screenshot waits for the next composited frame; an artifact
ARTIFACTS = Path(__file__).parent / "artifacts"  # git-ignored
Browser = Any  # conftest.Browser
LiveServer = Any  # conftest.LiveServer


class ArtifactWarning(UserWarning):
    """A screenshot (an artifact, not a check) could not be taken."""


def _open_console(browser: Browser, live: LiveServer, *, token: bool = True,
                  with_view: bool = False, init_script: str | None = None) -> Page:
    page = browser.new_page(block_origin=None if with_view else live.viser_origin)
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.errors = errors  # type: ignore[attr-defined]
    if init_script:
        page.add_init_script(init_script)  # runs in every frame, the embedded view's too
    url = live.base_url + (f"/?token={live.token}" if token else "/")
    page.goto(url, wait_until="domcontentloaded")
    expect(page.locator("#conn")).to_have_text(re.compile(r"^live"), timeout=WAIT_MS)
    return page


def _screenshot(page: Page, name: str) -> None:
    """Save a picture for people to look at: an artifact, never a check.

    Under load the software-GL view can starve the page's renderer so that the screenshot
    (which waits for a composited frame) times out; that must not fail the test, whose
    assertions are the expectations around it. A missing picture leaves a note beside
    where it would have been and a warning in the summary. CSS animations are stopped and
    the wait is bounded; the font wait is switched off in conftest (system fonts only).
    """
    ARTIFACTS.mkdir(exist_ok=True)
    path = ARTIFACTS / name
    try:
        page.screenshot(path=str(path), animations="disabled", timeout=SHOT_MS)
    except PlaywrightError as exc:
        first_line = (str(exc).splitlines() or [type(exc).__name__])[0]
        path.with_suffix(".missing.txt").write_text(f"{first_line}\n")
        warnings.warn(f"screenshot {name} not taken: {first_line}", ArtifactWarning,
                      stacklevel=2)
    else:
        path.with_suffix(".missing.txt").unlink(missing_ok=True)


def _until(pred: Callable[[], Any], timeout_s: float, what: str) -> Any:
    """Poll ``pred`` until it is truthy (returns it); fail after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.05)
    pytest.fail(f"{what}: not within {timeout_s} s")


def _api(live: LiveServer, path: str, body: dict[str, Any] | None = None, *,
         lease_id: str | None = None) -> tuple[int, Any]:
    """POST (or GET without a body) to the API as a script would: (status, JSON body)."""
    headers = {"Authorization": f"Bearer {live.token}", "Content-Type": "application/json"}
    if lease_id:
        headers["X-Lease-Id"] = lease_id
    req = urllib.request.Request(
        f"{live.base_url}/api/v1{path}", headers=headers,
        method="GET" if body is None else "POST",
        data=None if body is None else json.dumps(body).encode())
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, json.load(r)
    except urllib.error.HTTPError as exc:
        return exc.code, json.load(exc)


def _log(page: Page):  # noqa: ANN202 - a Playwright locator
    return page.locator("#log li")


def _assert_offline(browser: Browser) -> None:
    """The console page itself asked for nothing outside 127.0.0.1 (the guard aborted and
    listed every such request; embedded views are judged by their own tests)."""
    assert [url for url, main in browser.outside if main] == []


def test_operator_session(browser: Browser, console_server: LiveServer) -> None:
    page = _open_console(browser, console_server)

    # Watching works without the lease: state flows (a new run: still on the land).
    expect(page.locator("#source")).to_contain_text("sim:beach")
    expect(page.locator("#gait-now")).not_to_have_text("?", timeout=WAIT_MS)
    expect(page.locator("#terrain-truth")).to_have_text(re.compile(r"concrete|grass"))
    expect(page.locator("#override-send")).to_be_disabled()

    # Take the lease.
    page.fill("#operator", "alice")
    page.click("#lease-take")
    expect(page.locator("#lease-status")).to_have_text("you hold the lease", timeout=WAIT_MS)
    expect(page.locator("#override-send")).to_be_enabled()

    # Override the gait with a reason and an expiry: state and audit follow.
    start_gait = page.locator("#gait-now").inner_text()
    target = "D" if start_gait != "D" else "C"
    page.select_option("#override-gait", target)
    page.fill("#override-reason", "e2e: try the wet-sand gait")
    page.fill("#override-expires", "600")
    page.click("#override-send")
    expect(page.locator("#gait-now")).to_have_text(target, timeout=WAIT_MS)
    expect(page.locator("#control-now")).to_have_text("override")
    expect(page.locator("#countdown")).to_be_visible()
    expect(page.locator("#countdown-s")).to_have_text(re.compile(r"^\d+\.\d$"))
    audit = _log(page).filter(has_text="alice: override")
    expect(audit.first).to_contain_text("accepted", timeout=WAIT_MS)
    expect(audit.first).to_contain_text(f"→ override:{target}")
    expect(audit.first).to_contain_text("e2e: try the wet-sand gait")

    # A gait the model has no classifier for (the simulated one has A-D): accepted, and the
    # notice says that the terrain is not identified while it walks; then back.
    page.select_option("#override-gait", "speed_0.2")
    page.click("#override-send")
    expect(page.locator("#notices")).to_contain_text(
        "override to speed_0.2: accepted, but the model has no classifier for gait speed_0.2",
        timeout=WAIT_MS)
    expect(page.locator("#gait-now")).to_have_text("speed_0.2", timeout=WAIT_MS)
    page.select_option("#override-gait", target)
    page.click("#override-send")
    expect(page.locator("#gait-now")).to_have_text(target, timeout=WAIT_MS)

    # Surf entry: the terrain is still land, so the server asks for confirmation first.
    expect(page.locator("#surf-exit")).to_be_disabled()
    page.click("#surf-enter")
    dialog = page.locator("#confirm")
    expect(dialog).to_be_visible(timeout=WAIT_MS)
    expect(page.locator("#confirm-text")).to_contain_text("not surf or water")
    expect(page.locator("#confirm-text")).to_contain_text("Do it anyway?")
    _screenshot(page, "console_confirm_swim.png")
    page.click("#confirm-ok")
    expect(page.locator("#mode-now")).to_have_text("swim", timeout=WAIT_MS)
    expect(page.locator("#gait-now")).to_have_text(re.compile(r"^swim"))
    expect(page.locator("#surf-exit")).to_be_enabled()
    expect(page.locator("#surf-enter")).to_be_disabled()
    expect(_log(page).filter(has_text="alice: mode").filter(has_text="REFUSED 409").first
           ).to_be_visible()
    expect(_log(page).filter(has_text="alice: mode").filter(has_text="accepted").first
           ).to_be_visible(timeout=WAIT_MS)

    _screenshot(page, "console_session_swim.png")

    # Halt is always there and always accepted; resume brings the override back.
    page.click("#halt")
    expect(page.locator("#control-now")).to_have_text("halted", timeout=WAIT_MS)
    expect(page.locator("#resume")).to_be_visible()
    page.click("#resume")
    expect(page.locator("#control-now")).to_have_text("override", timeout=WAIT_MS)

    # Surf exit back to walking, then auto.
    page.click("#surf-exit")
    expect(page.locator("#mode-now")).to_have_text("walk", timeout=WAIT_MS)
    page.click("#auto-send")
    expect(page.locator("#control-now")).to_have_text("auto", timeout=WAIT_MS)

    assert page.errors == []  # type: ignore[attr-defined]
    _assert_offline(browser)


def test_second_operator_takes_over_with_reason(browser: Browser,
                                               console_server: LiveServer) -> None:
    # Someone (here: a script) holds the lease; bob must force it with a reason.
    status, body = _api(console_server, "/control/lease", {"operator": "carol"})
    assert status == 200 and body["result"]["lease_id"], body
    page = _open_console(browser, console_server)
    expect(page.locator("#lease-status")).to_have_text("held by carol", timeout=WAIT_MS)
    expect(page.locator("#override-send")).to_be_disabled()
    page.fill("#operator", "bob")
    page.click("#lease-take")
    expect(page.locator("#confirm")).to_be_visible(timeout=WAIT_MS)
    expect(page.locator("#confirm-title")).to_contain_text("carol")
    page.fill("#confirm-reason", "carol went for lunch")
    page.click("#confirm-ok")
    expect(page.locator("#lease-status")).to_have_text("you hold the lease", timeout=WAIT_MS)
    expect(_log(page).filter(has_text="bob took the control lease from carol").first
           ).to_be_visible(timeout=WAIT_MS)
    assert page.errors == []  # type: ignore[attr-defined]


def test_watch_only_without_token_and_tablet_layout(browser: Browser,
                                                    live_server: LiveServer) -> None:
    page = _open_console(browser, live_server, token=False)
    # Watching works without the token: state flows, the 3D view and rerun are linked.
    expect(page.locator("#source")).to_contain_text("sim:beach")
    expect(page.locator("#gait-now")).not_to_have_text("?", timeout=WAIT_MS)
    expect(page.locator("#viser-frame")).to_have_attribute(
        "src", re.compile(r"^http://127\.0\.0\.1:\d+"), timeout=WAIT_MS)
    expect(page.locator("#rerun-link")).to_have_attribute("href", re.compile(r"url=rerun"))
    page.set_viewport_size({"width": 1024, "height": 768})
    expect(page.locator("#notices")).to_contain_text("watching only")
    # Without a token HALT is disabled and says why (never a 401 after pressing) ...
    expect(page.locator("#halt")).to_be_disabled()
    expect(page.locator("#halt-note")).to_have_text("needs the operator token")
    page.keyboard.press("Space")
    # ... and nothing lands in everyone's event log (the hardening issue): no REFUSED 401.
    expect(_log(page).filter(has_text="REFUSED 401")).to_have_count(0)
    # Tablet: the HALT button and the surf controls are on screen without scrolling.
    for sel in ("#halt", "#surf-enter", "#viser-frame"):
        box = page.locator(sel).bounding_box()
        assert box is not None and box["y"] + box["height"] <= 768, sel
    _screenshot(page, "console_tablet_1024x768.png")


def test_stop_recording_leaves_mcap_and_rrd_with_the_audit(browser: Browser,
                                                          fresh_server: LiveServer) -> None:
    from rerun.chunk import RrdReader

    live = fresh_server
    # What the recording must hold, done by scripts: alice overrides (accepted) and asks for
    # the surf on land without confirming (refused, 409); then bob forces the lease.
    status, body = _api(live, "/control/lease", {"operator": "alice"})
    assert status == 200, body
    alice = body["result"]["lease_id"]
    status, body = _api(live, "/control/override", {"gait": "D", "reason": "e2e"},
                        lease_id=alice)
    assert status == 200, body
    status, body = _api(live, "/control/mode", {"mode": "swim"}, lease_id=alice)
    assert status == 409, body
    status, body = _api(live, "/control/lease",
                        {"operator": "bob", "force": True, "reason": "e2e: bob's turn"})
    assert status == 200, body

    # alice takes the lease back in the console: bob holds it, so she gives a reason.
    page = _open_console(browser, live)
    expect(page.locator("#lease-status")).to_have_text("held by bob", timeout=WAIT_MS)
    page.fill("#operator", "alice")
    page.click("#lease-take")
    expect(page.locator("#confirm")).to_be_visible(timeout=WAIT_MS)
    page.fill("#confirm-reason", "back from the water")
    page.click("#confirm-ok")
    expect(page.locator("#lease-status")).to_have_text("you hold the lease", timeout=WAIT_MS)
    expect(page.locator("#rec-now")).to_have_text(re.compile(r"\.mcap$"), timeout=WAIT_MS)
    name = page.locator("#rec-now").inner_text()
    page.click("#rec-stop")
    expect(page.locator("#rec-now")).to_have_text("not recording", timeout=WAIT_MS)
    row = page.locator("#rec-list li").filter(has_text=name)
    expect(row.locator("a", has_text="rrd")).to_be_visible(timeout=WAIT_MS)
    rrd = live.recordings_dir / name.replace(".mcap", ".rrd")
    assert (live.recordings_dir / name).is_file() and rrd.is_file()

    # The console hears "not recording" from the hub, which may run just before the rerun
    # sink finishes the file: wait (bounded) until the sink says it closed it.
    rerun_sink = next(s for s in live.app.state.ctx.runtime.sinks  # type: ignore[attr-defined]
                      if s.name == "rerun")
    _until(lambda: rrd in rerun_sink.finished, 60, f"{rrd} finished")
    with warnings.catch_warnings():
        # The live .rrd has no footer (it would keep every chunk's metadata in memory).
        warnings.filterwarnings("ignore", message="RRD file has no footer")
        reader = RrdReader(rrd)
    texts: list[str] = []
    for chunk in reader.stream():
        if chunk.entity_path == "/operator/commands":
            batch = chunk.to_record_batch()
            col = next(n for n in batch.schema.names if n.endswith("TextLog:text"))
            texts += [str(v[0]) for v in batch.column(col).to_pylist()]
    assert any("alice: override" in t and "accepted" in t for t in texts), texts
    assert any("alice: mode" in t and "REFUSED (409)" in t for t in texts), texts
    assert any(t.startswith("bob: lease") for t in texts), texts
    assert any(t.startswith("alice: lease") and "back from the water" in t
               for t in texts), texts

    # Replay that run: load it from the list, pause, change the speed, seek.
    row.locator("button.replay-load").click()
    expect(page.locator("#source")).to_contain_text(f"replay:{name}", timeout=WAIT_MS)
    info = page.locator("#replay-info")
    expect(info).to_contain_text(name)
    page.click("#replay-pause")
    expect(info).to_contain_text("paused", timeout=WAIT_MS)
    page.select_option("#replay-speed", "2")
    expect(info).to_contain_text(" 2×", timeout=WAIT_MS)
    page.eval_on_selector("#replay-seek", "el => { el.value = '500'; "
                          "el.dispatchEvent(new Event('change')); }")
    expect(_log(page).filter(has_text="alice: replay_seek").first).to_contain_text(
        "accepted", timeout=WAIT_MS)
    page.click("#replay-play")
    expect(info).to_contain_text("playing", timeout=WAIT_MS)


# Counts the WebGL draw calls made in a frame (the init script runs in the embedded view's
# frame too), so the test waits until the 3D view has drawn instead of for a while.
COUNT_DRAWS = """
for (const C of [self.WebGLRenderingContext, self.WebGL2RenderingContext]) {
  for (const name of ["drawArrays", "drawElements", "drawArraysInstanced",
                      "drawElementsInstanced", "drawRangeElements"]) {
    const draw = C && C.prototype[name];
    if (!draw) continue;
    C.prototype[name] = function (...args) {
      self.__gaitwiseDraws = (self.__gaitwiseDraws || 0) + 1;
      return draw.apply(this, args);
    };
  }
}
"""


def _drawn(page: Page, view: Any, *, more_than: int) -> int:
    """Wait (bounded) until the view has made more than ``more_than`` draw calls and the
    page has composited two frames since; returns the count."""
    view.wait_for_function(f"() => (self.__gaitwiseDraws || 0) > {more_than}",
                           timeout=VIEW_MS)
    key = f"__frames{time.monotonic_ns()}"
    page.wait_for_function("k => (self[k] = (self[k] || 0) + 1) > 2", arg=key,
                           polling="raf", timeout=VIEW_MS)
    return int(view.evaluate("() => self.__gaitwiseDraws"))


def _inside_viewport(page: Page, selector: str) -> None:
    size = page.viewport_size
    box = page.locator(selector).bounding_box()
    assert size is not None and box is not None, selector
    assert box["x"] >= 0 and box["x"] + box["width"] <= size["width"], (selector, box, size)
    assert box["y"] >= 0 and box["y"] + box["height"] <= size["height"], (selector, box, size)


@pytest.mark.slow  # software WebGL on 2 cores: tens of seconds before the view draws
def test_layout_with_the_3d_view(browser: Browser, live_server: LiveServer) -> None:
    page = _open_console(browser, live_server, with_view=True, init_script=COUNT_DRAWS)
    frame = page.frame_locator("#viser-frame")
    expect(frame.locator("canvas").first).to_be_visible(timeout=VIEW_MS)
    # The panel's text comes with the first scene state.
    expect(frame.locator("body")).to_contain_text("viewer(s)", timeout=VIEW_MS)
    view = page.locator("#viser-frame").element_handle().content_frame()
    assert view is not None
    draws = _drawn(page, view, more_than=0)
    _inside_viewport(page, "#viser-frame")
    _screenshot(page, "console_1280x800.png")

    # Tablet: the view reflows into the narrower page and draws again at its new size.
    page.set_viewport_size({"width": 1024, "height": 768})
    _drawn(page, view, more_than=draws)
    _inside_viewport(page, "#viser-frame")
    _screenshot(page, "console_tablet_with_view_1024x768.png")
    assert page.errors == []  # type: ignore[attr-defined]
    _assert_offline(browser)


def _server_json(live: LiveServer, path: str) -> Any:
    with urllib.request.urlopen(f"{live.base_url}{path}", timeout=10) as r:
        return json.load(r)


def test_surf_entry_and_exit_in_the_surf(browser: Browser, surf_drill_server: LiveServer) -> None:
    """The real surf entry: on ``surf-drill`` the robot walks into the surf within seconds.

    The operator holds a walking gait (else the pipeline itself would switch to swim on the
    surf estimate), waits until the console shows the surf, and enters it: no confirmation,
    because the estimate is surf. Exit while still in the surf is not confirmed either (only
    walking in deep water is) and lands on wet sand's gait.
    """
    live = surf_drill_server
    page = _open_console(browser, live)
    expect(page.locator("#source")).to_contain_text("sim:surf-drill")
    page.fill("#operator", "alice")
    page.click("#lease-take")
    expect(page.locator("#lease-status")).to_have_text("you hold the lease", timeout=WAIT_MS)

    # Hold the wet-sand gait to the water's edge: the entry is the operator's.
    page.select_option("#override-gait", "D")
    page.fill("#override-reason", "e2e: walk to the surf, enter by hand")
    page.fill("#override-expires", "")
    page.click("#override-send")
    expect(page.locator("#control-now")).to_have_text("override", timeout=WAIT_MS)
    expect(page.locator("#gait-now")).to_have_text("D", timeout=WAIT_MS)
    expect(page.locator("#mode-now")).to_have_text("walk")

    # Bounded wait (~5 s of wet sand at real time) until the console's estimate is the surf,
    # confidently, so that it does not flicker back to wet sand before the click lands.
    page.wait_for_function(
        """() => /^(surf|water)$/.test(document.getElementById('terrain-now').textContent)
                 && parseInt(document.getElementById('terrain-conf').textContent) >= 90""",
        timeout=40_000)
    expect(page.locator("#mode-now")).to_have_text("walk")  # still walking: the override held
    expect(page.locator("#surf-enter")).to_be_enabled()

    page.click("#surf-enter")
    expect(page.locator("#mode-now")).to_have_text("swim", timeout=WAIT_MS)
    expect(page.locator("#gait-now")).to_have_text("swim")
    expect(page.locator("#confirm")).to_be_hidden()  # no confirmation was asked
    expect(page.locator("#notices .notice", has_text="surf entry (walk → swim): accepted")
           ).to_be_visible()
    entry = _log(page).filter(has_text="alice: mode").filter(has_text="override:D → override:swim")
    expect(entry.first).to_contain_text("accepted", timeout=WAIT_MS)
    expect(entry.first).to_contain_text("surf entry")
    expect(page.locator("#surf-exit")).to_be_enabled()
    expect(page.locator("#surf-enter")).to_be_disabled()
    _screenshot(page, "console_surf_entry.png")

    # Surf exit: the backend asks confirmation only when the estimate is deep water. The
    # robot swims ~0.25 m/s and the surf is 10 m long, so it is still in the surf here.
    state = _server_json(live, "/api/v1/state")
    assert state["truth_terrain"] == "surf" and state["terrain"] == "surf", state
    page.click("#surf-exit")
    expect(page.locator("#mode-now")).to_have_text("walk", timeout=WAIT_MS)
    expect(page.locator("#gait-now")).to_have_text("D")  # wet sand's gait, the way out
    expect(page.locator("#confirm")).to_be_hidden()
    expect(page.locator("#notices .notice", has_text="surf exit (swim → walk): accepted")
           ).to_be_visible()
    exit_ = _log(page).filter(has_text="alice: mode").filter(has_text="override:swim → override:D")
    expect(exit_.first).to_contain_text("accepted", timeout=WAIT_MS)

    # The server's audit trail agrees: two mode commands, both accepted at the first try.
    modes = [m["data"] for m in _server_json(live, "/api/v1/log")
             if m["type"] == "command" and m["data"]["command"] == "mode"]
    assert [(m["operator"], m["args"]["mode"], m["accepted"]) for m in modes] == [
        ("alice", "swim", True), ("alice", "walk", True)], modes
    assert not any(m["args"].get("confirm") for m in modes), modes
    assert page.errors == []  # type: ignore[attr-defined]
    _assert_offline(browser)
