"""Courses and terrains: lookup, validation, terrain under a distance."""

from __future__ import annotations

import itertools
import math

import pytest

from backend.sim.courses import COURSES, Course, get_course, stride_m_per_cycle
from backend.sim.terrains import TERRAINS, get_terrain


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
    assert set(COURSES) == {"thesis-trials", "beach", "patchwork"}
    trials = get_course("thesis-trials")
    assert [t for t, _ in trials.patches] == ["concrete", "grass", "dry_sand", "wet_sand"]
    assert all(ln == 20.0 for _, ln in trials.patches)
    assert get_course("thesis-trials", terrain="grass").patches == (("grass", 20.0),)
    beach = get_course("beach")
    names = [t for t, _ in beach.patches]
    assert names[:6] == ["concrete", "grass", "dry_sand", "wet_sand", "surf", "water"]
    assert names[6:] == ["surf", "wet_sand", "dry_sand", "grass", "concrete"]  # and back
    assert beach.turn_at_m is not None
    assert float(beach.yaw_at(beach.turn_at_m + 1.0)) == pytest.approx(math.pi)
    assert float(beach.yaw_at(1.0)) == 0.0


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
