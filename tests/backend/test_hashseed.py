"""A seeded run gives the same events in every process, whatever PYTHONHASHSEED is.

Set iteration order changes with the hash seed, so anything that orders terrains, gaits or
explanation text by iterating a set differs between two processes of the same seeded run
(seen: the engine's terrain order came from iterating the bank's gait frozenset, so every
posterior's key order, the Bayes filter's summation order, and with it the last bits of
the confidences and the ties in "(grass 0.02, wet_sand 0.02)" changed between processes).
Each check runs in fresh interpreters with PYTHONHASHSEED 0, 1 and 2 and compares outputs.
Nothing in pytest's config or conftest pins PYTHONHASHSEED, so the suite's own processes
get a random one each.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.adapt import GaitSwitcher
from pipeline.config import PipelineConfig

REPO = Path(__file__).resolve().parents[2]
SEEDS = ("0", "1", "2")

# The beach course, adaptive, through its first surf entry (at ~43 s), events as recorded
# (the wire model's JSON, as the MCAP writer encodes it).
_RUN = """
import sys
from backend.core.schemas import from_event
from backend.models.store import load_bank
from backend.models.engines import engine_for
from backend.sources.sim import SimSource
from pipeline.events import GaitDecision
from pipeline.gaits import CATALOGUE, get_gait

eng = engine_for(load_bank(sys.argv[1]))
eng.auto = True
lines = []
with SimSource("beach", "A", seed=0, duration_s=float(sys.argv[2])) as src:
    for s in src:
        walked = s.gait if isinstance(s.gait, str) else s.gait.name
        for ev in eng.step(s.frame, walked):
            topic, msg = from_event(ev)
            lines.append(topic + " " + msg.model_dump_json())
            if (isinstance(ev, GaitDecision) and ev.chosen_gait != walked
                    and ev.chosen_gait in CATALOGUE):
                src.command_gait(get_gait(ev.chosen_gait))
                eng.set_gait(ev.chosen_gait, source="command")
print("\\n".join(lines))
"""

# The engine's terrain order for a bank that names its terrains only per gait model.
_TERRAINS = """
from pipeline.learning import bank_terrains

class Model:
    def __init__(self, terrains):
        self.terrains = terrains

class Bank:
    models = {"A": ["concrete", "grass"], "B": ["dry_sand", "wet_sand"], "C": ["grass"],
              "D": ["wet_sand", "tile"], "swim": ["surf", "water"]}
    def gaits(self):
        return list(self.models)
    def model(self, g):
        return Model(self.models[g])

print(bank_terrains(Bank()))
"""


def _run(code: str, *args: str, seed: str) -> str:
    env = {**os.environ, "PYTHONHASHSEED": seed}
    out = subprocess.run([sys.executable, "-c", code, *args], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=180, check=False)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def _first_difference(a: str, b: str) -> str:
    for i, (x, y) in enumerate(zip(a.splitlines(), b.splitlines(), strict=False)):
        if x != y:
            return f"line {i}:\n  {x[:600]}\n  {y[:600]}"
    return f"{len(a.splitlines())} vs {len(b.splitlines())} lines"


def test_bank_terrain_order_is_the_same_for_every_hash_seed() -> None:
    seen = {seed: _run(_TERRAINS, seed=seed) for seed in SEEDS}
    assert len(set(seen.values())) == 1, seen
    # Gait-name order, each model's terrains in its own order, first mention kept.
    assert seen["0"].strip() == str(("concrete", "grass", "dry_sand", "wet_sand", "tile",
                                     "surf", "water"))


def test_seeded_beach_run_gives_the_same_events_for_every_hash_seed(
        default_model_dir: Path) -> None:
    from backend.core.settings import Settings
    from backend.models.store import simulated_model_path

    model = simulated_model_path(Settings(models_dir=default_model_dir, seed=0))
    first = _run(_RUN, str(model), "50", seed=SEEDS[0])
    assert "/pipeline/gait" in first  # the run decided something
    assert '"terrain":"surf"' in first  # and reached the surf
    for seed in SEEDS[1:]:
        other = _run(_RUN, str(model), "50", seed=seed)
        assert other == first, (f"PYTHONHASHSEED={seed} vs {SEEDS[0]}: "
                                + _first_difference(first, other))


@pytest.mark.parametrize("order", [("surf", "water"), ("water", "surf")])
def test_unknown_terrain_explanation_does_not_depend_on_the_posterior_key_order(
        order: tuple[str, str]) -> None:
    # On unknown terrain with a water-side nearest terrain, the "expected" rule names the
    # likely terrains: an exact 0.50 tie between surf and water is ordered by name.
    sw = GaitSwitcher(PipelineConfig().gait_map, rule="expected")
    posteriors = {order[0]: 0.5, order[1]: 0.5, "concrete": 0.0}
    dec = sw.decide_unknown("3 of the last 3 packets fit no trained terrain", nearest="surf",
                            confidence=0.5, strategy="bayes", packets_used=3,
                            current_gait="A", cycles_since_switch=10, posteriors=posteriors)
    assert "(surf 0.50, water 0.50)" in dec.explanation.reason, dec.explanation.reason
