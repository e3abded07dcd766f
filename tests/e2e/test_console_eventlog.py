"""The event log a person can read (issue 12): wall-clock and run time, plain words (never
raw JSON), filters commands / warnings / mine, CSV export (the server's, or made in the page
by an older server); a scripted backend, and a real server for the server's CSV."""

from __future__ import annotations

import csv
import io
import json
import re
from typing import Any

import pytest
from conftest import Browser, LiveServer
from playwright.sync_api import Page, expect
from test_console_v2 import FakeBackend, open_console

pytestmark = [pytest.mark.e2e]

WAIT_MS = 20_000
WALL_NS = 1_765_000_000_000_000_000  # 2025-12-06, UTC


def command(cid: str, operator: str, cmd: str, *, accepted: bool = True, **kw: Any
            ) -> dict[str, Any]:
    return {"t_ns": 65_200_000_000, "command_id": cid, "operator": operator, "command": cmd,
            "args": {}, "reason": "", "from_state": "auto", "to_state": "auto",
            "accepted": accepted, **kw}


WARNING = {"t_ns": 66_000_000_000, "kind": "pipeline", "severity": "warning",
           "message": "packet dropped: the reference leg stopped turning"}
RECORDS = [
    {"type": "command", "wall_ns": WALL_NS, "text": "override to gait D for 30 s by ana - accepted",
     "data": command("c1", "ana", "override", args={"gait": "D", "expires_s": 30},
                     to_state="override:D")},
    {"type": "event", "wall_ns": WALL_NS + 10**9, "text": "warning: " + WARNING["message"],
     "data": WARNING},
]


def rows(page: Page) -> Any:
    return page.locator("#log li:visible")


def test_records_in_plain_words_with_times_and_filters(browser: Any, static_console: str
                                                       ) -> None:
    def setup(fake: FakeBackend) -> None:
        fake.replies[("GET", "/log")] = (200, RECORDS)

    page, fake = open_console(browser, static_console, setup=setup)
    log = page.locator("#log li")
    first = log.filter(has_text="override to gait D for 30 s by ana - accepted")
    expect(first).to_have_count(1, timeout=WAIT_MS)
    expect(first.locator(".rt")).to_have_text("1:05.2")  # run time
    expect(first.locator(".t")).to_have_text(re.compile(r"^\d\d:\d\d:\d\d$"))  # wall clock
    expect(first.locator(".detail")).to_have_text("ana: override · auto → override:D · accepted")
    # Live records come without text: the same plain words, made here; no JSON anywhere.
    fake.send("command", command("c2", "bob", "mode", accepted=False, args={"mode": "swim",
              "gait": None, "confirm": False}, refusal="needs confirmation: not surf",
              code="needs_confirmation", http_status=409))
    fake.send("command", command("c3", "bob", "future_thing", args={"depth_m": 2.5,
              "where": {"x": 1, "y": 2}}))
    refused = log.filter(has_text="switch to swim (its default gait) by bob - refused: "
                                  "needs confirmation: not surf")
    expect(refused).to_have_count(1, timeout=WAIT_MS)
    expect(refused.locator(".detail")).to_contain_text("REFUSED 409")
    expect(log.filter(has_text="future thing (depth_m 2.5, where x 1, y 2) by bob")
           ).to_have_count(1, timeout=WAIT_MS)
    assert "{" not in page.locator("#log").inner_text()
    # The same record from /ws again (the history on reconnect): listed once.
    fake.send("command", RECORDS[0]["data"])
    expect(log).to_have_count(4)

    tools = page.locator("#log-card .log-tools")
    tools.locator("button", has_text="commands").click()
    expect(rows(page)).to_have_count(3)
    expect(rows(page).filter(has_text="packet dropped")).to_have_count(0)
    tools.locator("button", has_text="warnings").click()
    expect(rows(page)).to_have_count(2)  # the warning and the refused command
    page.fill("#operator", "bob")
    tools.locator("button", has_text="mine").click()
    expect(rows(page)).to_have_count(2)
    expect(rows(page).filter(has_text="by ana")).to_have_count(0)
    page.fill("#operator", "")
    expect(rows(page)).to_have_count(0)
    expect(page.locator("#log-card .log-empty")).to_contain_text("type your operator name")
    tools.locator("button", has_text="all").click()
    expect(rows(page)).to_have_count(4)
    assert page.errors == []  # type: ignore[attr-defined]


def test_csv_made_in_the_page_when_the_server_has_none(browser: Any, static_console: str
                                                       ) -> None:
    page, fake = open_console(browser, static_console)  # GET /log: 404 (an older server)
    fake.send("command", command("c9", "=cmd|' /C calc'!A0", "halt", to_state="halted"))
    fake.send("event", WARNING)
    expect(page.locator("#log li")).to_have_count(2, timeout=WAIT_MS)
    page.locator("#log-card .log-tools button", has_text="commands").click()
    with page.expect_download(timeout=WAIT_MS) as dl:
        page.locator("#log-card .log-csv").click()
    path = dl.value.path()
    assert dl.value.suggested_filename == "gaitwise-log.csv"
    table = list(csv.reader(io.StringIO(open(path, encoding="utf-8").read())))
    assert table[0][:4] == ["wall_time_utc", "wall_ns", "run_t_s", "type"]
    assert len(table) == 2, table  # the filter holds: the warning is not exported
    row = dict(zip(table[0], table[1], strict=True))
    assert row["what"] == "halt" and row["run_t_s"] == "65.200"
    assert row["operator"].startswith("'=")  # a spreadsheet shows it as text, never runs it
    assert row["text"].startswith("HALT by ")
    assert page.errors == []  # type: ignore[attr-defined]


def test_csv_export_downloads_the_servers_log(browser: Browser, console_server: LiveServer
                                              ) -> None:
    live = console_server
    page = browser.new_page()
    page.goto(f"{live.base_url}/?token={live.token}", wait_until="domcontentloaded")
    page.fill("#operator", "alice")
    page.click("#lease-take")
    expect(page.locator("#lease-status")).to_have_text("you hold the lease", timeout=WAIT_MS)
    expect(page.locator("#log li").filter(has_text="take the control lease by alice")
           ).to_have_count(1, timeout=WAIT_MS)
    page.locator("#log-card .log-tools button", has_text="commands").click()
    link = page.locator("#log-card .log-csv")
    expect(link).to_have_attribute("href", "/api/v1/log.csv?limit=500&filter=commands")
    with page.expect_download(timeout=WAIT_MS) as dl:
        link.click()
    text = open(dl.value.path(), encoding="utf-8").read()
    table = list(csv.DictReader(io.StringIO(text)))
    assert table and all(r["type"] == "command" for r in table), json.dumps(table)[:400]
    assert any(r["text"].startswith("take the control lease by alice") for r in table), table
