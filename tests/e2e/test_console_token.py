"""The operator token leaves the address bar (issue 9 §1): the console moves ``?token=`` into
the tab's session storage on load (history.replaceState, other parameters kept), so it stays
out of the history and of screenshots, and a reload still commands the robot."""

from __future__ import annotations

import re
from typing import Any

import pytest
from playwright.sync_api import expect

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

WAIT_MS = 20_000
Browser = Any  # conftest.Browser
LiveServer = Any  # conftest.LiveServer


def test_the_token_leaves_the_address_bar_and_a_reload_still_commands(
        browser: Browser, console_server: LiveServer) -> None:
    live = console_server
    page = browser.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(f"{live.base_url}/?panel=log&token={live.token}&x=1#here",
              wait_until="domcontentloaded")
    expect(page.locator("#conn")).to_have_text(re.compile(r"^live"), timeout=WAIT_MS)
    assert page.evaluate("location.search") == "?panel=log&x=1"
    assert page.evaluate("location.hash") == "#here"
    assert live.token not in page.url
    assert page.evaluate("sessionStorage.getItem('gaitwise.token')") == live.token

    page.reload(wait_until="domcontentloaded")
    expect(page.locator("#conn")).to_have_text(re.compile(r"^live"), timeout=WAIT_MS)
    assert live.token not in page.url
    # Commands still carry the token: take the lease, then halt (and resume) the robot.
    page.fill("#operator", "carol")
    page.click("#lease-take")
    expect(page.locator("#lease-status")).to_have_text("you hold the lease", timeout=WAIT_MS)
    page.click("#halt")
    expect(page.locator("#control-now")).to_have_text("halted", timeout=WAIT_MS)
    page.click("#resume")
    expect(page.locator("#control-now")).not_to_have_text("halted", timeout=WAIT_MS)
    assert errors == []
    page.close()
