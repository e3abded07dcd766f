"""Alarms (issue 12): a persistent list with acknowledge, a header badge, no repeats while
active, an optional beep kept across reloads; against a scripted backend in a real Chromium."""

from __future__ import annotations

from typing import Any

import pytest
from conftest import Browser, LiveServer
from playwright.sync_api import expect
from test_console import _screenshot
from test_console_v2 import open_console, state

pytestmark = [pytest.mark.e2e]

WAIT_MS = 20_000
SENSOR = "motor_current_a[left_front]"


def _ack_ok(fake: Any) -> None:
    fake.replies[("POST", "/alarms/ack")] = (200, {
        "accepted": True, "command_id": "c1", "command": "alarm_ack", "operator": "op",
        "from_state": "", "to_state": "", "result": {}})


def test_sensor_failure_and_low_battery_are_raised_acknowledged_and_cleared(
        browser: Any, static_console: str) -> None:
    page, fake = open_console(browser, static_console, setup=_ack_ok)
    region, badge = page.locator("#alarms"), page.locator(".alarm-badge")
    expect(badge).to_have_text("no alarms", timeout=WAIT_MS)
    expect(region).to_be_hidden()  # nothing wrong: no space taken
    for i in range(5):  # the same failure in every state: one alarm, not five
        fake.send("state", state(2.0 + i / 10, failed_sensors=[SENSOR]))
    alarm = region.locator(f'.alarm[data-alarm="sensor:{SENSOR}"]')
    expect(alarm).to_have_count(1, timeout=WAIT_MS)
    expect(alarm).to_have_class("alarm active")
    expect(alarm).to_contain_text("Sensor failed")
    expect(alarm).to_contain_text(SENSOR)
    expect(alarm).to_contain_text("ACTIVE")
    expect(badge).to_have_text("⚠ 1 alarm")

    # Low battery below the default 21 V (the plots view's threshold until it says otherwise).
    fake.send("state", state(3.0, failed_sensors=[SENSOR], battery_v=20.2))
    battery = region.locator('.alarm[data-alarm="battery"]')
    expect(battery).to_contain_text("20.2 V, below 21 V", timeout=WAIT_MS)
    expect(badge).to_have_text("⚠ 2 alarms")
    _screenshot(page, "console_alarms.png")

    # Acknowledged: greyed, still listed while active; it no longer counts.
    alarm.locator("button.alarm-ack").click()
    expect(alarm).to_have_class("alarm acked")
    expect(alarm).to_contain_text("acknowledged")
    expect(alarm.locator("button")).to_have_count(0)
    expect(badge).to_have_text("⚠ 1 alarm")
    fake.send("state", state(3.2, failed_sensors=[SENSOR], battery_v=20.2))
    expect(alarm).to_have_class("alarm acked")  # still the same failure: not raised again

    # Cleared: the acknowledged one goes; the unacknowledged battery stays, amber, to dismiss.
    fake.send("state", state(4.0, failed_sensors=[], battery_v=23.9))
    expect(alarm).to_have_count(0, timeout=WAIT_MS)
    expect(battery).to_have_class("alarm cleared")
    expect(battery).to_contain_text("cleared")
    expect(badge).to_have_text("no alarms")
    # Low again before anyone dismissed it: the same line, active, counted.
    fake.send("state", state(5.0, battery_v=20.0))
    expect(battery).to_have_class("alarm active", timeout=WAIT_MS)
    expect(battery).to_contain_text("2×")
    expect(region.locator(".alarm")).to_have_count(1)
    fake.send("state", state(6.0, battery_v=24.0))
    expect(battery).to_have_class("alarm cleared", timeout=WAIT_MS)
    battery.locator("button", has_text="dismiss").click()
    expect(region.locator(".alarm")).to_have_count(0)
    expect(region).to_be_hidden()
    assert page.errors == []  # type: ignore[attr-defined]


def test_unknown_terrain_nack_and_lost_connection(browser: Any, static_console: str) -> None:
    page, fake = open_console(browser, static_console)
    link = {"up": True, "ever_up": True, "command": {
        "seq": 7, "kind": "gait", "gait": "C", "acked_seq": 6, "status": "not_acknowledged",
        "acknowledged": False, "not_acknowledged": True}}
    fake.send("state", state(2.0, terrain="unknown", terrain_nearest="grass", link=link))
    region = page.locator("#alarms")
    expect(region.locator('.alarm[data-alarm="terrain"]')).to_contain_text(
        "Unknown terrain", timeout=WAIT_MS)
    expect(region.locator('.alarm[data-alarm="nack"]')).to_contain_text(
        "gait C (seq 7) has no ack")
    fake.send("state", state(2.5, link={**link, "up": False, "last_message_age_s": 1.5}))
    expect(region.locator('.alarm[data-alarm="robot-link"]')).to_contain_text(
        "Robot link lost", timeout=WAIT_MS)
    fake.cut()
    expect(region.locator('.alarm[data-alarm="console-link"]')).to_have_class(
        "alarm active", timeout=WAIT_MS)
    assert page.errors == []  # type: ignore[attr-defined]


def test_the_beep_is_off_by_default_and_its_switch_is_kept(browser: Any, static_console: str
                                                           ) -> None:
    page, fake = open_console(browser, static_console)
    page.click(".alarm-badge")  # opens the list (and its sound switch) with nothing in it
    switch = page.locator("#alarms .alarm-sound")
    expect(switch).to_have_text("sound: off", timeout=WAIT_MS)
    switch.click()
    expect(switch).to_have_text("sound: on")
    assert page.evaluate("localStorage.getItem('gaitwise.alarmSound')") == "on"
    page.reload(wait_until="domcontentloaded")
    expect(page.locator(".alarm-badge")).to_have_text("no alarms", timeout=WAIT_MS)
    page.click(".alarm-badge")
    expect(page.locator("#alarms .alarm-sound")).to_have_text("sound: on")
    page.locator("#alarms .alarm-sound").click()
    assert page.evaluate("localStorage.getItem('gaitwise.alarmSound')") == "off"
    assert page.errors == []  # type: ignore[attr-defined]


def test_an_alarm_acked_in_one_page_is_greyed_in_another_and_watchers_cannot_ack(
        browser: Browser, console_server: LiveServer) -> None:
    """A real server: the operator's page acknowledges low battery (a threshold above any
    battery, kept in localStorage, so every page raises it); the watcher's page greys it, and
    a page opened afterwards shows it acknowledged too."""
    live = console_server

    def page_of(token: bool) -> Any:
        page = browser.new_page()
        page.set_viewport_size({"width": 1280, "height": 800})
        page.add_init_script("localStorage.setItem('gaitwise.batteryLowV', '500')")
        errors: list[str] = []
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        page.errors = errors
        page.goto(f"{live.base_url}/" + (f"?token={live.token}" if token else ""),
                  wait_until="domcontentloaded")
        return page

    operator, watcher = page_of(True), page_of(False)
    operator.fill("#operator", "ana")
    alarm_op = operator.locator('#alarms .alarm[data-alarm="battery"]')
    alarm_w = watcher.locator('#alarms .alarm[data-alarm="battery"]')
    expect(alarm_op).to_have_class("alarm active", timeout=WAIT_MS)
    expect(alarm_w).to_have_class("alarm active", timeout=WAIT_MS)
    watch_button = alarm_w.locator("button.alarm-ack")
    expect(watch_button).to_be_disabled()
    expect(watch_button).to_have_attribute("title", "needs the operator token")
    alarm_op.locator("button.alarm-ack").click()
    expect(alarm_op).to_have_class("alarm acked", timeout=WAIT_MS)
    expect(alarm_w).to_have_class("alarm acked", timeout=WAIT_MS)  # via /ws, no reload
    expect(alarm_w).to_contain_text("acknowledged by ana")
    expect(watcher.locator(".alarm-badge")).to_have_text("1 acknowledged")
    late = page_of(False)  # opened after: GET /alarms/acks
    expect(late.locator('#alarms .alarm[data-alarm="battery"]')).to_have_class(
        "alarm acked", timeout=WAIT_MS)
    for p in (operator, watcher, late):
        assert p.errors == []
