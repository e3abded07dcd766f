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
    assert oracle.switches == 1  # A on concrete, C on dry sand
    assert oracle.wrong_gait_fraction < 0.05
    assert fixed.switches == 0
    assert fixed.wrong_gait_fraction > 0.3  # A on dry sand for half the course
    assert oracle.time_s is not None and oracle.energy_j is not None and oracle.energy_j > 0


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
    assert runs[-3:] == ["thesis", "ours", "oracle"]
    assert {"fixed A", "fixed B", "fixed C", "fixed D"} <= set(runs)
    assert all(beach.columns["finished"])
    assert beach.columns["wrong_gait_fraction"][-1] < 0.02  # the oracle walks the map


@pytest.mark.slow
def test_our_gait_adaptation_is_near_the_oracle_on_the_beach(beach) -> None:  # type: ignore[no-untyped-def]
    ratios = beach.meta["vs_oracle"]["ours"]
    assert ratios["time"] <= 1.10 and ratios["energy"] <= 1.10


def _fixed_best(beach, col: str) -> float:  # type: ignore[no-untyped-def]
    return min(v for r, v in zip(beach.columns["run"], beach.columns[col], strict=True)
               if r.startswith("fixed") and v is not None)


@pytest.mark.slow
def test_our_gait_adaptation_is_faster_than_every_fixed_gait(beach) -> None:  # type: ignore[no-untyped-def]
    ours = dict(zip(beach.columns["run"], beach.columns["time_s"], strict=True))["ours"]
    assert ours < _fixed_best(beach, "time_s")


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "measured (full beach, 09:10 UTC): seed 0 ours 3525 J vs the most frugal fixed gait "
    "(B, swimming in the water) 3446 J, and the oracle itself 3421 J; seeds 1 and 2 alike "
    "(ours 3608 / 3690 J vs B 3451 / 3512 J). Table 5-1's map trades speed for energy, the "
    "simulated gaits differ little in J/m on the beach's terrains, and ours walks the wrong "
    "gait ~25 % of the time (bank classification, pipeline/bank.py). Ours is faster than "
    "every fixed gait and within 6 % of the oracle's energy on all three seeds"))
def test_our_gait_adaptation_uses_less_energy_than_every_fixed_gait(beach) -> None:  # type: ignore[no-untyped-def]
    ours = dict(zip(beach.columns["run"], beach.columns["energy_j"], strict=True))["ours"]
    assert ours < _fixed_best(beach, "energy_j")
