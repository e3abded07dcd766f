"""Courses and terrains: lookup, validation, terrain under a distance."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from backend.sim.courses import COURSES, Course, get_course, stride_m_per_cycle
from backend.sim.terrains import TERRAINS, get_terrain
from backend.sources.sim import SimSource
from pipeline.gaits import get_gait


def test_terrain_names_and_lookup() -> None:
    assert TERRAINS == ("concrete", "grass", "dry_sand", "wet_sand", "tile", "surf", "water")
    for i, name in enumerate(TERRAINS):
        assert get_terrain(name).code == i
    assert not get_terrain("water").ground_contact
    assert get_terrain("surf").wave_height_m == pytest.approx(1.0)


def test_unknown_terrain_lists_valid_names() -> None:
    with pytest.raises(ValueError, match="unknown terrain 'lava'.*concrete.*water"):
        get_terrain("lava")


def test_terrain_at_follows_patches() -> None:
    c = Course("c", (("concrete", 2.0), ("grass", 3.0)))
    assert c.length_m == 5.0
    assert c.terrain_at(0.0) == "concrete"
    assert c.terrain_at(1.999) == "concrete"
    assert c.terrain_at(2.0) == "grass"
    assert c.terrain_at(4.9) == "grass"
    assert c.terrain_at(100.0) == "grass"  # the last terrain continues
    assert c.next_boundary_m(0.5) == 2.0
    assert math.isinf(c.next_boundary_m(3.0))


@pytest.mark.parametrize(
    ("patches", "match"),
    [
        ((("concrete", -1.0),), r"patches\[0\]\.length_m.*> 0"),
        ((("concrete", 0.0),), r"patches\[0\]\.length_m"),
        ((("concrete", float("nan")),), r"patches\[0\]\.length_m"),
        ((("concrete", 1.0), ("mud", 1.0)), r"patches\[1\]\.terrain.*'mud'.*dry_sand"),
        ((), "at least one"),
    ],
)
def test_bad_course_names_field_and_allowed(patches: tuple, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Course("bad", patches)


def test_course_is_frozen() -> None:
    c = Course.single("grass")
    with pytest.raises(AttributeError):
        c.name = "x"  # type: ignore[misc]


def test_builtin_courses() -> None:
    assert set(COURSES) == {"thesis-trials", "beach", "patchwork", "surf-drill"}
    trials = get_course("thesis-trials")
    assert [t for t, _ in trials.patches] == ["concrete", "grass", "dry_sand", "wet_sand"]
    assert all(ln == 20.0 for _, ln in trials.patches)
    assert get_course("thesis-trials", terrain="grass").patches == (("grass", 20.0),)
    beach = get_course("beach")
    names = [t for t, _ in beach.patches]
    assert names[:6] == ["concrete", "grass", "dry_sand", "wet_sand", "surf", "water"]
    # and back, turning half-way through the water
    assert names[6:] == ["water", "surf", "wet_sand", "dry_sand", "grass", "concrete"]
    assert beach.turn_at_m is not None
    assert float(beach.yaw_at(beach.turn_at_m + 1.0)) == pytest.approx(math.pi)
    assert float(beach.yaw_at(1.0)) == 0.0


@pytest.mark.parametrize("name", ["beach", "surf-drill"])
def test_the_way_back_retraces_the_way_out(name: str) -> None:
    course = get_course(name)
    assert course.turn_at_m is not None
    # The same terrain under the same place (sampled off the patch boundaries, where out
    # and back patches are half-open in opposite directions).
    for x in np.arange(course.turn_at_m + 0.25, course.length_m, 0.5):
        place = float(course.position_at(x))
        assert course.terrain_at(float(x)) == course.terrain_at(place), x
    assert float(course.position_at(course.length_m)) == pytest.approx(0.0)


def test_surf_drill_starts_on_the_beach_goes_through_the_surf_and_back_and_loops() -> None:
    drill = get_course("surf-drill")
    assert drill.patches == (("dry_sand", 3.0), ("wet_sand", 5.0), ("surf", 10.0),
                             ("water", 10.0), ("water", 10.0), ("surf", 10.0),
                             ("wet_sand", 5.0), ("dry_sand", 3.0))
    assert drill.loop and drill.length_m == pytest.approx(56.0)
    assert drill.turn_at_m == pytest.approx(28.0)  # half-way through the water
    assert drill.terrain_at(2.9) == "dry_sand" and drill.terrain_at(7.9) == "wet_sand"
    assert drill.terrain_at(8.0) == "surf" and drill.terrain_at(18.0) == "water"
    assert drill.terrain_at(40.0) == "surf" and drill.terrain_at(55.0) == "dry_sand"
    assert float(drill.yaw_at(30.0)) == pytest.approx(math.pi)
    # The second lap is the first again: terrain, heading, place.
    for x in np.arange(0.25, 56.0, 0.5):
        assert drill.terrain_at(float(x) + 56.0) == drill.terrain_at(float(x)), x
        assert float(drill.yaw_at(x + 56.0)) == float(drill.yaw_at(x))
        assert float(drill.position_at(x + 56.0)) == pytest.approx(float(drill.position_at(x)))
    assert drill.next_boundary_m(55.0) == pytest.approx(56.0)  # the lap's end, not inf
    assert drill.next_boundary_m(57.0) == pytest.approx(59.0)


def test_the_simulated_robot_reaches_the_surf_after_a_walk_and_comes_round_again() -> None:
    # An operator's drill: the wet-sand gait on land, swim in the surf and the water.
    src = SimSource("surf-drill", "D", seed=0, realtime=False, duration_s=170)
    entries: list[float] = []
    prev = None
    for sample in src:
        terrain = sample.truth.terrain
        if terrain != prev:
            if terrain == "surf" and prev == "wet_sand" and sample.truth.yaw_rad == 0.0:
                entries.append(sample.frame.t_ns / 1e9)
            src.command_gait(get_gait("swim" if terrain in ("surf", "water") else "D"))
        prev = terrain
    # After the console is up (first state ~1.6 s, README) and a walk: 12.5 s at gait D;
    # then the lap comes round and the surf again (~145 s later).
    assert len(entries) == 2, entries
    assert 10.0 <= entries[0] <= 30.0 and entries[1] > entries[0] + 60.0


def test_patchwork_is_seeded_and_uses_transition_cycles() -> None:
    a = get_course("patchwork", seed=3, transition_cycles=5)
    b = get_course("patchwork", seed=3, transition_cycles=5)
    c = get_course("patchwork", seed=4, transition_cycles=5)
    assert a == b
    assert a != c
    seq = [t for t, _ in a.patches]
    assert all(x != y for x, y in itertools.pairwise(seq))  # a transition at every boundary
    long = get_course("patchwork", seed=3, transition_cycles=50)
    assert long.patches[0][1] == pytest.approx(10 * a.patches[0][1])
    # A patch is Ts leg cycles long: metres = cycles * thesis speed / fc on that terrain.
    for terrain, length in a.patches:
        assert length == pytest.approx(5 * stride_m_per_cycle(terrain, 1.332))
    assert stride_m_per_cycle("concrete", 1.332) == pytest.approx(0.64 / 1.332)


def test_bad_course_arguments() -> None:
    with pytest.raises(ValueError, match="unknown course 'moon'.*beach"):
        get_course("moon")
    with pytest.raises(ValueError, match="transition_cycles"):
        get_course("patchwork", transition_cycles=0)
    with pytest.raises(ValueError, match="unknown terrain"):
        get_course("patchwork", terrains=("grass", "ice"))
    with pytest.raises(ValueError, match="unknown terrain"):
        get_course("thesis-trials", terrain="ice")
