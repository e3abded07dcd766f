"""One Settings object (pydantic-settings, env prefix GAITWISE_), built once and passed down.

Precedence: command-line flags (passed as keyword overrides), then ``GAITWISE_*`` environment
variables, then the defaults here. Nothing reads settings at import time.
"""

from __future__ import annotations

import ipaddress
import json
import re
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, ValidationError, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

# A host name (labels of letters, digits and hyphens), optionally "*.domain" for every
# subdomain; IP addresses are checked by ipaddress.
_HOST_NAME = re.compile(r"^(\*\.)?([a-z0-9]([a-z0-9-]{0,61}[a-z0-9])?)(\.[a-z0-9]([a-z0-9-]{0,61}"
                        r"[a-z0-9])?)*$")

_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic)/(\[[0-9a-fA-F:]+\]|[^:/\s\[\]]+):\d{1,5}$")


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="GAITWISE_", extra="forbid")

    host: str = Field("127.0.0.1", description="bind address of the console, viser and rerun")
    # NoDecode: GAITWISE_ALLOWED_HOSTS is read by the validator below (a comma-separated list
    # or a JSON list), not by pydantic-settings' JSON-only parsing of list variables.
    allowed_hosts: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="more names (or addresses) the console answers to, "
        "besides 127.0.0.1, localhost, [::1] and --host: e.g. a LAN name (DNS-rebinding guard)")
    port: int = Field(8000, ge=0, le=65535)
    viser_port: int = Field(8081, ge=0, le=65535)
    rerun_port: int = Field(9876, ge=0, le=65535)
    rerun_web_port: int = Field(9090, ge=0, le=65535,
                                description="rerun web viewer (HTTP); rerun_port is its gRPC")
    token: str | None = Field(None, description="operator token; generated when unset")
    source: Literal["sim", "replay", "robot"] = "sim"
    # The live robot link (source=robot): Zenoh endpoints, the robot profile, a Zenoh config.
    connect: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="Zenoh endpoints to connect to (source=robot; "
        "default tcp/127.0.0.1:7447)")
    listen: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="Zenoh endpoints to listen on (source=robot): an "
        "explicit opt-in, e.g. tcp/0.0.0.0:7447 to leave loopback")
    robot_profile: Path | None = Field(None, description="robot profile TOML (source=robot)")
    zenoh_config: Path | None = Field(None, description="Zenoh config file (access control, "
                                      "TLS) for the robot link")
    recording: Path | None = Field(None, description="recording to replay when source=replay")
    course: str = "beach"
    seed: int = 0
    leg_type: Literal["rhex", "ninja"] = "rhex"
    recordings_dir: Path = Path("recordings")
    models_dir: Path | None = Field(
        None, description="trained models; default: the per-user cache folder "
        "(platformdirs), so every folder a command runs in shares one trained model")
    record: bool = True
    viser: bool = True
    rerun: bool = True
    lease_timeout_s: float = Field(10.0, gt=0)
    stall_timeout_s: float = Field(0.5, gt=0)
    state_rate_hz: float = Field(20.0, ge=10.0, le=100.0)
    ws_queue_size: int = Field(256, ge=8)
    ws_stall_s: float = Field(0.5, gt=0, le=60, description="a /ws client whose queue stayed "
                              "full this long is not reading: it is dropped")

    @field_validator("allowed_hosts", "connect", "listen", mode="before")
    @classmethod
    def _split_hosts(cls, value: Any) -> Any:
        if isinstance(value, str):
            text = value.strip()
            return json.loads(text) if text.startswith("[") else [
                h for h in (part.strip() for part in text.split(",")) if h]
        return value

    @field_validator("connect", "listen")
    @classmethod
    def _check_endpoints(cls, endpoints: list[str]) -> list[str]:
        for e in endpoints:
            if not _ENDPOINT.match(e):
                raise ValueError(f"{e!r} is not a Zenoh endpoint: give PROTO/HOST:PORT, e.g. "
                                 "tcp/127.0.0.1:7447 (PROTO tcp, udp, tls or quic)")
        return endpoints

    @field_validator("allowed_hosts")
    @classmethod
    def _check_hosts(cls, hosts: list[str]) -> list[str]:
        return [normalize_host(h) for h in hosts]


def normalize_host(name: str) -> str:
    """``name`` as the console compares Host headers: lower case, an IPv6 address in
    brackets. Raises ValueError saying what is accepted."""
    host = name.strip().lower()
    bare = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    try:
        ip = ipaddress.ip_address(bare)
    except ValueError:
        ip = None
    if ip is not None:
        return f"[{ip}]" if ip.version == 6 else str(ip)
    if host == "*":
        raise ValueError("'*' would answer to any Host header, which is what DNS rebinding "
                         "needs: list the names instead (e.g. robot.lan, or *.lan)")
    if not _HOST_NAME.match(host):
        raise ValueError(f"{name!r} is not a host name: give a name (robot.lan), "
                         "'*.domain' for its subdomains, or an IP address; no scheme, port "
                         "or path")
    return host


def load_settings(**overrides: object) -> Settings:
    """Settings from flags (``overrides``; None means "not given"), env, then defaults.

    Raises
    ------
    ValueError
        One line naming each bad field, its rule and the value given (flag or
        ``GAITWISE_*`` variable), e.g. ``bad setting port: Input should be greater than or
        equal to 0 (got -1)``.
    """
    given = {k: v for k, v in overrides.items() if v is not None}
    try:
        return Settings(**given)  # type: ignore[arg-type]
    except ValidationError as exc:
        raise ValueError(_one_line(exc)) from None


def _one_line(exc: ValidationError) -> str:
    # pydantic's own str() spans several lines and links to its docs; a CLI wants one line.
    parts = []
    for err in exc.errors():
        field = ".".join(str(p) for p in err.get("loc", ())) or "settings"
        parts.append(f"{field}: {err.get('msg', 'invalid')} (got {err.get('input')!r})")
    return "bad setting " + "; ".join(parts)
