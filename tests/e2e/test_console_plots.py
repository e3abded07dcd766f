"""The console's plots (views/plots.js, vendored uPlot) in a real headless Chromium.

On a new beach run (concrete, then grass, same gait): the four plots fill with data at
1024x768 and 1440x900; the PCA scatter has points in the colours of more than one terrain
(read from the chart's canvas, not only from its data), and the light theme redraws them;
the battery's low-threshold line moves when the input changes, the value is kept across a
reload, a bad value is refused, and a threshold above the voltage publishes ``battery``
{low: true} in the store. Screenshots go to tests/e2e/artifacts/. Waits are bounded
expectations, never wall-clock assertions.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import Error as PlaywrightError
from playwright.sync_api import Page, expect

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

WAIT_MS = 20_000
# Two terrains among the packets: ~8 m of concrete first, one packet per leg cycle.
TERRAINS_MS = 90_000
ARTIFACTS = Path(__file__).parent / "artifacts"  # git-ignored
PLOTS = ("pca", "posteriors", "motion", "battery")
Browser = Any  # conftest.Browser
LiveServer = Any  # conftest.LiveServer


def _open(browser: Browser, live: LiveServer, width: int, height: int) -> Page:
    page = browser.new_page(block_origin=live.viser_origin)
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.errors = errors  # type: ignore[attr-defined]
    page.set_viewport_size({"width": width, "height": height})
    page.goto(live.base_url + "/", wait_until="domcontentloaded")
    expect(page.locator("#conn")).to_have_text(re.compile(r"^live"), timeout=WAIT_MS)
    return page


def _shot(page: Page, name: str) -> None:
    """An artifact for people, never a check (a renderer starved under load may time out)."""
    ARTIFACTS.mkdir(exist_ok=True)
    try:
        page.locator("#plots").scroll_into_view_if_needed(timeout=5_000)
        page.screenshot(path=str(ARTIFACTS / name), animations="disabled", timeout=30_000)
    except PlaywrightError as exc:
        warnings.warn(f"screenshot {name} not taken: {str(exc).splitlines()[0]}", stacklevel=2)


def _wait_points(page: Page, name: str, at_least: int) -> None:
    page.wait_for_function(
        "([id, n]) => Number(document.getElementById(id)?.dataset.points || 0) >= n",
        arg=[f"plot-{name}", at_least], timeout=WAIT_MS)


# Pixels of the PCA chart's canvas in each terrain's colour (terrains.js), by terrain.
_COLOURED_PIXELS = """async () => {
  const { terrainColor } = await import("/js/terrains.js");
  const box = document.getElementById("plot-pca");
  const cv = box.querySelector("canvas");
  const img = cv.getContext("2d").getImageData(0, 0, cv.width, cv.height).data;
  const out = {};
  for (const t of (box.dataset.terrains || "").split(",").filter(Boolean)) {
    const [r, g, b] = terrainColor(t).match(/\\d+/g).map(Number);
    let n = 0;
    for (let i = 0; i < img.length; i += 4) {
      if (img[i] === r && img[i + 1] === g && img[i + 2] === b && img[i + 3] === 255) n++;
    }
    out[t] = n;
  }
  return out;
}"""


def test_plots_fill_at_both_layouts_and_the_scatter_shows_two_terrains(
        browser: Browser, console_server: LiveServer) -> None:
    page = _open(browser, console_server, 1024, 768)
    expect(page.locator("#plots")).to_be_visible(timeout=WAIT_MS)
    for name in PLOTS:
        expect(page.locator(f"#plot-{name} canvas")).to_have_count(1, timeout=WAIT_MS)
    # States at 20 Hz: 40 is two seconds; a packet per leg cycle.
    _wait_points(page, "motion", 40)
    _wait_points(page, "battery", 40)
    _wait_points(page, "posteriors", 3)
    _wait_points(page, "pca", 3)
    page.wait_for_function(
        "() => (document.getElementById('plot-pca').dataset.terrains || '')"
        ".split(',').filter(Boolean).length >= 2", timeout=TERRAINS_MS)
    pixels = page.evaluate(_COLOURED_PIXELS)
    assert sum(1 for n in pixels.values() if n > 0) >= 2, pixels
    _shot(page, "plots-1024x768.png")

    page.set_viewport_size({"width": 1440, "height": 900})
    for name in PLOTS:  # resized with the layout, still drawn
        box = page.locator(f"#plot-{name}")
        expect(box).to_be_visible()
        width = page.evaluate(f"document.querySelector('#plot-{name} canvas').clientWidth")
        assert width >= 190, (name, width)
    _wait_points(page, "pca", 3)
    _shot(page, "plots-1440x900.png")

    # The light theme rebuilds the charts in its colours (one chart per plot, none lost).
    page.locator("#theme-toggle").click()
    expect(page.locator("html")).to_have_attribute("data-theme", "light")
    for name in PLOTS:
        expect(page.locator(f"#plot-{name} canvas")).to_have_count(1, timeout=WAIT_MS)
    _shot(page, "plots-light-1440x900.png")
    page.locator("#theme-toggle").click()  # the theme is kept: leave the shared profile dark
    expect(page.locator("html")).not_to_have_attribute("data-theme", "light")
    assert page.errors == []  # type: ignore[attr-defined]


def test_battery_threshold_moves_the_line_is_kept_and_publishes_low(
        browser: Browser, console_server: LiveServer) -> None:
    page = _open(browser, console_server, 1024, 768)
    _wait_points(page, "battery", 20)
    page.evaluate("""async () => {
      const { subscribe } = await import("/js/store.js");
      window.__battery = [];
      subscribe("battery", (d) => window.__battery.push(d));
    }""")
    box = page.locator("#plot-battery")
    threshold = page.locator("#battery-low-v")
    expect(threshold).to_have_value("21")
    expect(box).to_have_attribute("data-threshold-v", "21", timeout=WAIT_MS)
    before = float(box.get_attribute("data-threshold-y") or "nan")

    # Above the full pack's 25.2 V: the line moves up and the battery is low.
    threshold.fill("30")
    expect(box).to_have_attribute("data-threshold-v", "30", timeout=WAIT_MS)
    after = float(box.get_attribute("data-threshold-y") or "nan")
    assert after < before, (before, after)  # higher volts: nearer the top
    page.wait_for_function("() => window.__battery.some((d) => d.low && d.threshold_v === 30)",
                           timeout=WAIT_MS)
    _shot(page, "plots-battery-low.png")

    # Nonsense is refused (marked, the line stays); the good value is kept across a reload.
    threshold.fill("-3")
    expect(threshold).to_have_attribute("aria-invalid", "true")
    expect(box).to_have_attribute("data-threshold-v", "30")
    page.reload(wait_until="domcontentloaded")
    expect(page.locator("#battery-low-v")).to_have_value("30", timeout=WAIT_MS)
    expect(page.locator("#plot-battery")).to_have_attribute("data-threshold-v", "30",
                                                            timeout=WAIT_MS)
    page.evaluate("localStorage.removeItem('gaitwise.batteryLowV')")  # the profile is shared
    assert page.errors == []  # type: ignore[attr-defined]
