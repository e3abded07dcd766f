"""One Settings object (pydantic-settings, env prefix GAITWISE_), built once and passed down.

Precedence: command-line flags (passed as keyword overrides), then ``GAITWISE_*`` environment
variables, then the defaults here. Nothing reads settings at import time.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, ValidationError
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="GAITWISE_", extra="forbid")

    host: str = Field("127.0.0.1", description="bind address of the console, viser and rerun")
    port: int = Field(8000, ge=0, le=65535)
    viser_port: int = Field(8081, ge=0, le=65535)
    rerun_port: int = Field(9876, ge=0, le=65535)
    rerun_web_port: int = Field(9090, ge=0, le=65535,
                                description="rerun web viewer (HTTP); rerun_port is its gRPC")
    token: str | None = Field(None, description="operator token; generated when unset")
    source: Literal["sim", "replay"] = "sim"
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
