"""The simulator against the thesis's speed and energy tables (its fit targets), held out.

Everything is averaged over 5 seeded 20 m trials like the thesis (seeds 0..4; the fit in
backend/sim/fit.py used seeds 100.. so these are held-out trials). The separability test
carries its own reference packetizer, independent of backend/sim/separability.py, and
asserts what the hand-set terrains give, not a thesis accuracy (nothing is fitted to one).
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sklearn.decomposition import PCA
from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
from sklearn.model_selection import LeaveOneGroupOut, cross_val_score
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from threadpoolctl import threadpool_limits

from backend.cli import main as cli_main
from backend.sim import fit
from backend.sim import params as P
from backend.sim import targets as T
from backend.sim.calibrate import calibrate
from backend.sim.courses import Course
from backend.sim.simulate import SimRun, simulate
from backend.sim.terrains import TERRAINS as TERRAIN_NAMES
from backend.sim.trials import speed_gait

TERRAINS = ("concrete", "grass", "dry_sand", "wet_sand")
FCS = (1.146, 1.187, 1.332, 1.703, 2.05)
SEEDS = (0, 1, 2, 3, 4)


@pytest.fixture(scope="module")
def facts() -> dict[str, Any]:
    """facts.json's tables, from the package's copy (the repo does not hold shared/)."""
    return {
        "calibration_ground_speed_mps": {"fc_hz": list(T.FC_HZ), **{
            k: list(v) for k, v in T.GROUND_SPEED_MPS.items()}},
        "calibration_energy_per_metre_j": {"fc_hz": list(T.FC_HZ), **{
            k: list(v) for k, v in T.ENERGY_PER_METRE_J.items()}},
        "table_3_1_optimal_fc": T.TABLE_3_1,
        "table_5_2_value_of_switch": T.TABLE_5_2,
        "legs": {"rhex": {"sit_to_stand_current_a": T.SIT_TO_STAND_A["rhex"]},
                 "ninja": {"sit_to_stand_current_a": T.SIT_TO_STAND_A["ninja"]}},
    }


def test_target_copy_matches_shared_facts(facts: dict[str, Any], shared_dir: Path) -> None:
    path = shared_dir / "thesis" / "facts.json"
    if not path.is_file():
        pytest.skip(f"the shared folder has no thesis facts ({path})")
    real = json.loads(path.read_text())
    for key in ("calibration_ground_speed_mps", "calibration_energy_per_metre_j"):
        for terrain in TERRAINS:
            assert real[key][terrain] == facts[key][terrain]
        assert real[key]["fc_hz"] == facts[key]["fc_hz"]
    for terrain in TERRAINS:
        for k, v in facts["table_3_1_optimal_fc"][terrain].items():
            assert real["table_3_1_optimal_fc"][terrain][k] == v
    for terrain in ("grass", "wet_sand"):
        for k, v in facts["table_5_2_value_of_switch"][terrain].items():
            assert real["table_5_2_value_of_switch"][terrain][k] == v
    for leg in ("rhex", "ninja"):
        assert real["legs"][leg]["sit_to_stand_current_a"] == T.SIT_TO_STAND_A[leg]


@pytest.fixture(scope="module")
def cal() -> dict[str, Any]:
    return calibrate(seeds=5, distance_m=20.0)


def test_calibration_json_shape(cal: dict[str, Any], facts: dict[str, Any]) -> None:
    assert cal["fc_hz"] == facts["calibration_ground_speed_mps"]["fc_hz"]
    for key in ("ground_speed_mps", "energy_per_metre_j"):
        assert set(cal[key]) == set(TERRAINS)
        assert all(len(v) == 5 for v in cal[key].values())
    json.dumps(cal)  # plain JSON


@pytest.mark.parametrize("key", ["ground_speed_mps", "energy_per_metre_j"])
def test_every_terrain_and_fc_within_3_percent_on_held_out_seeds(
        cal: dict[str, Any], facts: dict[str, Any], key: str) -> None:
    # Fit target, measured on held-out seeds 0..4: worst 0.1 % (speed), 1.5 % (J/m).
    target = facts[f"calibration_{key}"]
    for terrain in TERRAINS:
        got = np.asarray(cal[key][terrain])
        want = np.asarray(target[terrain])
        assert np.all(np.abs(got / want - 1) <= 0.03), (terrain, got, want)


def test_table_5_2_points_within_2_percent(cal: dict[str, Any], facts: dict[str, Any]) -> None:
    t52 = facts["table_5_2_value_of_switch"]
    for terrain in ("grass", "wet_sand"):
        b = cal["ground_speed_mps"][terrain][FCS.index(1.703)]  # gait B, fc 1.703
        d = cal["ground_speed_mps"][terrain][FCS.index(2.05)]  # gait D, fc 2.05
        assert b == pytest.approx(t52[terrain]["gait_B_mps"], rel=0.02)
        assert d == pytest.approx(t52[terrain]["gait_D_mps"], rel=0.02)


def test_table_3_1_rederived_equals_thesis(cal: dict[str, Any], facts: dict[str, Any]) -> None:
    for terrain in TERRAINS:
        ref = facts["table_3_1_optimal_fc"][terrain]
        got = cal["table_3_1"][terrain]
        assert got["max_ground_speed_fc"] == ref["max_ground_speed_fc"], terrain
        assert got["acceptable_power_fc"] == ref["acceptable_power_fc"], terrain


def test_legs_on_tile(cal: dict[str, Any], facts: dict[str, Any]) -> None:
    legs = cal["legs"]
    assert legs["terrain"] == "tile"
    fc = np.asarray(legs["fc_hz"])
    rhex, ninja = legs["rhex"], legs["ninja"]
    hi = fc >= 1.7
    assert np.all(np.asarray(ninja["ground_speed_mps"])[hi]
                  > np.asarray(rhex["ground_speed_mps"])[hi])
    assert np.all(np.asarray(ninja["energy_per_metre_j"])
                  > np.asarray(rhex["energy_per_metre_j"]))
    ref = facts["legs"]
    assert rhex["sit_to_stand_peak_a"] == pytest.approx(ref["rhex"]["sit_to_stand_current_a"],
                                                        rel=0.10)
    assert ninja["sit_to_stand_peak_a"] == pytest.approx(
        ref["ninja"]["sit_to_stand_current_a"], rel=0.10)
    assert abs(ninja["idle_current_a"]) < 0.05  # stands without current
    assert rhex["idle_current_a"] > 0.2  # no stable static stance: sustained current


def test_buehler_spikes_at_least_twice_wheel_mode(cal: dict[str, Any]) -> None:
    gv = cal["gait_variants"]
    assert gv["buehler_tripod"]["spike_amplitude_a"] >= 2 * gv["wheel_tripod"][
        "spike_amplitude_a"]


# -- separability (thesis ch. 5) ----------------------------------------------------------

def reference_packets(run: SimRun) -> np.ndarray:
    """One packet per cycle of leg 0: 13 signals resampled to 30 points, shape (n, 390)."""
    f = run.frames
    signals = np.column_stack([f.accel_mps2, f.gyro_radps, f.leg_angle_rad[:, 0],
                               f.motor_current_a])
    wraps = np.flatnonzero(np.diff(f.leg_angle_rad[:, 0]) < -math.pi) + 1
    packets = []
    for start, stop in itertools.pairwise(wraps):
        cycle = signals[start:stop]
        phase = np.arange(len(cycle)) / len(cycle)
        grid = np.arange(30) / 30
        packets.append(np.concatenate([np.interp(grid, phase, cycle[:, j])
                                       for j in range(13)]))
    return np.asarray(packets)


Key = tuple[str, float, float]  # (terrain, fc_hz, noise and irregularity scale)


@pytest.fixture(scope="module")
def packets() -> dict[Key, tuple[np.ndarray, np.ndarray]]:
    """Held-out 20 m trials (seeds 0..4) of every terrain at every fc, nominal, and at
    1.332 Hz with noise and irregularity x3: packets (n, 390) and each packet's seed.

    Simulating them costs a few seconds; the classifier fits below are the expensive part.
    """
    out = {}
    keys = [(fc, 1.0) for fc in FCS] + [(1.332, 3.0)]
    for terrain in TERRAINS:
        for fc, scale in keys:
            runs = [simulate(Course.single(terrain, 25.0), speed_gait(fc), seed=s,
                             distance_m=20.0, noise_scale=scale, irregularity_scale=scale)
                    for s in SEEDS]
            xs = [reference_packets(r) for r in runs]
            trial = [np.full(len(x), s) for s, x in zip(SEEDS, xs, strict=True)]
            out[(terrain, fc, scale)] = (np.concatenate(xs), np.concatenate(trial))
    return out


def _accuracy(data: dict[Key, tuple[np.ndarray, np.ndarray]], terrains: tuple[str, ...],
              fc: float, scale: float = 1.0, folds: int = 5) -> float:
    """Supervised LDA on PCA-2, leave one trial out: train on four trials of every
    terrain, score the fifth; the mean over the five (``folds=1``: train on trials 0..2,
    score 3 and 4)."""
    x = np.concatenate([data[(t, fc, scale)][0] for t in terrains])
    y = np.concatenate([np.full(len(data[(t, fc, scale)][0]), i)
                        for i, t in enumerate(terrains)])
    trial = np.concatenate([data[(t, fc, scale)][1] for t in terrains])
    model = make_pipeline(StandardScaler(), PCA(n_components=2), LinearDiscriminantAnalysis())
    # One BLAS thread: these matrices are small, and on a busy 2-core machine threaded BLAS
    # made each fit about 7x slower (measured 4.8 s vs 0.65 s for one pair); the sweep took
    # 392 s of a loaded suite run before.
    with threadpool_limits(1):
        if folds == 1:
            train = trial <= 2
            return float(model.fit(x[train], y[train]).score(x[~train], y[~train]))
        return float(cross_val_score(model, x, y, groups=trial, cv=LeaveOneGroupOut()).mean())


def test_separability_is_measured_on_held_out_trials_and_falls_on_rougher_ground(
        packets: dict) -> None:
    # Nothing in the simulator is fitted to an accuracy (backend/sim/fit.py fits speed and
    # J/m only): this is what the hand-set terrains give on held-out seeds (supervised LDA
    # on PCA-2, an upper bound for the unsupervised methods, not the thesis's 92.11 %).
    nominal = _accuracy(packets, TERRAINS, 1.332)
    rough = _accuracy(packets, TERRAINS, 1.332, scale=3.0)
    assert nominal >= 0.90, nominal
    assert rough <= nominal - 0.05, (nominal, rough)
    assert rough > 0.5, rough  # still far above chance (25 %)


def test_every_terrain_pair_separable_at_its_best_fc(packets: dict) -> None:
    # Held-out, not fitted (fit.py fits speed and J/m only). Fig 5-6's ordering of the best
    # fc per pair (grass/dry sand at 2.05 Hz, grass/concrete at 1.187 Hz, 1.332 Hz for
    # most) was an output of the old separability fit; on this simulator supervised LDA
    # separates every pair at 98-100 % at every fc (measured, seeds 0..4, also with noise
    # and irregularity x3), so there is no best fc to check, and the report says so. What
    # still holds, and is checked here on one held-out split (trials 0..2 -> 3, 4; 1 fit
    # per pair and fc instead of 5): two-class success at the best fc >= 85 %.
    table = {pair: [_accuracy(packets, pair, fc, folds=1) for fc in FCS]
             for pair in itertools.combinations(TERRAINS, 2)}
    assert all(max(v) >= 0.85 for v in table.values()), table


def test_fit_targets_are_speed_and_energy_only() -> None:
    # The fit writes slip, drive losses and (where a loss would fall below 1) stance
    # currents; irregularity and the terrains' signatures are not among its tables.
    assert set(fit.FITTED_TABLES) == {"SLIP", "DRIVE_LOSS", "STANCE_CURRENT_A"}
    assert fit.FIT_FIRST_SEED >= 100 and max(SEEDS) < fit.FIT_FIRST_SEED
    assert all(isinstance(v, float) for v in P.IRREGULARITY.values())  # one per terrain
    assert set(P.IRREGULARITY) == set(TERRAIN_NAMES)


# -- command line --------------------------------------------------------------------------

def test_cli_calibrate_json_exits_0(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["calibrate", "--json", "--seeds", "1", "--distance", "5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"fc_hz", "ground_speed_mps", "energy_per_metre_j", "table_3_1", "legs",
            "gait_variants"} <= set(out)


@pytest.mark.parametrize("argv", [["calibrate", "--seeds", "0"], ["calibrate", "--bogus"],
                                  ["calibrate", "--distance", "-3"]])
def test_cli_bad_flags_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli_main(argv)
    assert exc.value.code == 2
    assert "Traceback" not in capsys.readouterr().err
