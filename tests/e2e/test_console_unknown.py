"""The console on unknown terrain, in a real headless Chromium (issue 10 §3).

The console's static files from a plain local HTTP server (conftest's ``static_console``),
and its /ws replaced by Playwright's WebSocket route feeding state and gait messages as the
backend sends them (``StateMsg`` with ``terrain`` "unknown", ``terrain_nearest`` and the reason; a
``GaitDecisionMsg`` holding the gait): the terrain card says "unknown terrain" with what the
classifiers would have said, and the "why" card says the gait was held on unknown terrain.
No simulator runs, so the test does not wait for real ground to be unfamiliar.
"""

from __future__ import annotations

import json
from typing import Any

import pytest
from playwright.sync_api import expect

pytestmark = [pytest.mark.e2e]

WAIT_MS = 20_000
REASON = "3 of the last 3 packets fit no trained terrain (latest score 9.10, threshold 3.20)"


def _state(t_s: float, terrain: str, **extra: Any) -> dict[str, Any]:
    return {"type": "state", "data": {
        "t_ns": int(t_s * 1e9), "source": "sim:beach", "running": True, "stalled": False,
        "gait": "B", "mode": "walk", "fc_hz": 1.703, "control": "auto", "terrain": terrain,
        "terrain_confidence": 0.97, "truth_terrain": "tile", "distance_m": 1.0,
        "power_w": 40.0, "energy_j": 10.0, "battery_v": 24.0, "battery_a": 1.6, **extra}}


def test_terrain_card_and_why_card_say_unknown_terrain(browser: Any, static_console: str
                                                       ) -> None:
    decision = {"type": "gait", "data": {
        "t_ns": int(2e9), "current_gait": "B", "chosen_gait": "B", "switched": False,
        "explanation": {"terrain": "unknown", "confidence": 0.97, "strategy": "bayes",
                        "packets_used": 4, "rule": "... on unknown terrain: hold the gait",
                        "utility": "speed", "value": 1.0, "threshold": 1.05,
                        "alternatives": [],
                        "reason": f"kept B: unknown terrain: {REASON}; the classifiers would "
                                  "say concrete (0.97), not trusted",
                        "wanted_gait": "B"}}}

    def on_ws(ws: Any) -> None:
        for t in (0.0, 0.5, 1.0):
            ws.send(json.dumps(_state(t, "concrete")))
        for t in (1.5, 2.0):
            ws.send(json.dumps(_state(t, "unknown", terrain_nearest="concrete",
                                      terrain_unknown_reason=REASON)))
        ws.send(json.dumps(decision))

    page = browser.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.route_web_socket("**/ws**", on_ws)
    page.goto(static_console + "/index.html", wait_until="domcontentloaded")
    expect(page.locator("#terrain-now")).to_have_text("unknown terrain", timeout=WAIT_MS)
    note = page.locator("#terrain-unknown")
    expect(note).to_be_visible()
    expect(note).to_contain_text("fits no trained terrain")
    expect(note).to_contain_text("the classifiers would say concrete")
    expect(note).to_contain_text("3 of the last 3 packets")
    expect(page.locator("#strip-terrain")).to_contain_text("unknown terrain")
    expect(page.locator("#why-terrain")).to_contain_text("unknown terrain")
    expect(page.locator("#why-reason")).to_contain_text("kept B: unknown terrain")
    assert errors == []
    page.close()


def test_known_terrain_hides_the_unknown_note(browser: Any, static_console: str) -> None:
    def on_ws(ws: Any) -> None:
        ws.send(json.dumps(_state(0.0, "grass")))

    page = browser.new_page()
    page.route_web_socket("**/ws**", on_ws)
    page.goto(static_console + "/index.html", wait_until="domcontentloaded")
    expect(page.locator("#terrain-now")).to_have_text("grass", timeout=WAIT_MS)
    expect(page.locator("#terrain-unknown")).to_be_hidden()
    page.close()
