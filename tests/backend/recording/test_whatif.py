"""What-if replay: hand-computed comparison, exact reproduction, a changed config, the CLI."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from backend.cli import main
from backend.models import store
from backend.recording.reader import SensorTrack
from backend.replay.whatif import PipelineRun, Timeline, compare, with_overrides
from pipeline.config import PipelineConfig
from pipeline.frames import FrameBlock

S = 1_000_000_000


def _track(seconds: float, gait: str) -> SensorTrack:
    n = int(seconds * 50)
    z = np.zeros((n, 6))
    block = FrameBlock(np.arange(n, dtype=np.int64) * 20_000_000, z, z, z[:, :3], z[:, :3],
                       np.full(n, 12.0), np.ones(n))
    return SensorTrack(block, [gait] * n)


def test_compare_by_hand() -> None:
    """10 s in gait B: grass 0-5 s, wet sand 5-10 s; the alternative switches to D at 5 s."""
    track = _track(10, "B")
    recorded = PipelineRun(Timeline([S // 2, 6 * S], ["grass", "wet_sand"]), Timeline([], []), 0)
    alternative = PipelineRun(Timeline([S // 2, 55 * S // 10], ["grass", "wet_sand"]),
                              Timeline([5 * S], ["D"]), 1)
    truth = Timeline([0, 5 * S], ["grass", "wet_sand"])
    r = compare(track, recorded, alternative, truth_terrain=truth)
    assert r.duration_s == pytest.approx(10.0) and r.terrain_basis == "truth"
    assert [(d.start_s, d.end_s, d.recorded, d.alternative) for d in r.terrain_differences] == [
        (5.5, 6.0, "grass", "wet_sand")]
    assert [(d.start_s, d.end_s, d.recorded, d.alternative) for d in r.gait_differences] == [
        (5.0, 10.0, "B", "D")]
    # Table 5-2: B 0.816 m/s on grass; on wet sand B 0.516, D 0.666 m/s; J/m 45, 46, 38.
    d_wet = 0.516 * 5.0
    assert r.recorded_time_s == pytest.approx(10.0)
    assert r.alternative_time_s == pytest.approx(5.0 + d_wet / 0.666)
    assert r.time_difference_s == pytest.approx(d_wet / 0.666 - 5.0)
    assert r.recorded_energy_j == pytest.approx(0.816 * 5 * 45 + d_wet * 46)
    assert r.energy_difference_j == pytest.approx(d_wet * (38 - 46))
    assert r.not_estimated_s == 0 and r.unpriced_s == 0 and r.alternative_switches == 1


def test_stretches_the_tables_cannot_price_are_reported_not_guessed() -> None:
    track = _track(4, "B")
    recorded = PipelineRun(Timeline([], []), Timeline([], []), 0)
    alternative = PipelineRun(Timeline([], []), Timeline([2 * S], ["swim"]), 1)
    r = compare(track, recorded, alternative, truth_terrain=Timeline([0], ["surf"]))
    assert r.not_estimated_s == pytest.approx(2.0)
    # Left out of both sides: only the first (equal) half is counted, in time; B on surf has
    # no price, so no energy covers it, and the report says for how long.
    assert r.recorded_time_s == pytest.approx(2.0) == r.alternative_time_s
    assert r.unpriced_s == pytest.approx(2.0) and r.recorded_energy_j == 0.0
    assert r.gait_differences[0].alternative == "swim"


def test_overrides_keep_recorded_fields_and_merge_the_gait_map() -> None:
    base = PipelineConfig(dps=4)
    alt = with_overrides(base, {"strategy": "max_appearance", "gait_map": {"grass": "C"}})
    assert alt.dps == 4 and alt.strategy == "max_appearance"
    assert alt.gait_map["grass"] == "C" and alt.gait_map["concrete"] == base.gait_map["concrete"]
    with pytest.raises(ValueError, match="valid fields"):
        with_overrides(base, {"nonsense": 1})


def test_replaying_with_another_utility_walks_that_utilitys_map() -> None:
    energy = PipelineConfig(utility="energy").gait_map
    # recorded with the speed defaults (Table 5-1): the energy what-if walks the energy map
    assert with_overrides(PipelineConfig(), {"utility": "energy"}).gait_map == energy
    assert energy["dry_sand"] == "B" != PipelineConfig().gait_map["dry_sand"]
    # a recorded hand-made map is the operator's choice and stays
    own = PipelineConfig(gait_map={**PipelineConfig().gait_map, "grass": "D"})
    assert with_overrides(own, {"utility": "energy"}).gait_map == own.gait_map
    # changing anything else keeps the recorded map
    assert with_overrides(PipelineConfig(), {"dps": 5}).gait_map == PipelineConfig().gait_map


# --- end to end on the simulator with a stand-in classifier bank ----------------------------

class TruthBank:
    """Classifies each packet as the terrain under its end (from the course), with every
    fifth packet wrong: a deterministic stand-in for a trained bank, so what differs between
    configurations is the decision strategy, not training noise."""

    terrains = ("concrete", "grass", "dry_sand", "wet_sand")

    def __init__(self, t_ns: np.ndarray, terrain: list[str]) -> None:
        self.t_ns, self.terrain, self.n = t_ns, terrain, 0

    def classify(self, packet: Any) -> tuple[tuple[float, ...], dict[str, float], str]:
        i = min(int(np.searchsorted(self.t_ns, packet.t_end_ns)), len(self.terrain) - 1)
        true = self.terrain[i]
        self.n += 1
        label = self.terrains[(self.terrains.index(true) + 1) % 4] if self.n % 5 == 0 else true
        post = {t: (0.7 if t == label else 0.1) for t in self.terrains}
        return (0.0,), post, label


@pytest.fixture
def fake_training(monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """``backend.models.store.default_model`` returning a TruthBank for the simulated course."""
    from backend.sim.simulate import simulate

    run = simulate("thesis-trials", "B", seed=0, duration_s=140)
    holder: dict[str, Any] = {"t": run.truth.t_ns, "terrain": [str(x) for x in run.truth.terrain]}
    monkeypatch.setattr(store, "default_model",
                        lambda settings, **_: TruthBank(holder["t"], holder["terrain"]))
    return holder


@pytest.mark.slow
def test_simulate_then_replay_reproduces_the_run_and_compares_a_changed_config(
        tmp_path: Path, fake_training: dict[str, Any], capsys: pytest.CaptureFixture[str],
        hash_of: Any) -> None:
    run = tmp_path / "run.mcap"
    assert main(["simulate", "--course", "thesis-trials", "--seed", "0", "--duration", "60",
                 "--adaptive", "-o", str(run), "--json"]) == 0
    sim = json.loads(capsys.readouterr().out)
    assert sim["frames"] == 3000 and sim["terrains"][:2] == ["concrete", "grass"]
    assert sim["gait_switches"] >= 1
    before = hash_of(run)
    # Same configuration: the replay reproduces every recorded estimate and decision.
    assert main(["replay", str(run), "--compare", "--json"]) == 0
    same = json.loads(capsys.readouterr().out)
    assert same["compare"]["terrain_differences"] == []
    assert same["compare"]["gait_differences"] == []
    assert same["terrain_estimates"] > 20 and same["config_changes"] == {}
    # what it found, headless: the terrains' shares and their timeline
    parts = same["terrain_stretches"]
    assert parts[0]["terrain"] == "concrete" and "grass" in same["terrain_share"]
    assert abs(sum(same["terrain_share"].values()) - 1.0) < 1e-9
    assert all(a["end_s"] == b["start_s"] and a["terrain"] != b["terrain"]
               for a, b in zip(parts, parts[1:], strict=False))
    assert sum(same["gait_share"].values()) > 0.999
    # A different strategy and window: its estimates differ somewhere, reported with times.
    alt = tmp_path / "alt.toml"
    alt.write_text('[pipeline]\nstrategy = "max_appearance"\ndps = 7\n')
    assert main(["replay", str(run), "--config", str(alt), "--compare", "--json"]) == 0
    other = json.loads(capsys.readouterr().out)
    assert other["config_changes"]["dps"] == {"recorded": 3, "alternative": 7}
    diffs = other["compare"]["terrain_differences"]
    assert diffs and all(0 <= d["start_s"] < d["end_s"] <= 60.02 for d in diffs)
    assert hash_of(run) == before  # replaying never modifies the recording
    assert main(["replay", str(run), "--config", str(alt), "--compare"]) == 0
    text = capsys.readouterr().out
    assert "terrain estimates differ on" in text and "energy" in text
    line = next(ln for ln in text.splitlines() if ln.startswith("  terrain: "))
    assert "concrete" in line and " %" in line and "terrain timeline (" in text


@pytest.mark.slow
def test_a_fixed_gait_run_shows_where_the_pipeline_would_have_switched(
        tmp_path: Path, fake_training: dict[str, Any], capsys: pytest.CaptureFixture[str]) -> None:
    """The replayed pipeline decides (auto on) even where the recording held one gait."""
    run = tmp_path / "fixed.mcap"
    assert main(["simulate", "--course", "thesis-trials", "--seed", "0", "--duration", "60",
                 "--gait", "B", "-o", str(run), "--json"]) == 0
    capsys.readouterr()
    assert main(["replay", str(run), "--compare", "--json"]) == 0
    c = json.loads(capsys.readouterr().out)["compare"]
    assert c["terrain_differences"] == [] and c["recorded_switches"] == 0
    # B beats A on concrete by speed (Table 5-2 utility), B is grass's gait; dry sand (from
    # ~48 s) is where the pipeline would have switched: to D, the fastest gait there on the
    # calibration (the default expected-utility decision; Table 5-1's map says C).
    diffs = [(d["recorded"], d["alternative"]) for d in c["gait_differences"]]
    assert diffs == [("B", "D")] and c["gait_differences"][0]["start_s"] > 40
    assert c["time_difference_s"] != 0.0


@pytest.mark.slow
def test_adaptive_simulation_switches_gaits_and_records_every_channel(
        tmp_path: Path, fake_training: dict[str, Any], capsys: pytest.CaptureFixture[str]) -> None:
    from backend.recording import Recording

    out = tmp_path / "adaptive.mcap"
    assert main(["simulate", "--course", "thesis-trials", "--seed", "0", "--duration", "120",
                 "--adaptive", "-o", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    rec = Recording.open(out)
    assert set(rec.topics) >= {"/robot/sensors", "/robot/truth", "/power", "/pipeline/packet",
                               "/pipeline/terrain", "/pipeline/gait"}
    walked = rec.sensors().gaits
    assert result["gait_switches"] >= 1 and len(set(walked)) >= 2
    assert rec.metadata["mode"] == "adaptive" and rec.metadata["config"]["pipeline"]["dps"] == 3
    assert rec.summary["gait_switches"] >= 1


def test_simulate_rejects_bad_arguments(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--duration", "-1", "-o", str(tmp_path / "x.mcap")]) == 2
    assert "--duration must be > 0" in capsys.readouterr().err
    assert main(["simulate", "--gait", "Z", "--duration", "1", "-o",
                 str(tmp_path / "x.mcap")]) == 2
    assert "unknown gait" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "missing.mcap")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_simulate_names_runs_in_the_recordings_folder(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str],
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    import re

    monkeypatch.setenv("GAITWISE_RECORDINGS_DIR", str(tmp_path / "runs"))
    assert main(["simulate", "--course", "beach", "--seed", "4", "--gait", "C",
                 "--duration", "3", "--no-pipeline", "--json"]) == 0
    out = Path(json.loads(capsys.readouterr().out)["output"])
    assert out.parent == tmp_path / "runs"
    assert re.fullmatch(r"\d{8}T\d{6}Z-beach-4-[0-9a-f]{8}\.mcap", out.name)
    from backend.recording import Recording

    rec = Recording.open(out)
    assert rec.topics["/robot/sensors"] == 150 and "/pipeline/gait" not in rec.topics
    assert rec.metadata["seed"] == 4 and set(rec.sensors().gaits) == {"C"}
