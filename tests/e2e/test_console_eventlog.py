"""The event log a person can read (issue 12): wall-clock and run time, plain words (never
raw JSON), filters commands / warnings / mine, CSV export (the server's, or made in the page
by an older server); a scripted backend, and a real server for the server's CSV."""

from __future__ import annotations

import csv
import io
import json
import re
import urllib.request
from typing import Any

import pytest
from conftest import Browser, LiveServer
from playwright.sync_api import Page, expect
from test_console_v2 import FakeBackend, _until, open_console, state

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


# -- history + live: the seam (the flaky test_csv_export_downloads_the_servers_log) ---------
#
# A page asks GET /log when it starts, then opens /ws; /ws greets it with the newest state
# already sent, and GET /history brings what was published before the socket joined. On the
# real server a command and the states around it share one ``t_ns`` while the simulator's
# frames come late (``Runtime.now_ns`` holds its floor), so the page must not cut history from
# live by time: it lost a command that was in /history only. These tests play that seam.

T_NS = 100_000_000_000


def _store(page: Page, expr: str) -> Any:
    """``expr`` evaluated over the page's own store module (the same instance main.js uses)."""
    return page.evaluate("async () => { const {store, ring} = await import("
                         "new URL('js/store.js', document.baseURI).href); return " + expr + "; }")


def _send_and_wait(page: Page, fake: FakeBackend, kind: str, data: dict[str, Any]) -> None:
    """Send one /ws message and wait until the page has taken it off the socket."""
    before = _store(page, "store.lastMessageMs")
    fake.send(kind, data)
    _until(page, lambda: _store(page, "store.lastMessageMs") > before, f"the page got {kind}")


def _answer_history(page: Page, fake: FakeBackend, messages: list[dict[str, Any]], *,
                    server: str = "s1") -> None:
    _until(page, lambda: fake.held, "the page asked for /history")
    fake.held.pop().fulfill(status=200, content_type="application/json", body=json.dumps(
        {"now_ns": T_NS, "server_id": server, "messages": messages}))


def _reconnect(page: Page, fake: FakeBackend) -> None:
    fake.cut()
    expect(page.locator("#conn")).to_have_text("offline: reconnecting", timeout=WAIT_MS)
    fake.down = False
    _until(page, lambda: fake.sockets, "the page reconnected")


def _command_ids(page: Page) -> list[str]:
    return _store(page, "ring('command').map((c) => c.command_id)")  # type: ignore[no-any-return]


def _hold_history(fake: FakeBackend) -> None:
    fake.replies[("GET", "/log")] = (200, [])  # served before the command was made
    fake.hold.add(("GET", "/history"))


def test_a_command_only_in_history_at_the_greetings_time_is_listed(
        browser: Any, static_console: str) -> None:
    """The lease taken while the socket was connecting: the command is in GET /history only,
    and /ws greets the page with the state published with it (the same ``t_ns``)."""
    page, fake = open_console(browser, static_console, setup=_hold_history)
    lease_cmd = command("c7", "alice", "lease", args={"operator": "alice"}, t_ns=T_NS)
    _send_and_wait(page, fake, "state", state(T_NS / 1e9))  # the greeting
    _answer_history(page, fake, [{"type": "state", "data": state(T_NS / 1e9 - 0.5)},
                                 {"type": "command", "data": lease_cmd},
                                 {"type": "state", "data": state(T_NS / 1e9)}])
    expect(page.locator("#log li").filter(has_text="take the control lease by alice")
           ).to_have_count(1, timeout=WAIT_MS)
    assert _command_ids(page) == ["c7"]
    assert page.errors == []  # type: ignore[attr-defined]


def test_history_and_live_give_each_record_once_also_across_a_reconnect(
        browser: Any, static_console: str) -> None:
    """A record in both GET /history and the socket's queue, one that comes live after the
    history gave it, and the history again after a reconnect: each record once in the store
    (plots, timeline and alarms read it) and in the log; what was made while the page was
    away is there."""
    page, fake = open_console(browser, static_console, setup=_hold_history)
    a = command("a1", "ana", "override", args={"gait": "D", "expires_s": 30}, t_ns=T_NS)
    b = command("b2", "ana", "auto", t_ns=T_NS)
    warn = {**WARNING, "t_ns": T_NS}
    _send_and_wait(page, fake, "state", state(T_NS / 1e9 - 1))  # an older greeting
    _send_and_wait(page, fake, "command", a)  # live, and in the history below
    _answer_history(page, fake, [{"type": "command", "data": a}, {"type": "event", "data": warn},
                                 {"type": "command", "data": b}])
    fake.send("command", b)  # its frame came after the history's answer
    fake.send("event", warn)
    expect(page.locator("#log li")).to_have_count(3, timeout=WAIT_MS)
    _until(page, lambda: _store(page, "ring('event').length") >= 1, "the warning stored")
    _send_and_wait(page, fake, "state", state(T_NS / 1e9 + 0.1))
    assert _command_ids(page) == ["a1", "b2"]
    assert _store(page, "ring('event').length") == 1

    c = command("c3", "ana", "halt", t_ns=T_NS + 10**9, to_state="halted")
    _reconnect(page, fake)  # the server went away; made meanwhile: one more command
    _send_and_wait(page, fake, "state", state(T_NS / 1e9 + 2))
    _answer_history(page, fake, [{"type": "command", "data": a}, {"type": "event", "data": warn},
                                 {"type": "command", "data": b}, {"type": "command", "data": c}])
    expect(page.locator("#log li").filter(has_text="HALT by ana")).to_have_count(1,
                                                                              timeout=WAIT_MS)
    _send_and_wait(page, fake, "state", state(T_NS / 1e9 + 2.1))
    assert _command_ids(page) == ["a1", "b2", "c3"]
    assert _store(page, "ring('event').length") == 1
    expect(page.locator("#log li")).to_have_count(4)
    assert page.errors == []  # type: ignore[attr-defined]


def test_two_events_alike_at_one_time_are_two_by_their_event_id(
        browser: Any, static_console: str) -> None:
    """The server names each event (``event_id``): two warnings with the same words at one
    ``t_ns`` are two records, each once though it came in the history and live."""
    page, fake = open_console(browser, static_console, setup=_hold_history)
    first, second = ({**WARNING, "t_ns": T_NS, "event_id": f"e00000{i}-abc"} for i in (1, 2))
    _send_and_wait(page, fake, "state", state(T_NS / 1e9))
    _send_and_wait(page, fake, "event", second)
    _answer_history(page, fake, [{"type": "event", "data": first},
                                 {"type": "event", "data": second}])
    fake.send("event", first)  # its frame after the history's answer
    _send_and_wait(page, fake, "state", state(T_NS / 1e9 + 0.1))
    expect(page.locator("#log li").filter(has_text="packet dropped")).to_have_count(2)
    assert _store(page, "ring('event').map((e) => e.event_id)") == ["e000001-abc",
                                                                     "e000002-abc"]
    assert page.errors == []  # type: ignore[attr-defined]


def _packet(t_s: float) -> dict[str, Any]:
    return {"t_ns": int(t_s * 1e9), "t_start_ns": int((t_s - 0.6) * 1e9), "cycle_index": 0,
            "gait": "B", "features": [0.1, 0.2], "posteriors": {"grass": 0.9},
            "label": "grass", "usable": True}


def _terrain(t_s: float) -> dict[str, Any]:
    return {"t_ns": int(t_s * 1e9), "terrain": "grass", "confidence": 0.9,
            "strategy": "bayes", "packets_used": 3, "posteriors": {"grass": 0.9}}


def test_the_pipelines_streams_once_each_across_history_live_and_a_reconnect(
        browser: Any, static_console: str) -> None:
    """Packets and terrain estimates (the plots, the timeline): one published after the
    greeting's state but before the socket joined (its t_ns past the greeting's) is not cut;
    one the history gave whose frame comes after the answer is not doubled; after a reconnect
    the history gives only what the page had not."""
    page, fake = open_console(browser, static_console, setup=_hold_history)
    t = T_NS / 1e9
    p0, p1, p2, p3 = (_packet(t + d) for d in (-0.6, 0.1, 0.7, 1.3))
    e1 = _terrain(t - 0.3)
    _send_and_wait(page, fake, "state", state(t))  # the greeting
    _send_and_wait(page, fake, "packet", p2)        # live, and in the history
    _answer_history(page, fake, [{"type": "packet", "data": p0}, {"type": "state",
                                 "data": state(t)}, {"type": "packet", "data": p1},
                                 {"type": "terrain", "data": e1},
                                 {"type": "packet", "data": p2}])
    fake.send("terrain", e1)  # its frame after the history's answer
    _send_and_wait(page, fake, "state", state(t + 0.1))
    packets = "ring('packet').map((p) => p.t_ns)"
    assert _store(page, packets) == [p0["t_ns"], p1["t_ns"], p2["t_ns"]]
    assert _store(page, "ring('terrain').length") == 1

    _reconnect(page, fake)
    _send_and_wait(page, fake, "state", state(t + 2))
    _answer_history(page, fake, [{"type": "packet", "data": p} for p in (p0, p1, p2, p3)]
                    + [{"type": "terrain", "data": e1}])
    _send_and_wait(page, fake, "state", state(t + 2.1))
    assert _store(page, packets) == [p["t_ns"] for p in (p0, p1, p2, p3)]
    assert _store(page, "ring('terrain').length") == 1
    # A restarted server (another server_id) on the same seed: the same t_ns again, but a
    # new run, all of it fed (the plots start it over).
    _reconnect(page, fake)
    _send_and_wait(page, fake, "state", state(t + 3))
    _answer_history(page, fake, [{"type": "packet", "data": p} for p in (p0, p1, p2, p3)],
                    server="s2")
    _send_and_wait(page, fake, "state", state(t + 3.1))
    assert _store(page, packets) == [p["t_ns"] for p in (p0, p1, p2, p3)] * 2
    assert page.errors == []  # type: ignore[attr-defined]


def test_the_log_asks_the_server_again_once_the_socket_is_live(
        browser: Any, static_console: str) -> None:
    """GET /history failed (a timeout under load): what the server logged between the page's
    first GET /log and the socket joining still reaches the log, from GET /log."""
    page, fake = open_console(browser, static_console, setup=_hold_history)
    _until(page, lambda: fake.count("GET", "/log") >= 1, "the first GET /log")
    lease_rec = {"type": "command", "wall_ns": WALL_NS, "text": "take the control lease by "
                 "alice - accepted", "data": command("c8", "alice", "lease", t_ns=T_NS)}
    fake.replies[("GET", "/log")] = (200, [lease_rec])
    _send_and_wait(page, fake, "state", state(T_NS / 1e9))
    _until(page, lambda: fake.held, "the page asked for /history")
    fake.held.pop().fulfill(status=503, content_type="application/json", body="{}")
    shown = page.locator("#log li").filter(has_text="take the control lease by alice")
    t = [T_NS / 1e9]

    def listed() -> bool:  # states keep coming (a silent socket would be reconnected)
        t[0] += 0.05
        fake.send("state", state(t[0]))
        return shown.count() == 1

    _until(page, listed, "the lease command in the log")
    assert len(fake.sockets) == 1 and fake.count("GET", "/history") == 1  # no reconnect
    assert page.errors == []  # type: ignore[attr-defined]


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


def test_the_real_server_a_lease_taken_while_the_page_connects_is_listed(
        browser: Browser, console_server: LiveServer) -> None:
    """The flaky test's race on the real server, made certain: the page's GET /log is served,
    then the lease is taken while its socket is not yet open, with the runtime's clock held
    (as while frames come late: the command and the states after it share one t_ns); then
    the socket opens (greeted with such a state) and GET /history answers."""
    live = console_server
    runtime = live.app.state.ctx.runtime  # type: ignore[attr-defined]
    page = browser.new_page()
    held: dict[str, list[Any]] = {"terrains": [], "history": []}
    page.route("**/api/v1/terrains", lambda r: held["terrains"].append(r))  # holds ws.start
    page.route("**/api/v1/history**", lambda r: held["history"].append(r))
    with page.expect_response(lambda r: "/api/v1/log?" in r.url, timeout=WAIT_MS):
        page.goto(f"{live.base_url}/?token={live.token}", wait_until="domcontentloaded")
    t_held = runtime.now_ns()
    runtime.now_ns = lambda: t_held  # the clock holding its floor
    try:
        req = urllib.request.Request(
            f"{live.base_url}/api/v1/control/lease", json.dumps({"operator": "alice"}).encode(),
            {"Authorization": f"Bearer {live.token}", "Content-Type": "application/json"},
            method="POST")
        with urllib.request.urlopen(req, timeout=30) as r:
            assert r.status == 200
        _until(page, lambda: held["terrains"], "the page asked for /terrains")
        held["terrains"].pop().continue_()
        _until(page, lambda: held["history"], "the socket opened and asked for /history")
        seen = _store(page, "store.lastMessageMs")
        _until(page, lambda: _store(page, "store.lastMessageMs") > seen, "the greeting")
        held["history"].pop().continue_()
        expect(page.locator("#log li").filter(has_text="take the control lease by alice")
               ).to_have_count(1, timeout=WAIT_MS)
        # The list also reloads GET /log once the socket is live, which would list the lease
        # even if the merge had lost it: the store holds only what /history and /ws fed.
        _until(page, lambda: _store(page, "ring('command').filter((c) => c.operator === "
                                          "'alice').length") == 1,
               "the lease command in the store, once")
    finally:
        del runtime.now_ns
