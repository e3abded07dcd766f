"""The viser 3D view in a real headless Chromium (software GL), at 1024x768 and 1440x900.

The scene is the real ``ViserScene`` fed the simulator's surf-drill run (sensors, truth, and
a terrain estimate that trails the truth by ``ESTIMATE_LAG_S``, as the pipeline's does), so
each picture shows a chosen moment: on the way out through the surf, and after the lap,
back on the wet sand where the old view had no ground at all. The check is what a user
sees: the canvas is mostly ground, water and sky, not the black void — the share of
near-black pixels in the canvas and the share of ground-coloured pixels in its lower half.
Screenshots go to tests/e2e/artifacts/viser_*.png.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from backend.core.schemas import SensorsMsg, TerrainMsg, TruthMsg
from backend.core.settings import Settings
from backend.sim.courses import get_course
from backend.sim.simulate import simulate

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

ARTIFACTS = Path(__file__).parent / "artifacts"  # git-ignored
ESTIMATE_LAG_S = 1.5
# surf-drill: D on the wet sand, swim from the surf (6 s) until back in it on the way home
# (100 s), D again; the lap ends at 116 s (46 m) and the robot walks on past its start.
SCHEDULE = [(0.0, "D"), (6.0, "swim"), (100.0, "D")]
MOMENTS = ((25.0, "surf"), (123.0, "after_lap"))
SIZES = [(1024, 768), (1440, 900)]
VIEW_MS = 120_000
DARK = 24  # max channel value of a "black void" pixel (viser's dark background is ~ 8)
# The thresholds a user would notice: at most a quarter of the view black, and the lower
# half mostly ground or water. Measured values are in the report and the test output.
MAX_DARK_SHARE = 0.25
MIN_GROUND_SHARE_LOWER_HALF = 0.6


def _drive(scene: Any, run: Any, until_s: float, *, every: int = 5) -> None:
    """Feed ``scene`` the run's frames up to ``until_s`` (s), rendering every ``every``."""
    fb, tb = run.frames, run.truth
    terrains = tb.terrain
    lag = int(ESTIMATE_LAG_S * 50)
    n = min(len(tb), int(until_s * 50))
    for i in range(n):
        t = int(tb.t_ns[i])
        scene.handle("/robot/sensors", SensorsMsg(
            t_ns=t, leg_angle_rad=[float(a) for a in fb.leg_angle_rad[i]],
            motor_current_a=[float(a) for a in fb.motor_current_a[i]],
            accel_mps2=[float(a) for a in fb.accel_mps2[i]],
            gyro_radps=[float(a) for a in fb.gyro_radps[i]], battery_v=float(fb.battery_v[i]),
            battery_a=float(fb.battery_a[i]), gait=str(tb.gait[i])), t)
        scene.handle("/robot/truth", TruthMsg(
            t_ns=t, terrain=str(terrains[i]), x_m=float(tb.x_m[i]), y_m=float(tb.y_m[i]),
            yaw_rad=float(tb.yaw_rad[i]), speed_mps=float(tb.speed_mps[i]),
            depth_m=float(tb.depth_m[i]), heave_m=float(tb.heave_m[i])), t)
        if i % 25 == 0 and i >= lag:
            scene.handle("/pipeline/terrain", TerrainMsg(
                t_ns=t, terrain=str(terrains[i - lag]), confidence=0.9, strategy="bayes",
                packets_used=3), t)
        if i % every == 0 or i == n - 1:
            scene.render_once()
    path = getattr(scene, "_path", None)  # (main's view had no rate-limited trail)
    if path is not None:
        path.flush(math.inf)  # the last points, whatever the flush timer says


@pytest.fixture(scope="module")
def drill_run() -> Any:
    return simulate("surf-drill", SCHEDULE, seed=0, duration_s=130.0)


@pytest.fixture
def scene() -> Iterator[Any]:
    from backend.viz.viser_scene import ViserScene

    s = ViserScene(Settings(host="127.0.0.1", viser_port=0), course=get_course("surf-drill"))
    s.start(run_thread=False)
    try:
        yield s
    finally:
        s.close()


def canvas_shares(png: bytes) -> tuple[float, float]:
    """(share of near-black pixels, share of ground/water pixels in the lower half).

    A "ground/water" pixel is neither near-black nor grey-neutral sky-dark: its brightest
    channel is above ``DARK``. Both shares are over the canvas screenshot.
    """
    img = _pixels(png)
    dark = img.max(axis=2) <= DARK
    lower = img[img.shape[0] // 2:]
    lit = lower.max(axis=2) > DARK
    return float(dark.mean()), float(lit.mean())


def _settled_png(page: Any, scene: Any, *, timeout_s: float) -> bytes:
    """A screenshot of the page (viser's canvas fills it) once the picture has settled: not
    one flat colour, and the same as the one before. Bounded by ``timeout_s``."""
    last: np.ndarray | None = None
    deadline = time.monotonic() + timeout_s
    png = b""
    while time.monotonic() < deadline:
        follow = getattr(scene, "follow_cameras", None)  # (main's view had no camera follow)
        if follow is not None:
            follow()  # places this browser's camera behind the robot
        png = page.screenshot(timeout=VIEW_MS, animations="disabled")
        img = _pixels(png)
        diff = np.abs(img - last).mean() if last is not None and img.shape == last.shape else 1e9
        if os.environ.get("V3D_DEBUG"):
            print(f"settle: std {img.std():.1f} diff {diff:.2f} at {time.monotonic():.1f}")
        if img.std() > 1.0 and diff < 0.5:
            return png
        last = img
    return png


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(BytesIO(png)).convert("RGB")).astype(np.int32)


def test_the_view_shows_ground_not_a_black_void(browser: Any, scene: Any,
                                                drill_run: Any) -> None:
    """In the surf on the way out, then after the lap back on the sand, at both sizes: one
    page (one software-GL renderer on this 2-core machine), resized between pictures."""
    from playwright.sync_api import expect

    page = browser.new_page()
    page.set_viewport_size({"width": SIZES[0][0], "height": SIZES[0][1]})
    page.goto(scene.url, wait_until="domcontentloaded")
    expect(page.locator("canvas").first).to_be_visible(timeout=VIEW_MS)
    ARTIFACTS.mkdir(exist_ok=True)
    failures = []
    for (moment_s, where), sizes in zip(MOMENTS, (SIZES, SIZES[::-1]), strict=True):
        _drive(scene, drill_run, moment_s)
        for w, h in sizes:
            page.set_viewport_size({"width": w, "height": h})
            png = _settled_png(page, scene, timeout_s=VIEW_MS / 1000)
            name = f"viser_{where}_{w}x{h}.png"
            (ARTIFACTS / name).write_bytes(png)
            dark, lit = canvas_shares(png)
            print(f"{name}: dark share {dark:.3f}, lit share of the lower half {lit:.3f}")
            if dark > MAX_DARK_SHARE:
                failures.append(f"{name}: {dark:.0%} of the view is black")
            if lit < MIN_GROUND_SHARE_LOWER_HALF:
                failures.append(f"{name}: only {lit:.0%} of the lower half shows ground")
    assert not failures, failures
