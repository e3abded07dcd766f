"""``gaitwise serve`` as a process: SIGTERM ends it like Ctrl-C, and its rerun child never
outlives it, not even a ``kill -9``."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from backend.viz import processes

ROOT = Path(__file__).resolve().parents[3]
START_TIMEOUT_S = 90.0  # bounded: a loaded 2-core machine, the model from the per-user cache


def _serve(tmp_path: Path, *flags: str) -> tuple[subprocess.Popen[str], str]:
    """``gaitwise serve`` on free ports of 127.0.0.1; returns it once it printed its URL."""
    env = {**os.environ, "GAITWISE_RECORDINGS_DIR": str(tmp_path), "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "backend.cli", "serve", "--host", "127.0.0.1", "--port", "0",
         "--viser-port", "0", "--rerun-port", "0", "--rerun-web-port", "0", "--no-viser",
         "--token", "t", *flags], cwd=ROOT, env=env, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + START_TIMEOUT_S
    assert proc.stdout is not None
    seen = ""
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            break
        seen += line
        if re.search(r"http://127\.0\.0\.1:\d+/\?token=t", line):
            return proc, seen
    proc.kill()
    _, err = proc.communicate(timeout=30)
    pytest.fail(f"serve did not start: {seen}{err}")


def _children(pid: int) -> list[int]:
    """Every child of ``pid``, whichever of its threads forked it."""
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            continue
    return out


def _wait_for(cond: object, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():  # type: ignore[operator]
            return True
        time.sleep(0.05)
    return bool(cond())  # type: ignore[operator]


@pytest.mark.slow
def test_sigterm_ends_serve_like_ctrl_c(tmp_path: Path) -> None:
    proc, _ = _serve(tmp_path, "--no-rerun")
    try:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert re.search(r"gaitwise: stopped; recording finished: .*\.mcap", out), out
    assert "Traceback" not in err


@pytest.mark.slow
def test_kill_9_of_serve_takes_its_rerun_child_with_it(tmp_path: Path) -> None:
    proc, _ = _serve(tmp_path)
    child = None
    try:
        rerun = [c for c in _children(proc.pid)
                 if processes.process_info(c).comm.startswith("rerun")]
        assert len(rerun) == 1, [processes.process_info(c) for c in _children(proc.pid)]
        child = rerun[0]
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        # Gone (or a zombie nobody reaped yet: it no longer runs or holds a port).
        assert _wait_for(lambda: not processes.alive(child), 10.0), \
            processes.process_info(child).describe()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if child is not None and processes.alive(child):  # the bug: do not leave it behind
            os.kill(child, signal.SIGKILL)
