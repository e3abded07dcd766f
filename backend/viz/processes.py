"""Child processes that die with gaitwise, and who holds a TCP port (Linux ``/proc``).

``spawn`` starts a child that the kernel kills when gaitwise dies, even by ``kill -9``
(``prctl(PR_SET_PDEATHSIG, SIGKILL)`` in the child before it execs; Linux only — elsewhere
the child is started plainly and stopped by its PID on a clean exit). The parent-death signal
fires when the *thread* that forked the child ends (prctl(2)), not the process; so every
child is forked from one spawner thread that lives as long as the process, whichever thread
asked (the lifespan starts sinks from short-lived worker threads).

``port_holders`` names the processes listening on a TCP port, from ``/proc/net/tcp{,6}`` and
the socket links in ``/proc/PID/fd`` (only processes of this user are readable).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import ctypes
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

_PR_SET_PDEATHSIG = 1
_LISTEN = "0A"


def _die_with_parent_fn() -> Callable[[], None] | None:
    """A ``preexec_fn`` that sets the parent-death signal, or None where there is no prctl."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong,
                      ctypes.c_ulong]
    prctl.restype = ctypes.c_int

    def preexec(parent: int = os.getpid()) -> None:
        # Runs in the child between fork and exec: no locks, no allocation-heavy work.
        prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        if os.getppid() != parent:  # the parent died before prctl took effect
            os._exit(1)

    return preexec


class _Spawner:
    """Forks every child from one daemon thread (see the module docstring)."""

    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue[tuple[concurrent.futures.Future[Any], Callable[[], Any]]]
        self._jobs = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    def call(self, fn: Callable[[], Any]) -> Any:
        with self._lock:
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(target=self._run, name="gaitwise-spawner",
                                                daemon=True)
                self._thread.start()
        done: concurrent.futures.Future[Any] = concurrent.futures.Future()
        self._jobs.put((done, fn))
        return done.result()

    def _run(self) -> None:
        while True:
            done, fn = self._jobs.get()
            try:
                done.set_result(fn())
            except BaseException as exc:  # handed to the caller's thread
                done.set_exception(exc)


_SPAWNER = _Spawner()


def spawn(cmd: list[str], **popen_kwargs: Any) -> subprocess.Popen[bytes]:
    """``subprocess.Popen(cmd, **popen_kwargs)``, the child killed when gaitwise dies."""
    preexec = _die_with_parent_fn()
    if preexec is not None:
        popen_kwargs["preexec_fn"] = preexec
    return _SPAWNER.call(lambda: subprocess.Popen(cmd, **popen_kwargs))  # type: ignore[no-any-return]


@dataclass
class ProcessInfo:
    """What ``/proc`` says about one process (empty fields where it is not readable)."""

    pid: int
    ppid: int = 0
    comm: str = ""
    cmdline: list[str] = field(default_factory=list)
    environ: dict[str, str] = field(default_factory=dict)

    def describe(self) -> str:
        shown = " ".join(self.cmdline)[:120] or self.comm or "a process"
        return f"{shown} (pid {self.pid})"


def process_info(pid: int) -> ProcessInfo:
    info = ProcessInfo(pid)
    base = Path(f"/proc/{pid}")
    with contextlib.suppress(OSError, ValueError, IndexError):
        stat = (base / "stat").read_text()
        info.comm = stat[stat.index("(") + 1:stat.rindex(")")]
        info.ppid = int(stat[stat.rindex(")") + 2:].split()[1])
    with contextlib.suppress(OSError):
        info.cmdline = [a.decode("utf-8", "replace")
                        for a in (base / "cmdline").read_bytes().split(b"\0") if a]
    with contextlib.suppress(OSError):
        for item in (base / "environ").read_bytes().split(b"\0"):
            key, sep, value = item.partition(b"=")
            if sep:
                info.environ[key.decode("utf-8", "replace")] = value.decode("utf-8", "replace")
    return info


def alive(pid: int) -> bool:
    """``pid`` exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2:].split()[0] != "Z"


def port_in_use(host: str, port: int) -> bool:
    """Something listens on ``host:port`` (a bind there fails)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        # SO_REUSEADDR as servers set it: a port left in TIME_WAIT is free, a listener not.
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return True
    return False


def port_holders(port: int) -> list[int]:
    """PIDs (of this user) with a socket listening on TCP ``port``, on any address."""
    inodes: set[str] = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with contextlib.suppress(OSError):
            for line in Path(table).read_text().splitlines()[1:]:
                cols = line.split()
                if len(cols) > 9 and cols[3] == _LISTEN and \
                        int(cols[1].rsplit(":", 1)[1], 16) == port:
                    inodes.add(f"socket:[{cols[9]}]")
    if not inodes:
        return []
    pids: list[int] = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        with contextlib.suppress(OSError):
            for fd in (proc / "fd").iterdir():
                with contextlib.suppress(OSError):
                    if os.readlink(fd) in inodes:
                        pids.append(int(proc.name))
                        break
    return pids


def terminate(pid: int, *, timeout_s: float = 5.0) -> bool:
    """SIGTERM ``pid`` (not a child of ours), SIGKILL if it stays; True once it is gone."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, sig)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not alive(pid):
                return True
            time.sleep(0.05)
    return not alive(pid)
