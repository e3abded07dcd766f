"""Opening a Zenoh session for the robot link: loopback unless asked, no multicast scouting.

Both ends run Zenoh in peer mode: one listens (``--listen``, robot-sim's default
``tcp/127.0.0.1:7447``), the other connects (``--connect``, serve's default the same
endpoint) and keeps retrying, so either side may start first and a restarted robot is found
again without restarting serve. Zenoh's own access control and TLS are configured in a Zenoh
config file (``--zenoh-config FILE``, json5), applied first; the endpoints given as flags are
then set over it. Without flags, endpoints the file sets itself (``listen`` / ``connect``)
are used as written; a file that sets none gets the loopback default. Mode, retries and
``exit_on_failure`` are always gaitwise's.
"""

from __future__ import annotations

import ipaddress
import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from backend.core.errors import GaitwiseError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/(\[[0-9a-fA-F:]+\]|[^:/\s\[\]]+)"
                       r":(\d{1,5})$")


def check_endpoint(endpoint: str) -> str:
    """``proto/host:port``; raises ValueError naming what is accepted."""
    m = _ENDPOINT.match(endpoint.strip())
    if m is None or not 0 < int(m.group(3)) < 65536:
        raise ValueError(f"bad Zenoh endpoint {endpoint!r}: give PROTO/HOST:PORT, e.g. "
                         f"{DEFAULT_ENDPOINT} (PROTO one of tcp, udp, tls, quic)")
    return endpoint.strip()


def is_loopback_endpoint(endpoint: str) -> bool:
    host = endpoint.split("/", 1)[1].rsplit(":", 1)[0].strip("[]")
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def session_config(*, connect: Sequence[str] = (), listen: Sequence[str] = (),
                   config_file: Path | str | None = None, defaulted: bool = False) -> Any:
    """A ``zenoh.Config`` for the link (see the module docstring). ``defaulted``: the
    endpoints are the caller's defaults, not flags, so a config file's own win."""
    import zenoh  # start-up time: only the robot link needs it

    connect = [check_endpoint(e) for e in connect]
    listen = [check_endpoint(e) for e in listen]
    if config_file is not None:
        try:
            conf = zenoh.Config.from_file(str(config_file))
        except Exception as exc:  # zenoh raises its own ZError for any bad file
            raise GaitwiseError(f"cannot use Zenoh config {config_file}: {exc}") from None
    else:
        conf = zenoh.Config()
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("mode", '"peer"')
    if not (defaulted and config_file is not None and _sets_endpoints(conf)):
        conf.insert_json5("listen/endpoints", json.dumps(listen))
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    # Keep retrying a robot that is not up (yet, or again) instead of failing to open.
    conf.insert_json5("connect/exit_on_failure", '{"client": false, "peer": false}')
    conf.insert_json5("connect/retry",
                      '{"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2}')
    return conf


def _sets_endpoints(conf: Any) -> bool:
    import zenoh  # start-up time: only the robot link needs it

    base = zenoh.Config()
    return any(conf.get_json(k) != base.get_json(k)
               for k in ("listen/endpoints", "connect/endpoints"))


def open_session(*, connect: Sequence[str] = (), listen: Sequence[str] = (),
                 config_file: Path | str | None = None, defaulted: bool = False) -> Any:
    """Open the session; a port in use or a bad endpoint is a GaitwiseError."""
    import zenoh  # start-up time: only the robot link needs it

    conf = session_config(connect=connect, listen=listen, config_file=config_file,
                          defaulted=defaulted)
    try:
        return zenoh.open(conf)
    except Exception as exc:  # zenoh.ZError: a listen port in use, an unusable address
        raise GaitwiseError(f"cannot open the Zenoh link (listen {list(listen)}, connect "
                            f"{list(connect)}): {exc}") from None
