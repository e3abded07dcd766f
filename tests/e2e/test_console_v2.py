"""Console v2 (issue 12, part 1) against a scripted backend, in a real headless Chromium.

The console's static files come from a plain HTTP server; ``FakeBackend`` answers /api/v1
(Playwright routes) and plays /ws (Playwright's WebSocket route), so each test sets exactly
the situation it needs: a server that stops answering, a lease released while states race
the answer, a replay, a warning repeated every second. Bugs 2, 3, 5, 6, 7 and 8 of issue 12
each have a test here that fails on the old console. Waits are Playwright expectations
(bounded), never fixed sleeps.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import pytest
from playwright.sync_api import Page, expect

pytestmark = [pytest.mark.e2e]

WAIT_MS = 20_000
ARTIFACTS = Path(__file__).parent / "artifacts"  # git-ignored
LEASE_ID = "lease-abc123-full-id"
GAITS = [{"name": n, "mode": m, "fc_hz": f, "description": ""} for n, m, f in
         [("A", "walk", 1.0), ("B", "walk", 1.7), ("C", "walk", 1.2), ("D", "walk", 1.4),
          ("swim", "swim", 1.0)]]


def state(t_s: float = 1.0, **extra: Any) -> dict[str, Any]:
    """A ``StateMsg`` as the backend sends it (the fields the console reads)."""
    return {"t_ns": int(t_s * 1e9), "source": "sim:beach", "running": True, "stalled": False,
            "gait": "B", "mode": "walk", "fc_hz": 1.703, "control": "auto",
            "terrain": "grass", "terrain_confidence": 0.93, "truth_terrain": "grass",
            "distance_m": 1.0, "power_w": 40.0, "energy_j": 10.0, "battery_v": 24.0,
            "battery_a": 1.6, "heave_m": None, "lease": None, **extra}


def lease(holder: str = "ana") -> dict[str, Any]:
    return {"holder": holder, "lease_id_hint": LEASE_ID[:8], "since_ns": 0,
            "expires_ns": 10**18}


class FakeBackend:
    """/api/v1 and /ws for one page. ``down``: every request fails as if the server were
    gone and every new socket is closed at once."""

    def __init__(self, page: Page, base: str) -> None:
        self.page = page
        self.base = base
        self.down = False
        self.sockets: list[Any] = []
        self.calls: list[tuple[str, str]] = []
        self.held: list[Any] = []  # routes held back (answered by the test)
        self.hold: set[tuple[str, str]] = set()
        self.replies: dict[tuple[str, str], tuple[int, Any]] = {
            ("GET", "/gaits"): (200, GAITS),
            ("GET", "/terrains"): (200, []),
            ("GET", "/health"): (200, {"status": "ok", "starting": [], "viser_url": None,
                                       "rerun_url": None}),
            ("GET", "/recordings"): (200, []),
            ("GET", "/history"): (200, {"now_ns": 0, "messages": []}),
            ("GET", "/state"): (200, state()),
            ("POST", "/control/lease"): (200, {"result": {"lease_id": LEASE_ID,
                                                          "timeout_s": 30}}),
            ("DELETE", "/control/lease"): (200, {"result": {}}),
            ("POST", "/control/lease/heartbeat"): (200, {"result": {}}),
            ("POST", "/control/halt"): (200, {"result": {}}),
            ("POST", "/control/resume"): (200, {"result": {}}),
        }
        page.route("**/api/v1/**", self._api)
        page.route_web_socket("**/ws**", self._ws)

    def _api(self, route: Any) -> None:
        req = route.request
        path = urlparse(req.url).path.removeprefix("/api/v1")
        self.calls.append((req.method, path))
        if self.down:
            route.abort()
            return
        if (req.method, path) in self.hold:
            self.held.append(route)
            return
        status, body = self.replies.get((req.method, path), (404, {"detail": "no such route",
                                                                   "code": "not_found"}))
        route.fulfill(status=status, content_type="application/json", body=json.dumps(body))

    def _ws(self, ws: Any) -> None:
        if self.down:
            ws.close()
            return
        self.sockets.append(ws)

    def send(self, kind: str, data: dict[str, Any]) -> None:
        for ws in self.sockets:
            ws.send(json.dumps({"type": kind, "data": data}))

    def cut(self) -> None:
        """The server goes away: requests fail, sockets close."""
        self.down = True
        for ws in self.sockets:
            ws.close()
        self.sockets.clear()

    def count(self, method: str, path: str) -> int:
        return sum(1 for c in self.calls if c == (method, path))


def open_console(browser: Any, static: str, *, token: bool = True, lease_id: str | None = None,
                 size: tuple[int, int] = (1280, 800), setup: Any = None
                 ) -> tuple[Page, FakeBackend]:
    page = browser.new_page()
    page.set_viewport_size({"width": size[0], "height": size[1]})
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.errors = errors  # type: ignore[attr-defined]
    fake = FakeBackend(page, static)
    if setup:
        setup(fake)
    if lease_id:
        page.add_init_script(f"sessionStorage.setItem('gaitwise.lease', {json.dumps(lease_id)})")
    page.goto(static + ("/index.html?token=tok" if token else "/index.html"),
              wait_until="domcontentloaded")
    page.wait_for_function("() => document.getElementById('conn').textContent !== 'offline'",
                           timeout=WAIT_MS)
    expect(page.locator("#gait-now")).to_have_text("B", timeout=WAIT_MS)
    _until_socket(page, fake)
    return page, fake


def _until_socket(page: Page, fake: FakeBackend) -> None:
    page.wait_for_function("() => true", timeout=WAIT_MS)  # let the route handlers run
    deadline = 200
    while not fake.sockets and deadline:
        page.wait_for_timeout(50)  # handing control to Playwright's loop, not a fixed wait
        deadline -= 1
    assert fake.sockets, "the console opened no /ws"


def notices(page: Page) -> Any:
    return page.locator("#notices .notice")


# ---- issue 12 bugs ----------------------------------------------------------------------


def test_bug2_releasing_the_lease_does_not_say_it_expired(browser: Any, static_console: str
                                                          ) -> None:
    page, fake = open_console(browser, static_console, lease_id=LEASE_ID)
    fake.send("state", state(2.0, lease=lease()))
    expect(page.locator("#lease-status")).to_have_text("you hold the lease", timeout=WAIT_MS)
    # The server's "release accepted" answer is held back while the state without a lease
    # reaches the page first: the race that made the old console say "expired".
    fake.hold.add(("DELETE", "/control/lease"))
    page.click("#lease-release")
    _until(page, lambda: fake.held, "the release request sent")
    fake.send("state", state(2.1))
    expect(page.locator("#lease-status")).to_have_text("no lease", timeout=WAIT_MS)
    fake.held.pop().fulfill(status=200, content_type="application/json", body='{"result": {}}')
    expect(page.locator("#lease-release")).to_be_hidden(timeout=WAIT_MS)
    expect(page.locator("body")).not_to_contain_text("lease expired")
    expect(notices(page).filter(has_text="lease released")).to_be_visible(timeout=WAIT_MS)
    assert page.errors == []  # type: ignore[attr-defined]


def test_bug3_replay_buttons_follow_the_lease_without_refresh(browser: Any,
                                                              static_console: str) -> None:
    def setup(fake: FakeBackend) -> None:
        # The list as today's server sends it: oldest first.
        fake.replies[("GET", "/recordings")] = (200, [
            {"name": "old.mcap", "recording_now": False, "rrd": None},
            {"name": "new.mcap", "recording_now": False, "rrd": None}])

    page, fake = open_console(browser, static_console, setup=setup)
    buttons = page.locator("#rec-list button.replay-load")
    expect(buttons).to_have_count(2, timeout=WAIT_MS)
    expect(buttons.first).to_be_disabled()
    page.fill("#operator", "ana")
    page.click("#lease-take")
    fake.send("state", state(2.0, lease=lease()))
    expect(page.locator("#lease-status")).to_have_text("you hold the lease", timeout=WAIT_MS)
    expect(buttons.first).to_be_enabled()
    expect(buttons.nth(1)).to_be_enabled()
    fake.send("state", state(2.1, lease=lease("bob")))  # taken over: disabled again
    expect(buttons.first).to_be_disabled(timeout=WAIT_MS)
    expect(page.locator("#rec-list li").first).to_contain_text("new.mcap")  # newest first


def test_recordings_page_with_more(browser: Any, static_console: str) -> None:
    def setup(fake: FakeBackend) -> None:
        fake.replies[("GET", "/recordings")] = (200, {"items": [
            {"name": f"run{i}.mcap", "recording_now": i == 9, "rrd": None}
            for i in range(9, 7, -1)], "total": 10, "offset": 0, "limit": 50})

    page, _ = open_console(browser, static_console, setup=setup)
    expect(page.locator("#rec-list li")).to_have_count(2, timeout=WAIT_MS)
    expect(page.locator("#rec-list li").first).to_contain_text("run9.mcap (recording)")
    expect(page.locator("#rec-more")).to_have_text("more (2 of 10)")


def test_bug5_the_3d_view_reloads_when_the_page_reconnects(browser: Any, static_console: str
                                                           ) -> None:
    loads: list[str] = []

    def setup(fake: FakeBackend) -> None:
        fake.replies[("GET", "/health")] = (200, {
            "status": "ok", "starting": [], "viser_url": f"{static_console}/viser/",
            "rerun_url": None})

        def viser(route: Any) -> None:
            loads.append(route.request.url)
            route.fulfill(status=200, content_type="text/html", body="<p>3D view</p>")

        fake.page.route("**/viser/**", viser)

    page, fake = open_console(browser, static_console, setup=setup)
    expect(page.frame_locator("#viser-frame").locator("p")).to_have_text("3D view",
                                                                         timeout=WAIT_MS)
    assert len(loads) == 1
    fake.cut()
    expect(page.locator("#conn")).to_have_text("offline: reconnecting", timeout=WAIT_MS)
    fake.down = False  # the server is back (a restart): the page reconnects by itself
    expect(page.locator("#conn")).not_to_have_text("offline: reconnecting", timeout=WAIT_MS)
    _until(page, lambda: len(loads) >= 2, "the 3D view reloaded")


def _until(page: Page, pred: Any, what: str, polls: int = 400) -> None:
    for _ in range(polls):  # bounded: 400 x 50 ms of Playwright's own loop
        if pred():
            return
        page.wait_for_timeout(50)
    pytest.fail(f"{what}: not within {polls * 50 / 1000} s")


def test_bug6_halt_while_unreachable_says_not_delivered_and_retries(
        browser: Any, static_console: str) -> None:
    page, fake = open_console(browser, static_console, lease_id=LEASE_ID)
    fake.send("state", state(2.0, lease=lease()))
    expect(page.locator("#lease-status")).to_have_text("you hold the lease", timeout=WAIT_MS)
    fake.cut()
    page.click("#halt")
    expect(page.locator("body")).to_contain_text("HALT NOT DELIVERED", timeout=WAIT_MS)
    status = page.locator("#halt-status")
    expect(status).to_contain_text("HALT NOT DELIVERED")
    expect(status).to_have_css("background-color", "rgb(229, 72, 77)")  # --bad: red
    expect(page.locator("body")).not_to_contain_text("Failed to fetch")
    expect(page.locator("#lease-status")).not_to_have_text("you hold the lease")
    _until(page, lambda: fake.count("POST", "/control/halt") >= 3, "HALT retried")
    fake.down = False
    expect(status).to_contain_text("HALT delivered", timeout=WAIT_MS)


def test_bug7_replay_is_shown_in_the_header_at_every_width(browser: Any, static_console: str
                                                           ) -> None:
    page, fake = open_console(browser, static_console)
    banner = page.locator("#mode-banner")
    expect(banner).to_have_text(re.compile("^LIVE"))
    live_colour = banner.evaluate("el => getComputedStyle(el).color")
    replay = {"name": "run1.mcap", "position_ns": 12_000_000_000,
              "duration_ns": 90_000_000_000, "speed": 2, "paused": False}
    fake.send("state", state(2.0, source="replay:run1.mcap", replay=replay))
    for width, height in ((1440, 900), (1024, 768), (700, 900)):
        page.set_viewport_size({"width": width, "height": height})
        expect(banner).to_be_visible()
        expect(banner).to_contain_text("REPLAY run1.mcap", timeout=WAIT_MS)
        expect(banner).to_contain_text("12.0 / 90.0 s · 2×")
        box = banner.bounding_box()
        assert box is not None and box["y"] + box["height"] <= height
        assert banner.evaluate("el => getComputedStyle(el).color") != live_colour
    expect(page.locator("#conn")).not_to_have_text("live")
    expect(page.locator("#conn")).not_to_have_class(re.compile("pill-good"))


def test_bug8_notices_persist_and_count_repeats(browser: Any, static_console: str) -> None:
    page, fake = open_console(browser, static_console, lease_id=LEASE_ID)
    fake.send("state", state(2.0, lease=lease(), control="halted"))
    expect(page.locator("#resume")).to_be_visible(timeout=WAIT_MS)
    page.click("#resume")
    expect(notices(page).filter(has_text="resume: accepted")).to_be_visible(timeout=WAIT_MS)
    warning = {"t_ns": 3_000_000_000, "kind": "pipeline", "severity": "warning",
               "message": "gait E has no classifier: holding the estimate"}
    for i in range(4):
        fake.send("event", {**warning, "t_ns": warning["t_ns"] + i * 10**9})
    fake.send("event", {**warning, "message": "packet dropped: the reference leg stopped"})
    repeated = notices(page).filter(has_text="gait E has no classifier")
    expect(repeated).to_have_count(1, timeout=WAIT_MS)
    expect(repeated.locator(".count")).to_have_text("×4")
    # Resume's answer is still there beside the later warnings.
    expect(notices(page).filter(has_text="resume: accepted")).to_be_visible()
    expect(notices(page).filter(has_text="packet dropped")).to_be_visible()


# ---- safety, link, presence, tablet ----------------------------------------------------


def test_halt_is_the_largest_control_top_right_with_keys(browser: Any, static_console: str
                                                        ) -> None:
    page, fake = open_console(browser, static_console, lease_id=LEASE_ID)
    for width, height in ((1440, 900), (1024, 768), (700, 900)):
        page.set_viewport_size({"width": width, "height": height})
        box = page.locator("#halt").bounding_box()
        assert box is not None and box["height"] >= 64 and box["width"] >= 64, (width, box)
        assert box["x"] + box["width"] >= width - 40 and box["y"] <= 30, (width, box)
        areas = page.eval_on_selector_all(
            "button:not([hidden])", "els => els.filter(e => e.offsetParent && e.id !== 'halt')"
            ".map(e => [e.offsetWidth * e.offsetHeight, e.id || e.textContent])")
        assert max(a for a, _ in areas) < box["width"] * box["height"], (width, max(areas))
    expect(page.locator("#halt-keys")).to_contain_text("Space")
    page.set_viewport_size({"width": 1024, "height": 768})
    page.locator("#operator").focus()
    page.keyboard.press("Space")  # typing a name: no halt
    page.keyboard.press("Escape")
    page.locator("#operator").evaluate("el => el.blur()")
    assert fake.count("POST", "/control/halt") == 0
    page.keyboard.press("Space")
    _until(page, lambda: fake.count("POST", "/control/halt") == 1, "Space halts")
    expect(notices(page).filter(has_text="halt: accepted")).to_be_visible(timeout=WAIT_MS)
    page.keyboard.press("Escape")
    _until(page, lambda: fake.count("POST", "/control/halt") == 2, "Escape halts")
    # Halted: the whole header turns red and says so; Resume is not next to HALT.
    fake.send("state", state(2.0, lease=lease(), control="halted"))
    expect(page.locator("#halted-banner")).to_have_text("HALTED", timeout=WAIT_MS)
    assert page.locator("#topbar").evaluate(
        "el => getComputedStyle(el).backgroundColor") == "rgb(176, 0, 0)"
    halt, resume = page.locator("#halt").bounding_box(), page.locator("#resume").bounding_box()
    assert halt and resume and halt["x"] - (resume["x"] + resume["width"]) >= 150


def test_watchers_see_halt_disabled_and_why(browser: Any, static_console: str) -> None:
    page, fake = open_console(browser, static_console, token=False)
    expect(page.locator("#halt")).to_be_disabled()
    expect(page.locator("#halt-note")).to_have_text("needs the operator token")
    page.keyboard.press("Space")
    page.locator("#halt").click(force=True)
    page.wait_for_function("() => true")
    assert fake.count("POST", "/control/halt") == 0  # never a 401 after pressing


def test_stale_values_grey_out_with_their_age(browser: Any, static_console: str) -> None:
    page, fake = open_console(browser, static_console)
    fake.send("state", state(2.0))
    # The feed stops (the socket stays open): within a second the values say how old.
    age = page.locator("#terrain-card .age")
    expect(age).to_have_text(re.compile(r"^\d+\.\d s old$"), timeout=1500)
    expect(page.locator("body")).to_have_class(re.compile(r"\bstale\b"))
    assert float(page.locator("#terrain-now").evaluate(
        "el => getComputedStyle(el.parentElement).opacity")) < 0.5  # greyed out
    fake.send("state", state(2.5))
    expect(age).to_be_hidden(timeout=WAIT_MS)


def test_history_fills_the_panels_on_open(browser: Any, static_console: str) -> None:
    def setup(fake: FakeBackend) -> None:
        fake.replies[("GET", "/history")] = (200, {"now_ns": 5 * 10**9, "messages": [
            {"type": "state", "data": state(t / 2, terrain="dry_sand")} for t in range(8)] + [
            {"type": "event", "data": {"t_ns": 10**9, "kind": "lease", "severity": "info",
                                       "message": "ana took the control lease"}}]})

    page, _ = open_console(browser, static_console, setup=setup)
    expect(page.locator("#log li").filter(has_text="ana took the control lease")
           ).to_have_count(1, timeout=WAIT_MS)
    assert page.evaluate("() => document.getElementById('timeline').width") > 0


def test_presence_shows_holder_and_watchers(browser: Any, static_console: str) -> None:
    page, fake = open_console(browser, static_console, token=False)
    expect(page.locator("#presence")).to_be_hidden()
    fake.send("state", state(2.0, presence={"holder": "ana", "watchers": 3, "clients": 4}))
    expect(page.locator("#presence")).to_have_text("ana holds the lease · 3 watching",
                                                   timeout=WAIT_MS)
    fake.send("state", state(2.1))
    expect(page.locator("#presence")).to_be_hidden(timeout=WAIT_MS)


def _screenshot(page: Page, name: str) -> None:
    ARTIFACTS.mkdir(exist_ok=True)
    try:  # an artifact for people, never a check
        page.screenshot(path=str(ARTIFACTS / name), animations="disabled", timeout=30_000)
    except Exception as exc:  # noqa: BLE001 - best effort, as in test_console.py
        (ARTIFACTS / name).with_suffix(".missing.txt").write_text(f"{exc}\n".splitlines()[0])


def test_tablet_layout_touch_targets_text_and_light_theme(browser: Any, static_console: str
                                                         ) -> None:
    page, fake = open_console(browser, static_console, lease_id=LEASE_ID, size=(1024, 768))
    fake.send("state", state(2.0, lease=lease(), presence={"holder": "ana", "watchers": 2,
                                                          "clients": 3}))
    fake.send("gait", {"t_ns": 2 * 10**9, "current_gait": "B", "chosen_gait": "B",
                       "switched": False, "explanation": {
                           "terrain": "grass", "confidence": 0.93, "strategy": "bayes",
                           "packets_used": 4, "rule": "fastest gait on grass",
                           "utility": "speed", "value": 1.0, "threshold": 1.05,
                           "alternatives": [{"gait": "C", "utility": 0.8, "value": 0.8}],
                           "reason": "kept B: fastest on grass"}})
    expect(page.locator("#why-reason")).to_have_text("kept B: fastest on grass", timeout=WAIT_MS)
    for sel in ("#terrain-now", "#gait-now", "#why-reason", "#halt", "#surf-enter",
                "#surf-exit", "#arm-switch"):
        box = page.locator(sel).bounding_box()
        assert box is not None and box["y"] + box["height"] <= 768, (sel, box)
        assert box["x"] >= 0 and box["x"] + box["width"] <= 1024, (sel, box)
    small = page.eval_on_selector_all(
        "button, select, input, .rec-list a",
        "els => els.filter(e => e.offsetParent && !e.closest('.sr') && !e.closest('dialog'))"
        ".filter(e => e.getBoundingClientRect().height < 44).map(e => e.id || e.outerHTML)")
    assert small == [], small
    for sel in ("body", ".card", ".kv dd", "#presence"):
        px = page.locator(sel).first.evaluate("el => parseFloat(getComputedStyle(el).fontSize)")
        assert px >= 15, (sel, px)
    _screenshot(page, "console_v2_1024x768.png")
    # The 3D view folds away and comes back.
    page.click("#view-toggle")
    expect(page.locator("#view-body")).to_be_hidden()
    page.click("#view-toggle")
    expect(page.locator("#view-body")).to_be_visible()
    # The light theme: high contrast, kept across a reload.
    page.click("#theme-toggle")
    expect(page.locator("html")).to_have_attribute("data-theme", "light")
    assert page.evaluate("getComputedStyle(document.body).backgroundColor") == "rgb(255, 255, 255)"
    assert page.evaluate("getComputedStyle(document.body).color") == "rgb(0, 0, 0)"
    page.reload(wait_until="domcontentloaded")
    expect(page.locator("html")).to_have_attribute("data-theme", "light", timeout=WAIT_MS)
    expect(page.locator("#gait-now")).to_have_text("B", timeout=WAIT_MS)
    _screenshot(page, "console_v2_light_1024x768.png")
    page.set_viewport_size({"width": 1440, "height": 900})
    _screenshot(page, "console_v2_light_1440x900.png")
    page.click("#theme-toggle")
    _screenshot(page, "console_v2_1440x900.png")
    assert page.errors == []  # type: ignore[attr-defined]
