"""The surf drill's countdown and naming unknown ground (issue 12), against the scripted
backend of test_console_v2 (Playwright routes for /api/v1, a routed /ws): each test sends the
states it needs. Waits are Playwright expectations (bounded), never fixed sleeps."""

from __future__ import annotations

import json
from typing import Any
from urllib.parse import urlparse

import pytest
from playwright.sync_api import expect
from test_console_v2 import LEASE_ID, WAIT_MS, FakeBackend, lease, open_console, state

pytestmark = [pytest.mark.e2e]


def test_armed_switch_counts_down_to_the_trough(browser: Any, static_console: str) -> None:
    page, fake = open_console(browser, static_console)
    eta = page.locator("#wave-eta")
    expect(eta).to_be_hidden()
    fake.send("state", state(2.0, mode="walk", heave_m=0.3, wave_switch_armed="swim",
                             wave_switch_eta_s=2.43))
    expect(page.locator("#armed")).to_have_text("armed: swim", timeout=WAIT_MS)
    expect(eta).to_have_text("fires in 2.4 s, at the next trough", timeout=WAIT_MS)
    fake.send("state", state(2.1, mode="walk", heave_m=0.2, wave_switch_armed="swim",
                             wave_switch_eta_s=0.96))
    expect(eta).to_have_text("fires in 1.0 s, at the next trough", timeout=WAIT_MS)
    fake.send("state", state(2.2, mode="walk", heave_m=0.2, wave_switch_armed="swim",
                             wave_switch_eta_s=None))
    expect(eta).to_have_text("waiting for a wave", timeout=WAIT_MS)
    fake.send("state", state(2.3, mode="swim", heave_m=0.2, wave_switch_armed=None,
                             wave_switch_eta_s=None))
    expect(page.locator("#armed")).to_have_text("not armed", timeout=WAIT_MS)
    expect(eta).to_be_hidden()
    assert page.errors == []  # type: ignore[attr-defined]


STRETCH = "/training/name-stretch"
STATUS = "/training/status"


def _bodies(fake: FakeBackend) -> list[Any]:
    """Record the JSON bodies of POST name-stretch (the scripted backend keeps paths only)."""
    bodies: list[Any] = []

    def spy(route: Any) -> None:
        req = route.request
        if req.method == "POST" and urlparse(req.url).path.endswith(STRETCH):
            bodies.append(json.loads(req.post_data or "null"))
        route.fallback()

    fake.page.route("**/api/v1/training/**", spy)  # added last: runs first, then falls back
    return bodies


def _walk_unknown_replay(fake: FakeBackend) -> None:
    """A replay: grass until 10 s, unknown 10.0..12.5 s, grass again (t_ns is the recorded
    time, 1000 s ahead of the replay position, which is what the endpoint counts)."""
    for i in range(90, 141, 5):
        pos = i / 10
        fake.send("state", state(1000 + pos, lease=lease(),
                                 terrain="unknown" if 10.0 <= pos <= 12.5 else "grass",
                                 replay={"name": "beach.mcap", "position_ns": int(pos * 1e9),
                                         "duration_ns": int(60e9)}))


def test_naming_unknown_ground_sends_the_stretch_and_shows_progress(
        browser: Any, static_console: str) -> None:
    page, fake = open_console(browser, static_console, lease_id=LEASE_ID)
    bodies = _bodies(fake)
    fake.replies[("POST", STRETCH)] = (200, {"result": {"name": "gravel"}})
    fake.replies[("GET", STATUS)] = (200, {"job": "name_stretch", "state": "running",
                                          "progress": 0.4, "message": "training gait B",
                                          "error": None})
    _walk_unknown_replay(fake)
    expect(page.locator("#name-stretch-span")).to_have_text("unknown ground 10.0–12.5 s",
                                                           timeout=WAIT_MS)
    expect(page.locator("#name-stretch")).to_be_enabled()
    page.click("#name-stretch")
    expect(page.locator("#name-start")).to_have_value("10.00")
    expect(page.locator("#name-end")).to_have_value("12.50")
    page.fill("#name-name", "gravel")
    page.fill("#name-start", "9.5")  # editable
    page.click("#name-send")
    expect(page.locator("#name-dialog")).to_be_hidden(timeout=WAIT_MS)
    assert bodies == [{"name": "gravel", "start_s": 9.5, "end_s": 12.5}]
    expect(page.locator("#training-text")).to_have_text("retraining 40%: training gait B",
                                                        timeout=WAIT_MS)
    expect(page.locator("#name-stretch")).to_be_disabled()  # one job at a time
    fake.replies[("GET", STATUS)] = (200, {"job": "name_stretch", "state": "done",
                                          "progress": 1.0, "message": "done", "error": None})
    expect(page.locator("#training-text")).to_have_text(
        "retrained: the pipeline runs the new model", timeout=WAIT_MS)
    expect(page.locator("#training-bar")).to_have_js_property("value", 1)
    expect(page.locator("#name-stretch")).to_be_enabled(timeout=WAIT_MS)  # the job ended
    assert page.errors == []  # type: ignore[attr-defined]


def test_a_refused_stretch_shows_the_servers_message(browser: Any, static_console: str
                                                     ) -> None:
    page, fake = open_console(browser, static_console, lease_id=LEASE_ID)
    message = ("the stretch 10..12.5 s of beach.mcap holds too few usable leg cycles of a "
               "trained gait (2 of gait B; gaits ['B']) to learn a terrain from: it needs at "
               "least 6")
    fake.replies[("POST", STRETCH)] = (422, {"detail": message, "code": "invalid"})
    _walk_unknown_replay(fake)
    page.click("#name-stretch")
    page.fill("#name-name", "gravel")
    page.click("#name-send")
    expect(page.locator("#name-error")).to_have_text(message, timeout=WAIT_MS)
    expect(page.locator("#name-dialog")).to_be_visible()  # kept open to correct it
    assert fake.count("GET", STATUS) <= 1  # the page's one look on open; no job polled
    page.fill("#name-name", "")
    page.click("#name-send")  # checked in the page, not sent
    expect(page.locator("#name-error")).to_contain_text("give the ground a name")
    assert fake.count("POST", STRETCH) == 1


def test_watchers_see_naming_disabled_and_why(browser: Any, static_console: str) -> None:
    page, fake = open_console(browser, static_console)  # a token, no lease
    _walk_unknown_replay(fake)
    expect(page.locator("#name-stretch-span")).to_contain_text("unknown ground",
                                                               timeout=WAIT_MS)
    expect(page.locator("#name-stretch")).to_be_disabled()
    expect(page.locator("#name-stretch-note")).to_have_text("take the lease to name ground")
    page2, _ = open_console(browser, static_console, token=False)
    expect(page2.locator("#name-stretch")).to_be_disabled()
    expect(page2.locator("#name-stretch-note")).to_have_text("needs the operator token")


IMU_ONLY = ["accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z"]
ALL_SENSORS = [*IMU_ONLY, "leg_angle", *(f"current_{i}" for i in range(6))]


def test_an_imu_only_log_greys_the_leg_cycle_fields_and_the_surf_switches(
        browser: Any, static_console: str) -> None:
    page, fake = open_console(browser, static_console, lease_id=LEASE_ID)
    # The lease holder on a legged robot: fc, walk / swim and the surf switches as ever.
    fake.send("state", state(2.0, lease=lease(), sensors=ALL_SENSORS))
    expect(page.locator("#lease-status")).to_have_text("you hold the lease", timeout=WAIT_MS)
    expect(page.locator("#override-gait option[value='swim']")).to_be_attached(timeout=WAIT_MS)
    page.select_option("#override-gait", "swim")  # chosen before the IMU-only replay
    expect(page.locator("#surf-enter")).to_be_enabled(timeout=WAIT_MS)
    expect(page.locator("#fc-line")).to_be_visible()
    expect(page.locator("#mode-now")).to_be_visible()
    # (the header strip shows on narrow screens only: its own hidden flag is what changes)
    expect(page.locator("#strip-mode")).to_have_js_property("hidden", False)
    expect(page.locator("#no-legs")).to_be_hidden()
    expect(page.locator("#surf-no-legs")).to_be_hidden()
    # A replay of an IMU-only robot's log: no leg phase, so nothing of a leg cycle is shown
    # and nothing commands swim gaits; the reason is said on both cards.
    fake.send("state", state(2.1, lease=lease(), sensors=IMU_ONLY))
    expect(page.locator("#no-legs")).to_be_visible(timeout=WAIT_MS)
    expect(page.locator("#no-legs")).to_contain_text("IMU-only")
    expect(page.locator("#fc-line")).to_be_hidden()
    expect(page.locator("#mode-now")).to_be_hidden()
    expect(page.locator("#strip-mode")).to_have_js_property("hidden", True)
    expect(page.locator("#surf-no-legs")).to_be_visible()
    for sel in ("#surf-enter", "#surf-exit", "#arm-switch"):
        expect(page.locator(sel)).to_be_disabled()
    expect(page.locator("#view-no-legs")).to_be_visible()
    # nor can it swim: the catalogue's swim gait is not offered for an override
    expect(page.locator("#override-gait option[value='swim']")).to_be_disabled()
    expect(page.locator("#override-gait option[value='B']")).to_be_enabled()
    expect(page.locator("#override-gait")).to_have_value("B")  # the gait walked, not swim
    # A server that does not say what the source logs (before this field): legged, as before.
    fake.send("state", state(2.2, lease=lease()))
    expect(page.locator("#surf-enter")).to_be_enabled(timeout=WAIT_MS)
    expect(page.locator("#fc-line")).to_be_visible()
    expect(page.locator("#no-legs")).to_be_hidden()
    expect(page.locator("#view-no-legs")).to_be_hidden()
    expect(page.locator("#override-gait option[value='swim']")).to_be_enabled()
    assert page.errors == []  # type: ignore[attr-defined]
