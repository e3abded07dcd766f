"""The console on the live robot link, in a real headless Chromium: robot-sim as its own
process, the real backend with ``source=robot``.

The operator overrides the gait and the link card says "commanded B (seq N) · robot walks
B, ack M ms"; the robot is killed, the card says LINK LOST, and a HALT (always accepted)
stays "NOT ACKNOWLEDGED" in red. Waits are Playwright expectations (bounded).
"""

from __future__ import annotations

import re
import subprocess
from typing import Any

import pytest
from playwright.sync_api import expect

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

WAIT_MS = 20_000


def test_the_console_shows_the_command_its_ack_and_a_lost_link(
        browser: Any, robot_console_server: tuple[subprocess.Popen[str], Any]) -> None:
    proc, live = robot_console_server
    page = browser.new_page()
    page.goto(f"{live.base_url}/?token={live.token}", wait_until="domcontentloaded")
    expect(page.locator("#conn")).to_have_text(re.compile(r"^live"), timeout=WAIT_MS)
    expect(page.locator("#link-card")).to_be_visible(timeout=WAIT_MS)
    expect(page.locator("#link-up")).to_have_text("link up", timeout=WAIT_MS)
    expect(page.locator("#link-offset")).not_to_have_text("–", timeout=WAIT_MS)
    page.fill("#operator", "ana")
    page.click("#lease-take")
    expect(page.locator("#lease-status")).to_have_text("you hold the lease", timeout=WAIT_MS)
    # An override to the gait the robot walks already sends no command (no ack to show),
    # and until an override holds the gait the pipeline may switch it under the page's eyes
    # (it once switched to the very gait picked from the page). So the first override holds
    # A (a command if the robot walked another gait), and the second, to B, is sure to send
    # one.
    page.fill("#override-reason", "e2e: the link")
    page.select_option("#override-gait", "A")
    page.click("#override-send")
    expect(page.locator("#control-now")).to_have_text("override", timeout=WAIT_MS)
    expect(page.locator("#gait-now")).to_have_text(re.compile(r"^A"), timeout=WAIT_MS)
    page.select_option("#override-gait", "B")
    page.click("#override-send")
    card = page.locator("#link-command")
    expect(card).to_have_text(
        re.compile(r"^commanded B \(seq \d+\) · robot walks B, ack \d+ ms$"), timeout=WAIT_MS)
    seq = re.search(r"seq (\d+)", card.inner_text()).group(1)  # type: ignore[union-attr]
    expect(page.locator("#control-now")).to_have_text("override")  # acked: shown as done
    expect(page.locator("#log li").filter(
        has_text=f"[robot] robot acknowledged override (seq {seq})")
           ).to_have_count(1, timeout=WAIT_MS)

    proc.kill()
    proc.wait(timeout=10)
    expect(page.locator("#link-up")).to_have_text("LINK LOST", timeout=WAIT_MS)
    page.click("#halt")
    nack = page.locator("#link-command .nack")
    expect(nack).to_have_text("NOT ACKNOWLEDGED", timeout=WAIT_MS)
    expect(page.locator("#link-command")).to_contain_text("commanded HALT")
    expect(nack).to_have_css("color", "rgb(229, 72, 77)")  # --bad: red
    assert page.locator("#log li").filter(has_text="NOT ACKNOWLEDGED").count() >= 1
