"""Test doubles for the runtime: a source that can stall and a scripted pipeline engine.

``FakeSource`` follows ``backend.sources.base.SensorSource`` (plus the simulator's
``halt``/``resume``); ``FakeEngine`` follows ``GaitAdaptation``'s ``step(frame, gait)`` /
``set_gait`` and emits a terrain estimate and a gait decision every ``every`` frames, for the
terrain the test sets in ``terrain``. ``TruthBank`` is a classifier bank for the real
``GaitAdaptation``: deterministic, trained for gaits A-D only, so the real engine runs with
no training noise.
"""

from __future__ import annotations

import bisect
import dataclasses
import errno
import math
import threading
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel

from backend.core.samples import Sample, Truth
from pipeline.events import Alternative, DecisionExplanation, GaitDecision, TerrainEstimate
from pipeline.frames import FRAME_PERIOD_NS, SensorFrame
from pipeline.gaits import CATALOGUE, TERRAIN_GAITS, Gait

# The committed sample run: beach, seed 0, adaptive, 90 s, gaits A -> B (frame 94) -> C (535)
# -> B (588) -> C (1029) -> D (1748) -> swim (2187, in the surf); see recordings/README.md.
SAMPLE_GAITS = ("A", "B", "C", "D", "swim")  # the gaits it walks: a bank for it needs all
SAMPLE_RUN = Path(__file__).resolve().parents[2] / "recordings/sample/beach-seed0-adaptive.mcap"


class FakeSource:
    """Frames every 20 ms of source time, optionally paced (``period_s``) in wall time.

    ``stall()`` makes the iterator block (no frames) until ``unstall()``; ``heave`` is a
    callable t_s -> heave_m for the truth (a wave). Setting ``nan`` to ``(field, index)``,
    e.g. ``("motor_current_a", 0)``, makes that reading NaN from the next frame on (a sensor
    gone bad; ``nan_since_t_ns`` is the first such frame's time) until it is set to None.
    """

    def __init__(self, *, gait: str = "A", period_s: float | None = 0.005,
                 terrain: str = "concrete", heave: Any = None, n: int | None = None) -> None:
        self._gait = CATALOGUE[gait]
        self.period_s = period_s
        self.terrain = terrain
        self.heave = heave
        self.n = n
        self.commands: list[str] = []
        self.halts = 0
        self.resumes = 0
        self.halted = False
        self.entered = False
        self.exited = False
        self._flowing = threading.Event()
        self._flowing.set()
        self._closed = threading.Event()
        self.produced = 0
        self.nan: tuple[str, int] | None = None
        self.nan_since_t_ns: int | None = None

    def __enter__(self) -> FakeSource:
        self.entered = True
        return self

    def __exit__(self, *exc: object) -> None:
        self.exited = True
        self._closed.set()
        self._flowing.set()

    def stall(self) -> None:
        self._flowing.clear()

    def unstall(self) -> None:
        self._flowing.set()

    def __iter__(self) -> Iterator[Sample]:
        i = 0
        while not self._closed.is_set() and (self.n is None or i < self.n):
            self._flowing.wait()
            if self._closed.is_set():
                return
            if self.period_s:
                time.sleep(self.period_s)
            t_ns = i * FRAME_PERIOD_NS
            t_s = t_ns / 1e9
            heave = float(self.heave(t_s)) if self.heave is not None else 0.0
            frame = SensorFrame(
                t_ns=t_ns, leg_angle_rad=np.zeros(6), motor_current_a=np.full(6, 0.5),
                accel_mps2=np.array([0.0, 0.0, 9.81]), gyro_radps=np.zeros(3),
                battery_v=24.0, battery_a=0.0 if self.halted else 2.0)
            nan = self.nan
            if nan is not None:
                field, index = nan
                bad = getattr(frame, field).copy()
                bad[index] = math.nan
                frame = dataclasses.replace(frame, **{field: bad})
                if self.nan_since_t_ns is None:
                    self.nan_since_t_ns = t_ns
            truth = Truth(t_ns=t_ns, terrain=self.terrain, x_m=0.5 * t_s, y_m=0.0, yaw_rad=0.0,
                          speed_mps=0.0 if self.halted else 0.5, depth_m=0.0, heave_m=heave)
            self.produced += 1
            yield Sample(frame=frame, truth=truth, gait=self._gait.name)
            i += 1

    def command_gait(self, gait: Gait) -> None:
        self.commands.append(gait.name)
        self._gait = gait

    def halt(self) -> None:
        self.halts += 1
        self.halted = True

    def resume(self) -> None:
        self.resumes += 1
        self.halted = False

    @property
    def gait(self) -> Gait:
        return self._gait


def wave(period_s: float = 2.0, amplitude_m: float = 0.5) -> Any:
    return lambda t_s: amplitude_m * math.sin(2 * math.pi * t_s / period_s)


class FakeEngine:
    """Emits TerrainEstimate + GaitDecision for ``terrain`` every ``every`` frames."""

    def __init__(self, terrain: str = "concrete", *, every: int = 10) -> None:
        self.terrain = terrain
        self.every = every
        self.steps = 0
        self.gaits_seen: list[str] = []
        self.set_gaits: list[str] = []
        self.current = "A"
        self.resets = 0
        self.auto = True
        self.fail_at: int | None = None  # step number that raises (a pipeline bug)

    def set_gait(self, name: str, *, source: str = "operator") -> None:
        self.set_gaits.append(f"{name}:{source}")
        self.current = name

    def reset(self) -> None:
        self.resets += 1
        self.steps = 0

    def step(self, frame: SensorFrame, gait: Any) -> list[Any]:
        name = gait if isinstance(gait, str) else gait.name
        self.gaits_seen.append(name)
        self.steps += 1
        if self.fail_at is not None and self.steps == self.fail_at:
            raise RuntimeError("pipeline bug")
        if self.steps % self.every:
            return []
        wanted = TERRAIN_GAITS.get(self.terrain, "swim")
        # Like the real engine: while the operator holds the gait it keeps it, and says what
        # it would have switched to.
        chosen = wanted if self.auto else name
        explanation = DecisionExplanation(
            terrain=self.terrain, confidence=0.9, strategy="maximum_appearance", packets_used=3,
            rule="value_of_switch >= threshold", utility="ground_speed", value=1.2,
            threshold=1.1, alternatives=(Alternative(wanted, 0.8, 1.2),), reason="test",
            wanted_gait=wanted)
        return [
            TerrainEstimate(t_ns=frame.t_ns, terrain=self.terrain, confidence=0.9,
                            strategy="maximum_appearance", packets_used=3),
            GaitDecision(t_ns=frame.t_ns, current_gait=name, chosen_gait=chosen,
                         switched=chosen != name, explanation=explanation),
        ]


def wait(pred: Any, timeout_s: float = 10.0) -> Any:
    """Poll ``pred`` until it is truthy (returns it) or fail after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"condition not met within {timeout_s} s")


class TruthBank:
    """Stand-in for a trained ``ClassifierBank``: each packet is the terrain under its last
    frame, except every fifth cycle, which is the next terrain in ``terrains``.

    Like ``ClassifierBank`` it names the gaits it has classifiers for (A-D), so the engine
    drops a packet of any other gait — or of a gait handed over as anything but its name —
    as ``no_classifier``. Terrain comes from ``observe`` (fed live, e.g. as a source yields
    its samples) or from the truth given at construction (a recording's /robot/truth).
    """

    terrains = ("concrete", "grass", "dry_sand", "wet_sand", "surf", "water")
    gaits: tuple[str, ...] = ("A", "B", "C", "D")

    def __init__(self, truth: Iterable[Truth] = (), *,
                 gaits: Iterable[str] | None = None) -> None:
        if gaits is not None:  # e.g. SAMPLE_GAITS: a bank trained with a swim classifier too
            self.gaits = tuple(gaits)
        self._t: list[int] = []
        self._terrain: list[str] = []
        for x in truth:
            self.observe(x)

    def observe(self, truth: Truth | None) -> None:
        if truth is not None:
            self._t.append(int(truth.t_ns))
            self._terrain.append(str(truth.terrain))

    def model_hash(self) -> str:
        return "truth-bank"

    def classify(self, packet: Any) -> tuple[tuple[float, ...], dict[str, float], str]:
        # The last frame at or before the packet's end: always seen by then, live or not.
        i = max(bisect.bisect_right(self._t, int(packet.t_end_ns)) - 1, 0)
        true = self._terrain[i]
        k = len(self.terrains)
        label = (self.terrains[(self.terrains.index(true) + 1) % k]
                 if packet.cycle_index % 5 == 4 else true)
        return (0.0,), {t: (0.6 if t == label else 0.4 / (k - 1)) for t in self.terrains}, label


class ListSink:
    """Keeps every message in memory (tests and notebooks): ``messages`` is [(topic, msg, t_ns)]."""

    def __init__(self, name: str = "list") -> None:
        self.name = name
        self.messages: list[tuple[str, BaseModel, int]] = []
        self.closed = False

    def handle(self, topic: str, msg: BaseModel, t_ns: int) -> None:
        self.messages.append((topic, msg, t_ns))

    def close(self) -> None:
        self.closed = True

    def of(self, topic: str) -> list[Any]:
        """The messages of one topic, in order."""
        return [m for t, m, _ in self.messages if t == topic]


class FillableDisk:
    """Stands in for the files a ``Recorder`` opens: real files until ``fill()``, then every
    write raises ``OSError(ENOSPC)`` like a full disk. ``install(monkeypatch)`` makes the
    recorder's default opener (``open`` in ``backend.recording.writer``) use it."""

    def __init__(self) -> None:
        self.full = False
        self.opened: list[Path] = []

    def fill(self) -> None:
        self.full = True

    def install(self, monkeypatch: Any) -> FillableDisk:
        import backend.recording.writer as writer

        monkeypatch.setattr(writer, "open", self._open, raising=False)
        return self

    def _open(self, path: Any, mode: str = "rb", buffering: int = -1) -> Any:
        self.opened.append(Path(path))
        return _FillableFile(self, open(path, mode, buffering=buffering))  # noqa: SIM115


class _FillableFile:
    def __init__(self, disk: FillableDisk, f: Any) -> None:
        self._disk, self._f = disk, f

    def write(self, data: bytes) -> int:
        if self._disk.full:
            raise OSError(errno.ENOSPC, "No space left on device")
        return int(self._f.write(data))

    def flush(self) -> None:
        self._f.flush()

    def fileno(self) -> int:
        return int(self._f.fileno())

    def close(self) -> None:
        self._f.close()


def unlabelled_bank(gaits: tuple[str, ...] = ("B", "D")) -> Any:
    """A hand-made bank of two unnamed clusters ("terrain 1", "terrain 2") per gait: a
    stand-in for one trained from unlabelled logs, with no training needed. ``trust`` and
    ``training`` are left for the test to set."""
    from pipeline.bank import ClassifierBank, GaitModel

    bank = ClassifierBank()
    rng = np.random.default_rng(0)
    for g in gaits:
        bank.models[g] = GaitModel(
            gait=g, kind="linear", matrix=rng.normal(size=(390, 2)), offset=np.zeros(2),
            class_names=["terrain 1", "terrain 2"], terrains=["terrain 1", "terrain 2"],
            coef=np.eye(2), intercept=np.zeros(2))
    return bank
