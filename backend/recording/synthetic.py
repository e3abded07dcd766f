"""Synthetic runs written with the real Recorder: for tests, benchmarks and examples.

No simulator needed: random but seeded sensor values at 50 Hz, ground truth that switches
from concrete to wet sand half-way, and a few events on every other channel, so every code
path of writer, reader, recover, catalogue and replay sees realistic traffic.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from backend.core.samples import Sample, Truth
from backend.core.schemas import (
    AlternativeMsg,
    ExplanationMsg,
    GaitDecisionMsg,
    OperatorCommandMsg,
    PowerMsg,
    TerrainMsg,
)
from backend.recording.writer import Recorder
from pipeline.frames import FRAME_PERIOD_NS, SensorFrame


def synthetic_samples(n: int, *, seed: int = 0, t0_ns: int = 0) -> list[Sample]:
    """n frames at 50 Hz with random values; gait A then D; terrain concrete then wet_sand."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        t = t0_ns + i * FRAME_PERIOD_NS
        frame = SensorFrame(t, rng.uniform(-np.pi, np.pi, 6), rng.normal(size=6),
                            rng.normal(size=3), rng.normal(size=3), float(rng.uniform(11, 13)),
                            float(rng.uniform(0, 5)))
        first_half = i < n // 2
        truth = Truth(t, "concrete" if first_half else "wet_sand", 0.01 * i, 0.0, 0.0, 0.5,
                      0.0)
        out.append(Sample(frame, truth, "A" if first_half else "D"))
    return out


def decision(t_ns: int, current: str, chosen: str) -> GaitDecisionMsg:
    expl = ExplanationMsg(terrain="wet_sand", confidence=0.9, strategy="bayes", packets_used=3,
                          rule="r", utility="speed", value=1.3, threshold=1.05,
                          alternatives=[AlternativeMsg(gait="D", utility=0.6, value=1.3)],
                          reason="why")
    return GaitDecisionMsg(t_ns=t_ns, current_gait=current, chosen_gait=chosen,
                           switched=current != chosen, explanation=expl)


def write_run(path: Path, n: int = 500, *, seed: int = 0, **recorder_kw: object) -> list[Sample]:
    """A complete run on every channel (sensors, truth, power, terrain, gait, command).

    Returns the samples written; ``recorder_kw`` go to ``Recorder``.
    """
    samples = synthetic_samples(n, seed=seed)
    metadata = {"course": "beach", "seed": seed, "leg_type": "rhex",
                "config": {"strategy": "bayes", "dps": 3}, "model_hash": "abc123"}
    with Recorder(path, metadata=metadata, **recorder_kw) as rec:  # type: ignore[arg-type]
        for i, s in enumerate(samples):
            rec.record_sample(s)
            rec.write("/power", PowerMsg(t_ns=s.frame.t_ns, battery_v=12.0, battery_a=2.0,
                                         power_w=24.0, energy_j=0.48 * i, distance_m=0.01 * i))
            if i % 25 == 24:
                rec.write("/pipeline/terrain", TerrainMsg(
                    t_ns=s.frame.t_ns, terrain=s.truth.terrain if s.truth else "?",
                    confidence=0.8, strategy="bayes", packets_used=3))
            if i == n // 2:
                rec.write("/pipeline/gait", decision(s.frame.t_ns, "A", "D"))
            if i == 10:
                rec.write("/operator/command", OperatorCommandMsg(
                    t_ns=s.frame.t_ns, command_id="c1", operator="op", command="lease",
                    accepted=True))
    return samples
