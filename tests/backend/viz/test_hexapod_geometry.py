"""Shapes and poses of the 3D view: hand-computed cases and mesh invariants."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from backend.viz import hexapod_geometry as geo


def _edges_shared_twice(faces: np.ndarray) -> bool:
    """A closed (watertight) triangle mesh: every undirected edge belongs to two faces."""
    edges = Counter()
    for a, b, c in faces.tolist():
        for u, v in ((a, b), (b, c), (c, a)):
            edges[(min(u, v), max(u, v))] += 1
    return set(edges.values()) == {2}


def test_box_mesh_is_closed_and_spans_its_size() -> None:
    v, f = geo.box_mesh((0.64, 0.21, 0.12), (1.0, 0.0, 0.0))
    assert v.shape == (8, 3) and f.shape == (12, 3)
    np.testing.assert_allclose(v.min(axis=0), (0.68, -0.105, -0.06), atol=1e-6)
    np.testing.assert_allclose(v.max(axis=0), (1.32, 0.105, 0.06), atol=1e-6)
    assert _edges_shared_twice(f)


@pytest.mark.parametrize("leg_type", ["rhex", "ninja"])
def test_legs_are_closed_meshes_reaching_the_ground(leg_type: str) -> None:
    v, f = geo.leg_mesh(leg_type)
    assert v.dtype == np.float32 and f.dtype == np.uint32
    assert f.max() < len(v)
    # Pointing down (angle 0) the lowest point is one leg reach below the hip, within the
    # half thickness of the leg's section.
    assert -v[:, 2].min() == pytest.approx(geo.LEG_REACH_M + geo.LEG_THICKNESS_M / 2, abs=1e-4)
    assert _edges_shared_twice(f)


def test_rhex_leg_is_a_half_ring_bulging_forward() -> None:
    v, _ = geo.rhex_leg_mesh()
    r = geo.LEG_REACH_M / 2
    # Centre line of the C: the section centres lie on a circle of radius r around (0, -r).
    centre = np.array([0.0, -r])
    dist = np.hypot(v[:, 0] - centre[0], v[:, 2] - centre[1])
    assert dist.min() == pytest.approx(r - geo.LEG_THICKNESS_M / 2, abs=1e-5)
    assert dist.max() == pytest.approx(r + geo.LEG_THICKNESS_M / 2, abs=1e-5)
    assert v[:, 0].min() > -1e-6  # only a half: nothing behind the hip's vertical
    assert v[:, 0].max() == pytest.approx(r + geo.LEG_THICKNESS_M / 2, abs=1e-5)


def test_ninja_cage_turns_off_centre() -> None:
    v, _ = geo.ninja_leg_mesh()
    # The cage reaches R + e below the hip but only R - e above it: its centre is offset.
    below = -v[:, 2].min() - geo.LEG_THICKNESS_M / 2
    above = v[:, 2].max() - geo.LEG_THICKNESS_M / 2
    assert below == pytest.approx(geo.NINJA_RADIUS_M + geo.NINJA_OFFSET_M, abs=1e-4)
    assert above == pytest.approx(geo.NINJA_RADIUS_M - geo.NINJA_OFFSET_M, abs=1e-4)


def test_unknown_leg_type_names_the_valid_ones() -> None:
    with pytest.raises(ValueError, match=r"leg_type.*\['rhex', 'ninja'\]"):
        geo.leg_mesh("wheel")


def test_leg_quaternion_rolls_forward() -> None:
    # A quarter turn forward brings the foot (straight down) to the back, like a wheel
    # rolling in +x: (0, 0, -1) -> (-1, 0, 0).
    foot = np.array([[0.0, 0.0, -1.0]])
    np.testing.assert_allclose(geo.rotate_y(foot, math.pi / 2), [[-1.0, 0.0, 0.0]], atol=1e-12)
    w, x, y, z = geo.quat_about_y(math.pi / 2)
    assert (w, x, y, z) == pytest.approx((math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0))
    # The quaternion and rotate_y agree (rotation matrix of the quaternion).
    a = 0.7
    w, _, y, _ = geo.quat_about_y(a)
    rot = np.array([[1 - 2 * y * y, 0, 2 * w * y], [0, 1, 0], [-2 * w * y, 0, 1 - 2 * y * y]])
    np.testing.assert_allclose(geo.rotate_y(foot, a), foot @ rot.T, atol=1e-12)


def test_hips_left_positive_y_and_symmetric() -> None:
    hips = geo.hip_positions()
    assert hips.shape == (6, 3)
    left, right = hips[:3], hips[3:]
    assert (left[:, 1] > geo.BODY_SIZE_M[1] / 2).all()
    np.testing.assert_allclose(left[:, [0, 2]], right[:, [0, 2]])
    np.testing.assert_allclose(left[:, 1], -right[:, 1])
    assert list(left[:, 0]) == sorted(left[:, 0], reverse=True)  # front, middle, rear


def test_patch_extents_end_to_end_and_stop_at_the_turn() -> None:
    ext = geo.patch_extents([("concrete", 2.0), ("grass", 3.0), ("surf", 1.5)])
    assert ext == [("concrete", 0.0, 2.0), ("grass", 2.0, 5.0), ("surf", 5.0, 6.5)]
    # A course that walks back over its own ground lays out only the way out.
    there_and_back = [("concrete", 2.0), ("water", 3.0), ("concrete", 2.0)]
    assert geo.patch_extents(there_and_back, turn_at_m=5.0) == [
        ("concrete", 0.0, 2.0), ("water", 2.0, 5.0)]
    with pytest.raises(ValueError, match="length_m must be > 0"):
        geo.patch_extents([("grass", 0.0)])


def test_patch_extents_of_the_beach_course() -> None:
    from backend.sim.courses import get_course

    course = get_course("beach")
    ext = geo.patch_extents(course.patches, turn_at_m=course.turn_at_m)
    assert [t for t, _, _ in ext] == ["concrete", "grass", "dry_sand", "wet_sand", "surf",
                                      "water"]
    assert ext[-1][2] == pytest.approx(course.turn_at_m)


@pytest.mark.parametrize("leg_type", ["rhex", "ninja"])
def test_body_clearance_is_the_lowest_point_of_the_turned_legs(leg_type: str) -> None:
    verts = geo.leg_mesh(leg_type)[0].astype(np.float64)
    table = geo.clearance_table(geo.leg_mesh(leg_type)[0])
    # Every leg straight down: the foot's outer face, LEG_REACH + half the thickness below
    # the hip, which is _HIP_Z below the centre.
    assert geo.body_clearance_m(table, [0.0] * 6) == pytest.approx(
        geo.LEG_REACH_M + geo.LEG_THICKNESS_M / 2 - geo._HIP_Z_M, abs=1e-4)
    rng = np.random.default_rng(3)
    for _ in range(20):
        angles = rng.uniform(-4.0, 4.0, 6)
        by_hand = max(-(geo._HIP_Z_M + geo.rotate_y(verts, a)[:, 2].min()) for a in angles)
        assert geo.body_clearance_m(table, angles) == pytest.approx(
            max(by_hand, geo.BODY_SIZE_M[2] / 2), abs=5e-4)
    # Every leg pointing up: the body lies on its belly, not under the ground.
    assert geo.body_clearance_m(table, [math.pi] * 6) == pytest.approx(geo.BODY_SIZE_M[2] / 2)
    assert geo.body_clearance_m(table, [math.nan] * 6) == geo.RIDE_HEIGHT_M


def test_gait_colors_tell_the_table_gaits_and_swimming_apart() -> None:
    named = [geo.gait_color(g) for g in ("A", "B", "C", "D", "swim")]
    assert len(set(named)) == 5
    assert geo.gait_color("speed_3") == geo.gait_color("speed_1")  # one colour per family
    assert geo.gait_color("halt") == geo.gait_color("HALT")
    assert geo.gait_color(None) == geo.gait_color("no-such-gait")


def test_wave_surface_hand_values() -> None:
    x = np.array([0.0, 1.5, 3.0])
    z = geo.wave_surface(x, level_m=0.0, amplitude_m=0.5, phase_rad=0.0, wavelength_m=6.0)
    np.testing.assert_allclose(z, [0.0, 0.5, 0.0], atol=1e-12)


def test_grid_mesh_indexing() -> None:
    v, f = geo.grid_mesh(0.0, 2.0, 1.0, nx=3, ny=2)
    assert v.shape == (6, 3) and f.shape == (4, 3)
    np.testing.assert_allclose(v[2 * 1 + 1], (1.0, 0.5, 0.0))  # vertex (i=1, j=1)


def test_terrain_colors_cover_the_simulator_terrains() -> None:
    from backend.sim.terrains import TERRAINS

    assert set(TERRAINS) <= set(geo.TERRAIN_COLORS)
    assert geo.terrain_color(None) == geo.UNKNOWN_COLOR
    assert geo.terrain_color("lava") == geo.UNKNOWN_COLOR
