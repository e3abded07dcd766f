"""The replay timeline (issue 12): scrubber, terrain bands, markers that seek, one-leg-cycle
steps, loop; against a scripted backend (fast) and a real server replaying a recording to its
end. Waits are Playwright expectations or bounded polls on a condition, never fixed sleeps."""

from __future__ import annotations

import contextlib
import json
import re
import time
import urllib.request
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from conftest import Browser, LiveServer
from playwright.sync_api import Page, expect
from test_console import ARTIFACTS, _screenshot
from test_console_v2 import LEASE_ID, FakeBackend, lease, open_console, state

from backend.recording.synthetic import write_run

pytestmark = [pytest.mark.e2e]

WAIT_MS = 20_000
S = 1_000_000_000


def replay_state(pos_s: float, *, dur_s: float = 60.0, t0_s: float = 100.0,
                 replay: dict[str, Any] | None = None, **extra: Any) -> dict[str, Any]:
    """A replay's state: the recording's clock starts at t0_s (t_ns = t0 + position);
    ``replay``: more of the replay dict, ``extra``: more of the state."""
    info = {"name": "run1.mcap", "path": "/r/run1.mcap", "position_ns": int(pos_s * S),
            "duration_ns": int(dur_s * S), "speed": 1.0, "paused": False, "loop": False,
            "ended": False, "finished": False, "seek_count": 0, "loop_index": 0, **(replay or {})}
    return state(t0_s + pos_s, **{"source": "replay:run1.mcap", "replay": info,
                                  "lease": lease(), **extra})


def _posts(page: Page) -> list[tuple[str, Any]]:
    posts: list[tuple[str, Any]] = []

    def seen(req: Any) -> None:
        if req.method == "POST" and "/api/v1/replay/" in req.url:
            posts.append((req.url.rsplit("/api/v1", 1)[1], json.loads(req.post_data or "null")))
    page.on("request", seen)
    return posts


def _until(pred: Callable[[], Any], what: str, timeout_s: float = 20.0,
           page: Page | None = None) -> Any:
    """Poll ``pred``; with ``page`` the poll hands control to Playwright (its request
    events only reach ``_posts`` while Playwright runs, never during a sleep)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        if page is not None:
            page.wait_for_timeout(50)
        else:
            time.sleep(0.05)
    pytest.fail(f"{what}: not within {timeout_s} s")


def test_timeline_bands_markers_steps_and_loop(browser: Any, static_console: str) -> None:
    def setup(fake: FakeBackend) -> None:
        for path in ("/replay/seek", "/replay/step", "/replay/loop"):
            fake.replies[("POST", path)] = (200, {"accepted": True, "result": {}})

    page, fake = open_console(browser, static_console, lease_id=LEASE_ID, setup=setup)
    posts = _posts(page)
    card = page.locator("#replay-timeline")
    expect(card).to_be_hidden()  # live: no timeline
    fake.send("state", replay_state(0.0, terrain="concrete", truth_terrain="concrete", gait="A"))
    expect(card).to_be_visible(timeout=WAIT_MS)
    expect(card.locator(".tl-labels span")).to_have_text(["0:00.0", "0:15.0", "0:30.0",
                                                          "0:45.0", "1:00.0"])
    # "now playing" after the replay's first state (the loop thread can publish one before
    # the switch's event): about the source, not a moment of the run, so no marker (seen in
    # make test once as a 4th marker on a replay just loaded).
    fake.send("event", {"t_ns": int(100.0 * S), "kind": "source_changed", "severity": "info",
                        "message": "now playing replay:run1.mcap"})
    for i in range(1, 21):  # 20 s played: concrete then, from 10 s, wet sand and gait D
        wet = i >= 10
        fake.send("state", replay_state(i, terrain="wet_sand" if wet else "concrete",
                                        truth_terrain="wet_sand" if wet else "concrete",
                                        gait="D" if wet else "A"))
    fake.send("event", {"t_ns": int(112.5 * S), "kind": "pipeline", "severity": "warning",
                        "message": "packet dropped: the reference leg stopped turning"})
    expect(page.locator("#tl-pos")).to_have_text(re.compile(r"^0:20\.0 / 1:00\.0"),
                                                 timeout=WAIT_MS)
    gait = card.locator(".tl-marker.tl-gait")
    expect(gait).to_have_count(1, timeout=WAIT_MS)
    expect(gait).to_have_attribute("data-t", "10.000")
    event = card.locator(".tl-marker.tl-event")
    expect(event).to_have_attribute("data-t", "12.500", timeout=WAIT_MS)
    expect(event).to_have_count(1)
    # The bands: concrete, then wet sand, then nothing seen yet (grey) after 20 s.
    colours = page.evaluate("""() => {
        const c = document.querySelector('#replay-timeline .tl-bands');
        const g = c.getContext('2d'), y = Math.round(c.height * 0.8);
        const px = (f) => g.getImageData(Math.round(c.width * f), y, 1, 1).data;
        return [0.05, 0.25, 0.6].map(f => Array.from(px(f).slice(0, 3)).join(','));
    }""")
    assert colours[0] == "150,150,150" and colours[1] == "166,136,90", colours
    assert colours[2] not in colours[:2], colours

    # A marker is a jump there; the steps are one leg cycle each; loop toggles.
    event.click()
    _until(lambda: ("/replay/seek", {"t_s": 12.5}) in posts, "seek to the event", page=page)
    page.click("#replay-timeline button:has-text('1 cycle ▶')")
    page.click("#replay-timeline button:has-text('◀ 1 cycle')")
    _until(lambda: [p for p in posts if p[0] == "/replay/step"] == [
        ("/replay/step", {"cycles": 1}), ("/replay/step", {"cycles": -1})], "two steps", page=page)
    loop = card.locator("button", has_text="loop")
    expect(loop).to_have_attribute("aria-pressed", "false")
    loop.click()
    _until(lambda: ("/replay/loop", {"on": True}) in posts, "loop on", page=page)
    fake.send("state", replay_state(20.5, replay={"loop": True}, gait="D"))
    expect(loop).to_have_attribute("aria-pressed", "true", timeout=WAIT_MS)

    # Drag the track to 30 s: one seek on release.
    card.locator(".tl-track").scroll_into_view_if_needed()
    box = card.locator(".tl-track").bounding_box()
    assert box is not None
    page.mouse.move(box["x"] + box["width"] * 0.35, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] * 0.5, box["y"] + box["height"] / 2, steps=4)
    expect(page.locator("#tl-pos")).to_contain_text("release to seek")
    page.mouse.up()
    seek = _until(lambda: [p for p in posts if p[0] == "/replay/seek" and p[1]["t_s"] != 12.5],
                  "seek by drag", page=page)
    assert abs(seek[0][1]["t_s"] - 30.0) < 0.5, seek

    # Back to a live source: the timeline goes away.
    fake.send("state", state(30.0, lease=lease()))
    expect(card).to_be_hidden(timeout=WAIT_MS)
    assert page.errors == []  # type: ignore[attr-defined]


def test_a_page_opened_mid_replay_draws_the_whole_run_from_the_index(
        browser: Any, static_console: str) -> None:
    index = {"name": "run1.mcap", "path": "/r/run1.mcap", "duration_s": 60.0, "start_ns": 0,
             "truth": [{"start_s": 0, "end_s": 30, "terrain": "concrete"},
                       {"start_s": 30, "end_s": 60, "terrain": "wet_sand"}],
             "estimate": [{"start_s": 1, "end_s": 60, "terrain": "concrete"}],
             "markers": [{"t_s": 5.0, "kind": "gait", "label": "gait A → B", "severity": "info"},
                         {"t_s": 55.0, "kind": "event", "label": "surf ahead",
                          "severity": "warning"}],
             "truth_total": 2, "estimate_total": 1, "markers_total": 2, "thinned": False,
             "max_bands": 2000, "complete": True, "problem": None, "notes": [],
             "build_s": 0.01, "cached": True}

    def setup(fake: FakeBackend) -> None:
        fake.replies[("GET", "/replay/index")] = (200, index)

    page, fake = open_console(browser, static_console, lease_id=LEASE_ID, setup=setup)
    fake.send("state", replay_state(40.0, terrain="wet_sand", truth_terrain="wet_sand"))
    card = page.locator("#replay-timeline")
    expect(card.locator(".tl-note")).to_contain_text("the whole recording", timeout=WAIT_MS)
    expect(card.locator(".tl-marker")).to_have_count(2, timeout=WAIT_MS)
    expect(card.locator(".tl-marker.tl-event")).to_have_attribute("data-t", "55.000")
    colours = page.evaluate("""() => {
        const c = document.querySelector('#replay-timeline .tl-bands');
        const g = c.getContext('2d'), y = Math.round(c.height * 0.15);
        const px = (f) => g.getImageData(Math.round(c.width * f), y, 1, 1).data;
        return [0.1, 0.9].map(f => Array.from(px(f).slice(0, 3)).join(','));
    }""")
    assert colours == ["150,150,150", "166,136,90"], colours  # before and after 40 s
    assert page.errors == []  # type: ignore[attr-defined]


# ---- a real server ---------------------------------------------------------------------------


def _take_lease(page: Page, live: LiveServer) -> str:
    page.goto(f"{live.base_url}/?token={live.token}", wait_until="domcontentloaded")
    page.fill("#operator", "alice")
    page.click("#lease-take")
    expect(page.locator("#lease-status")).to_have_text("you hold the lease", timeout=WAIT_MS)
    lease_id = page.evaluate("() => sessionStorage.getItem('gaitwise.lease')")
    assert lease_id
    return str(lease_id)


def _post(live: LiveServer, path: str, body: dict[str, Any], lease_id: str) -> dict[str, Any]:
    req = urllib.request.Request(
        f"{live.base_url}/api/v1{path}", method="POST", data=json.dumps(body).encode(),
        headers={"Authorization": f"Bearer {live.token}", "Content-Type": "application/json",
                 "X-Lease-Id": lease_id})
    with urllib.request.urlopen(req, timeout=30) as r:
        return dict(json.load(r))


def _replay(live: LiveServer) -> dict[str, Any]:
    with urllib.request.urlopen(f"{live.base_url}/api/v1/state", timeout=30) as r:
        return dict(json.load(r)["replay"] or {})


def test_replay_to_its_end_then_a_marker_seeks_and_steps_move_one_cycle(
        browser: Browser, console_server: LiveServer) -> None:
    live = console_server
    write_run(live.recordings_dir / "short.mcap", n=500)  # 10 s at 50 Hz
    page = browser.new_page()
    page.set_viewport_size({"width": 1280, "height": 800})
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    lease_id = _take_lease(page, live)
    # Paused at 3 s an operator overrides the gait (a command on the timeline), then it plays
    # to its end.
    _post(live, "/replay/load", {"name": "short.mcap", "speed": 5.0, "paused": True}, lease_id)
    _post(live, "/replay/seek", {"t_s": 3.0}, lease_id)
    card = page.locator("#replay-timeline")
    expect(card).to_be_visible(timeout=WAIT_MS)
    _until(lambda: _replay(live)["position_ns"] >= 3 * S, "the seek to 3 s")
    gait = "D" if page.locator("#gait-now").inner_text().strip() != "D" else "C"
    assert _post(live, "/control/override", {"gait": gait, "reason": "e2e"}, lease_id)["accepted"]
    _post(live, "/replay/play", {}, lease_id)
    expect(page.locator("#tl-pos")).to_contain_text("ended", timeout=WAIT_MS)
    marker = card.locator(".tl-marker.tl-command").first
    expect(marker).to_be_enabled(timeout=WAIT_MS)
    expect(marker).to_have_attribute("aria-label", re.compile("alice: override"))
    # The override switched the gait: a gait-switch marker at the same place, drawn on top.
    marker = card.locator(".tl-marker.tl-gait", has_text="").last
    expect(marker).to_have_attribute("aria-label", re.compile(f"→ {gait}"))
    _screenshot(page, "console_timeline_ended.png")
    with contextlib.suppress(Exception):  # a picture for people, never a check
        card.screenshot(path=str(ARTIFACTS / "console_timeline_card.png"), timeout=10_000)
    t_marker = float(marker.get_attribute("data-t") or "nan")
    assert 2.5 < t_marker < 9.0, t_marker
    seeks = _replay(live)["seek_count"]
    page.select_option("#replay-speed", "0.25")  # slow: the position stays near the marker
    marker.click()
    after = _until(lambda: (r := _replay(live))["seek_count"] > seeks and r, "the marker's seek",
                   page=page)
    assert after["ended"] is False
    assert abs(after["position_ns"] / S - t_marker) < 0.5, after
    expect(page.locator("#tl-pos")).not_to_contain_text("ended", timeout=WAIT_MS)

    edges = np.asarray(live.app.state.ctx.runtime.source.cycle_boundaries_ns())  # type: ignore[attr-defined]
    assert len(edges) >= 3
    for label, cycles in (("1 cycle ▶", 1), ("◀ 1 cycle", -1)):
        before = _replay(live)
        page.click(f"#replay-timeline button:has-text('{label}')")
        r = _until(lambda b=before: (x := _replay(live))["seek_count"] > b["seek_count"] and x,
                   f"step {cycles}", page=page)
        assert r["paused"] is True
        pos, old = r["position_ns"], before["position_ns"]
        edge = int(edges[edges <= pos][-1])  # the boundary it landed on (first frame at it)
        assert 0 <= pos - edge < 20_000_000, (pos, edge)
        if cycles > 0:  # the first boundary after where it was
            assert edge > old and not ((edges > old) & (edges < edge)).any(), (old, edge)
        else:  # the one before the boundary it stood on
            assert edge < old and int(edges[edges < old - 20_000_000][-1]) == edge, (old, edge)
    expect(page.locator("#tl-pos")).to_contain_text("paused", timeout=WAIT_MS)
    assert errors == []


def _run_with_late_markers(path: Any) -> None:
    """20 s at 50 Hz: gait switches at 5 s and 18 s, a warning event at 12 s."""
    from backend.core.schemas import OperatorEventMsg
    from backend.recording.synthetic import decision, synthetic_samples
    from backend.recording.writer import Recorder

    metadata = {"course": "beach", "seed": 0, "leg_type": "rhex",
                "config": {"strategy": "bayes", "dps": 3}, "model_hash": "abc123"}
    with Recorder(path, metadata=metadata) as rec:
        for i, s in enumerate(synthetic_samples(1000)):
            rec.record_sample(s)
            t = s.frame.t_ns
            if i == 250:
                rec.write("/pipeline/gait", decision(t, "A", "D"))
            if i == 600:
                rec.write("/operator/event", OperatorEventMsg(
                    t_ns=t, kind="note", severity="warning", message="surf ahead"))
            if i == 900:
                rec.write("/pipeline/gait", decision(t, "D", "C"))


def test_a_replay_just_loaded_shows_the_whole_runs_markers_and_the_last_one_seeks(
        browser: Browser, console_server: LiveServer) -> None:
    live = console_server
    _run_with_late_markers(live.recordings_dir / "late.mcap")
    page = browser.new_page()
    page.set_viewport_size({"width": 1280, "height": 800})
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    lease_id = _take_lease(page, live)
    _post(live, "/replay/load", {"name": "late.mcap", "speed": 1.0, "paused": True}, lease_id)
    card = page.locator("#replay-timeline")
    expect(card).to_be_visible(timeout=WAIT_MS)
    # Nothing played yet, and every marker of the run is there at once, from the index.
    expect(card.locator(".tl-note")).to_contain_text("the whole recording", timeout=WAIT_MS)
    markers = card.locator(".tl-marker")
    try:
        expect(markers).to_have_count(3, timeout=WAIT_MS)
    except AssertionError:  # say which marker is extra (or missing)
        raise AssertionError([m.get_attribute("title") for m in markers.all()]) from None
    assert sorted(float(m.get_attribute("data-t") or "nan") for m in markers.all()) == [
        5.0, 12.0, 18.0]
    assert _replay(live)["position_ns"] < 1 * S
    # The truth row is drawn for the whole run: concrete early, wet sand late (not grey).
    colours = page.evaluate("""() => {
        const c = document.querySelector('#replay-timeline .tl-bands');
        const g = c.getContext('2d'), y = Math.round(c.height * 0.15);
        const px = (f) => g.getImageData(Math.round(c.width * f), y, 1, 1).data;
        return [0.1, 0.9].map(f => Array.from(px(f).slice(0, 3)).join(','));
    }""")
    assert colours == ["150,150,150", "166,136,90"], colours
    last = card.locator(".tl-marker[data-t='18.000']")
    expect(last).to_be_enabled(timeout=WAIT_MS)
    last.click()
    _until(lambda: abs(_replay(live)["position_ns"] - 18 * S) < 0.5 * S, "the seek to 18 s",
           page=page)
    assert errors == []
