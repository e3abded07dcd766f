"""``gaitwise serve``: the operator console on the simulator (default) or a replayed run.

Prints the console's URL with its operator token (like a notebook server); Ctrl-C stops it
cleanly: the loop stops, the source closes and the recording is finished.
"""

from __future__ import annotations

import argparse
import contextlib
import ipaddress
import os
import secrets
import signal
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any

from backend.core.settings import Settings, load_settings

# Start-up time: the work's imports are inside run(), so `gaitwise --help` and the other
# commands never load what this one needs (numpy, scikit-learn, mcap, rerun...).

SWITCH_INTERVAL_S = 0.001
VIZ_WAIT_S = 30.0  # the rerun binary gives up on its ports after 15 s


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "serve", help="the operator console (browser) on the simulator or a replay",
        description="Run the operator console: the pipeline live on the simulator (or a "
        "replayed recording), the browser console with REST and /ws, the viser 3D view and "
        "the rerun streams. Every flag also reads a GAITWISE_* environment variable "
        "(e.g. GAITWISE_PORT, GAITWISE_TOKEN); flags win.")
    p.add_argument("--host", default=None,
                   help="bind address for the console, viser and rerun (GAITWISE_HOST; "
                   "default 127.0.0.1: only this machine)")
    p.add_argument("--allowed-host", dest="allowed_hosts", action="append", default=None,
                   metavar="NAME",
                   help="another name (or address) the console answers to, e.g. a LAN name; "
                   "repeat for more (GAITWISE_ALLOWED_HOSTS=a,b). Always answered: 127.0.0.1, "
                   "localhost, [::1] and --host; bound to 0.0.0.0, also any IP address. Other "
                   "Host headers are refused (DNS rebinding)")
    p.add_argument("--port", type=int, default=None, help="console port (GAITWISE_PORT, 8000)")
    p.add_argument("--viser-port", type=int, default=None,
                   help="viser 3D view port (GAITWISE_VISER_PORT, 8081)")
    p.add_argument("--rerun-port", type=int, default=None,
                   help="rerun port (GAITWISE_RERUN_PORT, 9876)")
    p.add_argument("--rerun-web-port", type=int, default=None,
                   help="rerun web viewer port (GAITWISE_RERUN_WEB_PORT, 9090)")
    p.add_argument("--source", choices=("sim", "replay"), default=None,
                   help="simulator or replay of --recording (GAITWISE_SOURCE, sim)")
    p.add_argument("--recording", default=None,
                   help="recording to replay: a path or a name in --recordings-dir "
                   "(GAITWISE_RECORDING)")
    p.add_argument("--course", default=None,
                   help="simulator course: beach, thesis-trials, patchwork, surf-drill "
                   "(GAITWISE_COURSE)")
    p.add_argument("--seed", type=int, default=None, help="simulator seed (GAITWISE_SEED, 0)")
    p.add_argument("--leg-type", choices=("rhex", "ninja"), default=None,
                   help="legs of the simulated robot (GAITWISE_LEG_TYPE, rhex)")
    p.add_argument("--token", default=None,
                   help="operator token (GAITWISE_TOKEN; generated and printed when unset)")
    p.add_argument("--recordings-dir", default=None,
                   help="where runs are recorded and listed (GAITWISE_RECORDINGS_DIR)")
    p.add_argument("--no-record", dest="record", action="store_const", const=False,
                   default=None, help="do not record this run (GAITWISE_RECORD=false)")
    p.add_argument("--no-viser", dest="viser", action="store_const", const=False, default=None,
                   help="no viser 3D view (GAITWISE_VISER=false)")
    p.add_argument("--no-rerun", dest="rerun", action="store_const", const=False, default=None,
                   help="no rerun streams (GAITWISE_RERUN=false)")
    p.set_defaults(func=run)


def settings_from_args(args: argparse.Namespace) -> Settings:
    """Flags over GAITWISE_* over defaults (None = flag not given)."""
    names = ("host", "allowed_hosts", "port", "viser_port", "rerun_port", "rerun_web_port",
             "source", "recording", "course", "seed", "leg_type", "token", "recordings_dir",
             "record", "viser", "rerun")
    # load_settings raises a one-line ValueError naming the field, which cli.main prints.
    return load_settings(**{n: getattr(args, n, None) for n in names})


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def console_url(host: str, port: int, token: str) -> str:
    shown = host if host not in ("0.0.0.0", "::") else "127.0.0.1"
    if ":" in shown:
        shown = f"[{shown}]"
    return f"http://{shown}:{port}/?token={token}"


class _SigTerm(KeyboardInterrupt):
    """SIGTERM, taken like Ctrl-C."""


@contextlib.contextmanager
def _sigterm_as_ctrl_c() -> Iterator[None]:
    """SIGTERM ends ``serve`` the way Ctrl-C does: exit 0 with the same final lines.

    uvicorn catches SIGTERM for its graceful shutdown, then restores the handler it found and
    raises the signal again; with Python's default handler that killed the process (143)
    before the recording line was printed. Found here, it raises KeyboardInterrupt instead,
    which ``serve`` already treats as the normal end. Only the main thread may set handlers
    (tests run ``serve`` in other threads; uvicorn then installs none either).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_term(signum: int, frame: object) -> None:
        raise _SigTerm

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run(args: argparse.Namespace) -> int:
    settings = settings_from_args(args)
    if settings.source == "replay":
        from backend.api.app import resolve_replay_path

        resolve_replay_path(settings)  # a missing file is an error now, not in the lifespan
    token = settings.token or secrets.token_urlsafe(16)
    return serve(settings.model_copy(update={"token": token}))


def serve(settings: Settings, *, announce: bool = True) -> int:
    """Run the console until Ctrl-C / SIGTERM; 0 after a clean stop, 2 if it never started."""
    import uvicorn

    from backend.api.app import create_app
    from backend.api.guards import Allowed

    token = settings.token or secrets.token_urlsafe(16)
    settings = settings.model_copy(update={"token": token})
    if not _is_loopback(settings.host):
        print(f"gaitwise: warning: binding {settings.host}: anyone on that network can watch "
              "(commands still need the token)", file=sys.stderr)
        # The Host check refuses names it does not know: say which it knows, so a LAN name
        # that gets "not a name of this console" is one --allowed-host away.
        print(f"gaitwise: answering to {Allowed(settings).describe()}; add a name with "
              "--allowed-host NAME", file=sys.stderr)
    # The live .rrd is written without a footer on purpose (backend/viz/rerun_stream.py);
    # the rerun SDK warns about that once per file. Its Rust log reads RUST_LOG when rerun is
    # imported (later, by the rerun sink); a RUST_LOG the user set wins.
    os.environ.setdefault("RUST_LOG", "warn,re_log_encoding::rrd::file_sink=error")
    # The loop, the sources and the server share one interpreter: a shorter GIL switch
    # interval (default 5 ms) keeps the event loop's sends and the loop's frames on time.
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    app = create_app(settings)
    server = uvicorn.Server(uvicorn.Config(app, host=settings.host, port=settings.port,
                                           log_level="warning", lifespan="on"))
    recorded: list[str] = []

    def tell() -> None:
        while not server.started and not server.should_exit:
            time.sleep(0.05)
        if not server.started:
            return
        port = server.servers[0].sockets[0].getsockname()[1]
        ctx = app.state.ctx
        links = ""
        if ctx is not None and "viz" in ctx.services:
            # The console is up and the loop runs; viser and rerun start alongside it. Wait
            # (bounded) so the banner can list their links.
            ctx.services["viz"].wait(VIZ_WAIT_S)
        if ctx is not None:
            if ctx.runtime.recorder_sink is not None and ctx.runtime.recorder_sink.path:
                recorded.append(str(ctx.runtime.recorder_sink.path))
            for sink in ctx.runtime.sinks:
                url = getattr(sink, "url", None)
                if url:
                    links += f"\n    {sink.name}: {url}"
        if announce:
            print(f"\ngaitwise console on {ctx.runtime.source_name if ctx else settings.source}:"
                  f"\n    {console_url(settings.host, port, token)}{links}"
                  "\n(Ctrl-C stops it and finishes the recording)\n", flush=True)

    threading.Thread(target=tell, name="gaitwise-announce", daemon=True).start()
    with _sigterm_as_ctrl_c():
        try:
            server.run()
        except KeyboardInterrupt:  # uvicorn re-raises Ctrl-C after its graceful shutdown
            pass
    if not server.started:
        print("gaitwise: error: the console did not start (is the port in use?)",
              file=sys.stderr)
        return 2
    if announce:
        print("gaitwise: stopped" + (f"; recording finished: {recorded[0]}" if recorded else ""),
              flush=True)
    return 0
