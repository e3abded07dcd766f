"""The surf drill's countdown and naming unknown ground (issue 12), against the scripted
backend of test_console_v2 (Playwright routes for /api/v1, a routed /ws): each test sends the
states it needs. Waits are Playwright expectations (bounded), never fixed sleeps."""

from __future__ import annotations

from typing import Any

import pytest
from playwright.sync_api import expect
from test_console_v2 import WAIT_MS, open_console, state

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
