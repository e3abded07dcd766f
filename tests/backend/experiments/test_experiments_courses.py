"""Closed-loop course runs: fixed gaits, the thesis's rule, ours and the oracle."""

from __future__ import annotations

import pytest

from backend.experiments import courses as co
from backend.sim.courses import Course


def test_oracle_and_fixed_runs_cover_a_short_course() -> None:
    course = Course(name="mini", patches=(("concrete", 4.0), ("dry_sand", 4.0)))
    oracle = co.closed_loop(course, "oracle", seed=0)
    fixed = co.closed_loop(course, "fixed A", seed=0)
    assert oracle.finished and fixed.finished
    assert oracle.distance_m >= 8.0
    # The speed oracle walks the fastest gait: B on concrete (0.90 vs A's 0.77 m/s), then D
    # on dry sand (0.60 m/s); it starts in A, so two switches.
    assert oracle.switches == 2
    assert oracle.wrong_gait_fraction < 0.05
    assert fixed.switches == 0
    # Judged against the speed rule fed the true terrain (A on concrete, C on dry sand): A
    # is wrong for the dry-sand half; against the speed oracle it is wrong everywhere.
    assert 0.3 < fixed.wrong_gait_fraction < 0.7
    assert fixed.off_oracle_fraction > 0.9
    assert oracle.time_s is not None and oracle.energy_j is not None and oracle.energy_j > 0
    # The energy oracle: A on concrete (44 vs B's 46 J/m), B on dry sand (52 vs C's 58.5).
    frugal = co.closed_loop(course, "oracle energy", seed=0, utility="energy")
    assert frugal.finished and frugal.switches == 1
    assert frugal.energy_j is not None and frugal.energy_j < oracle.energy_j
    assert frugal.time_s is not None and frugal.time_s > oracle.time_s


def test_rule_reference_keeps_what_the_switching_rule_keeps() -> None:
    # Beach order, speed utility from A (hand-read from the Table 5-2 speeds in
    # pipeline/adapt.py): grass B (0.816 vs A 0.708 m/s), dry sand C, wet sand D; on the way
    # back D stays on dry sand (C is slower), grass B again, and B stays on concrete (A 0.77
    # < B 0.90 m/s), where Table 5-1 alone would say A.
    ref = co.RuleReference("speed", initial_gait="A")
    walk = ["concrete", "grass", "dry_sand", "wet_sand", "surf", "wet_sand", "dry_sand",
            "grass", "concrete"]
    assert [ref.gait(t, "A") for t in walk] == ["A", "B", "C", "D", "swim", "D", "D", "B", "B"]
    assert ref.gait("concrete", "A") == "B"  # same terrain again: no change
    # Energy utility, the energy map (pipeline.config.default_gait_map): B on dry sand (52
    # vs C's 58.5 J/m), so on the way back D leaves for B (65 / 52 = 1.25), not for C; and B
    # stays on concrete, A's 44 vs 46 J/m being under the 5 % threshold.
    eref = co.RuleReference("energy", initial_gait="A")
    assert [eref.gait(t, "A") for t in walk] == ["A", "B", "B", "D", "swim", "D", "B", "B",
                                                  "B"]
    # Our expected-utility rule fed the true terrain walks the fastest gait on each: B on
    # concrete (0.90 / 0.77 = 1.17 >= 1.05) at once, D on dry sand (0.60 vs C's 0.535).
    xref = co.RuleReference("speed", initial_gait="A", decision="expected")
    assert [xref.gait(t, "A") for t in walk] == ["B", "B", "D", "D", "swim", "D", "D", "B",
                                                  "B"]


def test_oracle_policy_picks_the_best_gait_of_its_utility() -> None:
    # Hand-read from the calibration tables in pipeline/adapt.py (facts.json).
    speed, energy = co.OraclePolicy("speed"), co.OraclePolicy("energy")
    assert [speed.gait(t, "A") for t in ("concrete", "grass", "dry_sand", "wet_sand")] == \
        ["B", "B", "D", "D"]
    assert [energy.gait(t, "A") for t in ("concrete", "grass", "dry_sand", "wet_sand")] == \
        ["A", "B", "B", "D"]
    assert speed.gait("surf", "D") == "swim" and energy.gait("water", "A") == "swim"
    assert speed.gait("moon_dust", "C") == "C"  # nothing known: keep the gait
    with pytest.raises(ValueError, match="energy"):
        co.closed_loop(Course(name="m", patches=(("concrete", 1.0),)), "oracle", seed=0,
                       utility="joy")


def test_unknown_course_names_the_valid_ones() -> None:
    with pytest.raises(ValueError, match="beach"):
        co.course_comparison("moon")


@pytest.fixture(scope="module")
def beach():  # type: ignore[no-untyped-def]
    # The real beach course (84 m out and back) with the full-size training walks.
    return co.course_comparison("beach", seed=0, quick=False)


@pytest.mark.slow
def test_beach_table_has_every_run(beach) -> None:  # type: ignore[no-untyped-def]
    runs = beach.columns["run"]
    assert runs[4:] == ["thesis", "ours", "oracle",
                        "thesis energy", "ours energy", "oracle energy",
                        "thesis tradeoff", "ours tradeoff", "oracle tradeoff"]
    assert {"fixed A", "fixed B", "fixed C", "fixed D"} == set(runs[:4])
    assert beach.columns["utility"] == [None] * 4 + ["speed"] * 3 + ["energy"] * 3 \
        + ["tradeoff"] * 3
    assert all(beach.columns["finished"])
    by = dict(zip(runs, beach.columns["wrong_gait_fraction"], strict=True))
    off = dict(zip(runs, beach.columns["off_oracle_fraction"], strict=True))
    assert all(by[o] < 0.02 and off[o] < 0.02
               for o in ("oracle", "oracle energy", "oracle tradeoff"))
    energy = dict(zip(runs, beach.columns["energy_j"], strict=True))
    time = dict(zip(runs, beach.columns["time_s"], strict=True))
    # Each oracle is best at what it optimises.
    assert energy["oracle energy"] < energy["oracle"] and time["oracle"] < time["oracle energy"]
    assert set(beach.meta["vs_oracle"]) == {"thesis", "ours", "thesis energy", "ours energy",
                                            "thesis tradeoff", "ours tradeoff"}


@pytest.mark.slow
def test_our_gait_adaptation_is_near_the_oracle_on_the_beach(beach) -> None:  # type: ignore[no-untyped-def]
    ratios = beach.meta["vs_oracle"]["ours"]
    assert ratios["time"] <= 1.10 and ratios["energy"] <= 1.10


@pytest.mark.slow
def test_energy_utility_is_near_the_energy_oracle_on_the_beach(beach) -> None:  # type: ignore[no-untyped-def]
    ratios = beach.meta["vs_oracle"]["ours energy"]
    assert ratios["time"] <= 1.10 and ratios["energy"] <= 1.10


def _fixed_best(beach, col: str) -> float:  # type: ignore[no-untyped-def]
    return min(v for r, v in zip(beach.columns["run"], beach.columns[col], strict=True)
               if r.startswith("fixed") and v is not None)


@pytest.mark.slow
def test_our_gait_adaptation_never_loses_more_than_1_percent_to_the_fastest_fixed_gait(
        beach) -> None:  # type: ignore[no-untyped-def]
    # Issue 10 sec. 4: beat the best fixed gait on >= 4 of 5 seeds (measured over seeds by
    # backend.experiments.robustness, too slow for a test) and never lose by more than 1 %.
    # On the per-foot simulator seed 0, measured: 154.7 s vs fixed D 159.4 s (-2.9 %) with
    # the expected-utility decision; Table 5-1's map (decision="map") lost: 160.4 s (+0.6 %),
    # C on dry sand being slower than D.
    ours = dict(zip(beach.columns["run"], beach.columns["time_s"], strict=True))["ours"]
    assert ours <= 1.01 * _fixed_best(beach, "time_s")


@pytest.mark.slow
def test_energy_utility_uses_less_energy_than_every_fixed_gait(beach) -> None:  # type: ignore[no-untyped-def]
    # Seed 0, full beach, measured: fixed B 3471 J; the energy run 3455 J without the
    # unknown-terrain test, 3457 J with it under the default 3-of-3 stretch rule, 3489 J under
    # the old 2 of 3 (two packets straddling a boundary were "unknown" and the gait held).
    # (Without the test, `python -m backend.experiments.robustness --seeds 5` had the energy
    # run beat fixed B on all 5 seeds: by 0.94 % on average, 0.46 % at the least.)
    ours = dict(zip(beach.columns["run"], beach.columns["energy_j"], strict=True))["ours energy"]
    assert ours < _fixed_best(beach, "energy_j")
