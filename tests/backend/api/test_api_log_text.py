"""The event log a person can read (issue 12): plain words, wall time, filters, CSV export
that a spreadsheet cannot run as formulas."""

from __future__ import annotations

import csv
import io
import time

from api_harness import AUTH, Harness

from backend.api.routes.state import CSV_COLUMNS, csv_cell

OVERRIDE = "/api/v1/control/override"


def test_log_records_say_what_happened_in_plain_words(h: Harness) -> None:
    before = time.time_ns()
    ana = h.lease("ana")
    h.client.post(OVERRIDE, json={"gait": "B", "expires_s": 30, "reason": "sand ahead"},
                  headers=ana)
    h.client.post(OVERRIDE, json={"gait": "swim"}, headers=ana)  # needs confirmation
    h.runtime.notify("note", "warning", "battery low", {})
    log = h.client.get("/api/v1/log").json()
    texts = [r["text"] for r in log]
    assert "take the control lease by ana - accepted" in texts
    assert 'override to gait B for 30 s by ana ("sand ahead") - accepted' in texts
    refused = next(t for t in texts if t.startswith("override to gait swim"))
    assert "by ana - refused: needs confirmation" in refused
    assert "warning: battery low" in texts
    assert all(before <= r["wall_ns"] <= time.time_ns() for r in log)
    assert {"type", "data", "text", "wall_ns"} == set(log[0])


def test_log_filters_commands_warnings_and_mine(h: Harness) -> None:
    ana = h.lease("ana")
    h.client.post(OVERRIDE, json={"gait": "B"}, headers=ana)
    bob = {**AUTH, "X-Operator": "bob"}
    h.client.post(OVERRIDE, json={"gait": "C"}, headers=bob)  # no lease: refused, audited
    h.runtime.notify("note", "info", "all fine", {})
    h.runtime.notify("note", "error", "sensor failed", {})

    def texts(**params: str) -> list[str]:
        headers = {k: v for k, v in params.items() if k == "X-Operator"}
        query = {k: v for k, v in params.items() if k != "X-Operator"}
        r = h.client.get("/api/v1/log", params=query, headers=headers)
        assert r.status_code == 200, r.text
        return [rec["text"] for rec in r.json()]

    commands = texts(filter="commands")
    assert len(commands) == 3 and all(" by " in t for t in commands)
    warnings = texts(filter="warnings")
    assert "error: sensor failed" in warnings and "all fine" not in warnings
    assert any(t.startswith("override to gait C (no expiry) by bob - refused: the control "
                            "lease is held by") for t in warnings), warnings
    mine = texts(filter="mine", **{"X-Operator": "ana"})
    assert mine == ["take the control lease by ana - accepted",
                    "override to gait B (no expiry) by ana - accepted"]
    r = h.client.get("/api/v1/log", params={"filter": "mine"})
    assert r.status_code == 422 and "X-Operator" in r.text
    r = h.client.get("/api/v1/log", params={"filter": "everything"})
    assert r.status_code == 422 and "commands" in r.text


def test_csv_export_is_the_log_and_cannot_run_formulas(h: Harness) -> None:
    evil = h.lease("=HYPERLINK(\"http://x\")")
    h.client.post(OVERRIDE, json={"gait": "B", "reason": "+1 cmd|' /C calc'!A0"},
                  headers=evil)
    h.runtime.notify("note", "warning", "-2 degrees", {})
    r = h.client.get("/api/v1/log.csv")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    assert "attachment" in r.headers["content-disposition"]
    rows = list(csv.reader(io.StringIO(r.text)))
    assert tuple(rows[0]) == CSV_COLUMNS
    body = rows[1:]
    assert len(body) == len(h.client.get("/api/v1/log", params={"limit": 500}).json())
    for row in body:
        assert len(row) == len(CSV_COLUMNS)
        for cell in row:
            assert not cell.startswith(("=", "+", "-", "@")), row
    operators = {row[CSV_COLUMNS.index("operator")] for row in body}
    assert "'=HYPERLINK(\"http://x\")" in operators
    commands = h.client.get("/api/v1/log.csv", params={"filter": "commands"}).text
    assert "-2 degrees" not in commands and "HYPERLINK" in commands


def test_csv_cells_are_quoted_only_where_a_formula_could_start() -> None:
    assert csv_cell("=1+1") == "'=1+1" and csv_cell("@SUM(A1)") == "'@SUM(A1)"
    assert csv_cell("-5") == "'-5" and csv_cell("+5") == "'+5" and csv_cell("\t=1") == "'\t=1"
    assert csv_cell("ana = ok") == "ana = ok" and csv_cell(None) == "" and csv_cell(3) == "3"
