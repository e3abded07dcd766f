"""Engines: what the runtime steps, and how one is built from a trained model.

``Engine`` is the protocol the runtime, headless runs and what-if replays step (``GaitAdaptation``
implements it, and so do the test doubles); ``Rewindable`` adds what a replay seek uses to
rebuild the engine's state cheaply. ``engine_for`` / ``engine_factory`` build
``GaitAdaptation`` engines from a trained ``ClassifierBank`` (with its per-gait trust);
``model_hash_of`` is the hash a recording's metadata names.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

from backend.core.settings import Settings
from backend.models.store import (
    check_packets,
    console_model,
    model_packets,
    model_window_rate,
)
from pipeline.config import PipelineConfig
from pipeline.engine import GaitAdaptation
from pipeline.events import GaitDecision, TerrainEstimate
from pipeline.frames import FrameBlock, SensorFrame
from pipeline.gaits import CATALOGUE

INITIAL_GAIT = "A"


@runtime_checkable
class Engine(Protocol):
    """Frames in, events out; told which gait is walked and whether it decides (``auto``)."""

    auto: bool

    def step(self, frame: SensorFrame, gait: str) -> list[Any]: ...

    def set_gait(self, name: str, *, source: str = "operator") -> None: ...

    def reset(self) -> None: ...


@runtime_checkable
class Hashed(Protocol):
    """A trained model that names itself by a hash (``ClassifierBank.model_hash``)."""

    def model_hash(self) -> str: ...


@runtime_checkable
class Rewindable(Protocol):
    """An engine that can be stepped in blocks, snapshotted and restored (replay seek)."""

    def step_block(self, block: FrameBlock, gaits: Sequence[str]) -> list[Any]: ...

    def snapshot(self) -> Any: ...

    def restore(self, snapshot: Any) -> None: ...

    @property
    def last_estimate(self) -> TerrainEstimate | None: ...

    @property
    def last_decision(self) -> GaitDecision | None: ...


def _bank_of(model: Any) -> Any:
    return model.bank if isinstance(model, GaitAdaptation) else model


def model_config(model: Any) -> PipelineConfig:
    """The default pipeline configuration for a trained model: its packet kind (leg cycles or
    time windows of the length and grid rate it was trained on), everything else the
    defaults."""
    bank = _bank_of(model)
    packets, window_s = model_packets(bank)
    return PipelineConfig(packets=packets, window_s=window_s,
                          window_rate_hz=model_window_rate(bank))


def engine_for(model: Any, *, initial_gait: str = INITIAL_GAIT) -> Any:
    """A stepping engine for a trained model (a ClassifierBank, or an engine already), cutting
    packets the way the model was trained (``model_config``)."""
    if isinstance(model, Engine):
        return model
    # The Bayes filter's per-gait trust travels with the bank.
    return GaitAdaptation(model, model_config(model), initial_gait=initial_gait,
                          trust=getattr(model, "trust", None))


def engine_factory(model: Any) -> Callable[[Any, str], GaitAdaptation]:
    """``(config, initial_gait) -> GaitAdaptation`` for a trained model (bank or engine).

    An engine's bank and per-gait trust are reused, so a what-if runs the same classifiers
    with another configuration. A configuration asking for another packet kind than the
    model was trained on is refused (``ModelFileError``: its classifiers cannot read them).
    """
    bank = _bank_of(model)
    trust = getattr(model, "trust", None)

    def make(config: Any, initial_gait: str) -> GaitAdaptation:
        packets = getattr(config, "packets", None)
        if packets is not None:
            check_packets(bank, packets, float(config.window_s), where="(the one replayed)",
                          theirs="the configuration asks for")
        # The windows' grid is part of what the model learnt, not a knob of the what-if: a
        # configuration (a recording's, made before the rate was stored, says 50 Hz) is run
        # on the model's grid.
        rate = model_window_rate(bank)
        if isinstance(config, PipelineConfig) and config.window_rate_hz != rate:
            config = dataclasses.replace(config, window_rate_hz=rate)
        gait = initial_gait if initial_gait in CATALOGUE else INITIAL_GAIT
        return GaitAdaptation(bank, config, initial_gait=gait, trust=trust)

    return make


def default_engine(settings: Settings, *, profile: dict[str, Any] | None = None,
                   frames: tuple[float | None, str] | None = None) -> GaitAdaptation:
    """The console's pipeline: ``store.console_model`` (``--model`` or the default model,
    checked against the source's robot ``profile`` and, with ``frames`` (Hz, the source's
    name: ``api.app.source_frame_rate``), a window model against the source's frames) as an
    engine.

    ``engine.model_path`` is the file it came from: the console saves terrain names there.
    """
    bank, path = console_model(settings, profile=profile, frames=frames)
    engine = engine_for(bank)
    assert isinstance(engine, GaitAdaptation)
    engine.model_path = path  # type: ignore[attr-defined]
    return engine


def model_hash_of(model: Any) -> str | None:
    """The model hash a recording's metadata names, for a bank or an engine; else None."""
    bank = _bank_of(model)
    if isinstance(bank, Hashed):
        try:
            value = bank.model_hash()
        except Exception:  # a hash is metadata: never fail a run over it
            return None
        return value if isinstance(value, str) else None
    return None
