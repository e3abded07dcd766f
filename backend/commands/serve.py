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
    p.add_argument("--source", choices=("sim", "replay", "robot"), default=None,
                   help="simulator, replay of --recording, or the live robot over Zenoh "
                   "(GAITWISE_SOURCE, sim)")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="robot link: Zenoh endpoint to connect to, repeatable "
                   "(GAITWISE_CONNECT; default tcp/127.0.0.1:7447, where robot-sim listens)")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="robot link: Zenoh endpoint to listen on instead, e.g. "
                   "tcp/0.0.0.0:7447 — an explicit opt-in to leave loopback (GAITWISE_LISTEN)")
    p.add_argument("--robot-profile", default=None, metavar="FILE",
                   help="robot profile TOML: topics, joint names, rates, timeouts "
                   "(GAITWISE_ROBOT_PROFILE; default: Aqua/RHex, see README)")
    p.add_argument("--zenoh-config", default=None, metavar="FILE",
                   help="Zenoh config file (json5) for access control / TLS on the robot link "
                   "(GAITWISE_ZENOH_CONFIG)")
    p.add_argument("--model", default=None, metavar="FILE",
                   help="model file to run (GAITWISE_MODEL; default: the models folder's "
                   "default.json, else the simulated training set's model); terrain names "
                   "given in the console are saved to it. A model trained on another robot "
                   "profile (joint names, sensors) than the source's is refused")
    p.add_argument("--models-dir", default=None, metavar="DIR",
                   help="models folder (GAITWISE_MODELS_DIR; default the per-user cache)")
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
             "record", "viser", "rerun", "connect", "listen", "robot_profile", "zenoh_config",
             "model", "models_dir")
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
        from backend.sources.replay import check_replay_file

        # A missing or bad file is an error now (one line, exit 2), not in the lifespan.
        check_replay_file(resolve_replay_path(settings))
    if settings.source == "robot":
        from backend.sources.robot_profile import load_profile

        load_profile(settings.robot_profile)  # a bad profile is an error now, not later
    check_model(settings)
    token = settings.token or secrets.token_urlsafe(16)
    return serve(settings.model_copy(update={"token": token}))


def check_model(settings: Settings) -> None:
    """Load the model the console will run, against the source's robot profile, now: a
    missing, damaged or mismatched model is one line and exit 2, not a console without a
    pipeline. (Trains the default model first on a fresh machine, as the console would.)"""
    from backend.api.app import source_frame_rate, source_profile
    from backend.models.store import TRAIN_FOR_THE_SIMULATOR, TRAIN_ON_THIS_ROBOT, console_model

    console_model(settings, profile=source_profile(settings), progress=True,
                  advice=TRAIN_FOR_THE_SIMULATOR if settings.source == "sim"
                  else TRAIN_ON_THIS_ROBOT, frames=source_frame_rate(settings))


def serve(settings: Settings, *, announce: bool = True) -> int:
    """Run the console until Ctrl-C / SIGTERM; 0 after a clean stop, 2 if it never started."""
    import uvicorn

    from backend.api.app import create_app
    from backend.api.guards import Allowed
    from backend.api.wsserver import server_config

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
    server = uvicorn.Server(server_config(app, host=settings.host, port=settings.port))
    runtimes: list[Any] = []  # the app's runtime, kept for the shutdown summary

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
            runtimes.append(ctx.runtime)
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
        lines = shutdown_lines(runtimes[0]) if runtimes else []
        print("gaitwise: stopped" + (f"; {lines[0]}" if lines else ""), flush=True)
        for line in lines[1:]:
            print(f"gaitwise: {line}", flush=True)
    return 0


def shutdown_lines(runtime: Any) -> list[str]:
    """What became of this run's recordings, one line each, after ``runtime.stop()``:
    "recording finished: PATH (N messages)" for the one the stop finished, and for every one
    that failed "recording PATH failed: REASON; N messages up to T s kept" (what
    ``gaitwise recover`` would get), so a failed recording is never reported as finished."""
    from backend.recording.writer import describe_outcome  # start-up time, as in serve()

    return [describe_outcome(status) for status in runtime.recording_outcomes()]
