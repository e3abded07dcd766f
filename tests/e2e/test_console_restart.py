"""The console across a real server restart (issue 12, link and staleness).

``gaitwise serve`` runs as its own process on a fixed free loopback port (the console
alone: no recorder, viser or rerun). It is killed: within a second or two every value greys
out with its age and a full-width banner says "connection lost — reconnecting"; it is
started again on the same port and the page reconnects by itself (backoff 0.5 s .. 8 s),
with no reload. Waits are Playwright expectations (bounded).
"""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import expect

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
TOKEN = "e2e-restart-token"
WAIT_MS = 20_000
START_S = 120  # bounded: the model loads, the loop starts (a loaded 2-core machine)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Serve:
    """``gaitwise serve`` in a subprocess on ``port``; start, kill, start again."""

    def __init__(self, port: int, models_dir: Path, recordings: Path) -> None:
        self.port = port
        self.cmd = [sys.executable, "-m", "backend.cli", "serve", "--host", "127.0.0.1",
                    "--port", str(port), "--token", TOKEN, "--models-dir", str(models_dir),
                    "--recordings-dir", str(recordings), "--no-record", "--no-viser",
                    "--no-rerun", "--course", "beach"]
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def base(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> None:
        self.proc = subprocess.Popen(self.cmd, cwd=ROOT, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + START_S
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                pytest.fail(f"gaitwise serve exited with {self.proc.returncode}")
            try:
                with urllib.request.urlopen(f"{self.base}/api/v1/health", timeout=5) as r:
                    if json.load(r).get("status") in ("ok", "stalled", "idle"):
                        return
            except (urllib.error.URLError, ConnectionError, TimeoutError):
                pass
            time.sleep(0.2)  # polling a subprocess that is starting, bounded by the deadline
        pytest.fail(f"gaitwise serve did not answer within {START_S} s")

    def kill(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=20)


@pytest.fixture
def serve_process(tmp_path: Path, default_model_dir: Path) -> Iterator[Serve]:
    server = Serve(_free_port(), default_model_dir, tmp_path / "recordings")
    try:
        yield server
    finally:
        server.kill()


def test_the_console_greys_out_says_lost_and_reconnects_after_a_restart(
        browser: Any, serve_process: Serve) -> None:
    server = serve_process
    server.start()
    page = browser.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(f"{server.base}/?token={TOKEN}", wait_until="domcontentloaded")
    expect(page.locator("#conn")).to_have_text("live", timeout=WAIT_MS)
    expect(page.locator("#gait-now")).not_to_have_text("?", timeout=WAIT_MS)
    banner = page.locator("#link-banner")
    expect(banner).to_be_hidden()

    server.kill()
    expect(banner).to_be_visible(timeout=5_000)
    expect(banner).to_contain_text("connection lost — reconnecting")
    expect(page.locator("#terrain-card .age")).to_have_text(re.compile(r"^\d+\.\d s old$"))
    expect(page.locator("body")).to_have_class(re.compile(r"\bstale\b"))

    server.start()  # the same port: the page finds it again by itself
    expect(banner).to_be_hidden(timeout=WAIT_MS)
    expect(page.locator("#conn")).to_have_text("live", timeout=WAIT_MS)
    expect(page.locator("#terrain-card .age")).to_be_hidden()
    assert errors == []
    page.close()
