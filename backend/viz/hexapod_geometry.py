"""Shapes and poses of the hexapod for the 3D view: pure numpy, no viser.

Frames: world x forward along the course, y to the left, z up; the ground is z = 0. The body
frame is the robot's centre with the same axes when yaw is 0. Each leg turns about its hip's
lateral (y) axis; a positive leg angle turns it like a wheel rolling forward (top to the front,
foot to the back), and angle 0 points the leg straight down, as the Buehler clock's offset
``phi_0`` assumes.

Meshes are ``(vertices, faces)`` with vertices ``(N, 3) float32`` in metres and faces
``(M, 3) uint32`` (counter-clockwise seen from outside).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.sim.legs import BODY_SIZE_M, HIP_X_BY_ROW_M
from pipeline.gaits import LEG_NAMES

Mesh = tuple[NDArray[np.float32], NDArray[np.uint32]]

# The Aqua shell (facts.json robot.body_size_m) and the hips' places along it live with the
# simulated robot (backend.sim.legs), so the view draws the legs where the simulator puts them.

# Reach of a leg from its hip axis to the foot (both shapes reach the same ground).
LEG_REACH_M = 0.17
LEG_WIDTH_M = 0.035
LEG_THICKNESS_M = 0.012
# Hips sit just outside the shell, a little below its centre line.
_HIP_X_M = HIP_X_BY_ROW_M
_HIP_Y_M = BODY_SIZE_M[1] / 2 + LEG_WIDTH_M / 2 + 0.01
_HIP_Z_M = -0.02
# Body centre height above the ground with a leg straight down.
RIDE_HEIGHT_M = LEG_REACH_M - _HIP_Z_M

# Ninja leg: a circular cage whose centre is off the hip axis (an offset wheel).
NINJA_RADIUS_M = 0.10
NINJA_OFFSET_M = LEG_REACH_M - NINJA_RADIUS_M

# Ground colours (RGB 0..255); the console uses the same palette.
TERRAIN_COLORS: dict[str, tuple[int, int, int]] = {
    "concrete": (150, 150, 150),
    "tile": (200, 196, 186),
    "grass": (84, 150, 62),
    "dry_sand": (226, 200, 140),
    "wet_sand": (166, 136, 90),
    "surf": (120, 170, 170),
    "water": (40, 90, 150),
}
UNKNOWN_COLOR: tuple[int, int, int] = (110, 110, 120)

# Trail colours per gait: the four Table 5-1 gaits distinct and bright against the ground
# colours, the other walking gaits (speed_*, wheel_*) by family, swimming in cyan/teal.
GAIT_COLORS: dict[str, tuple[int, int, int]] = {
    "A": (240, 90, 60),
    "B": (250, 200, 40),
    "C": (220, 90, 220),
    "D": (90, 130, 255),
    "swim": (0, 230, 230),
    "swim_slow": (60, 200, 170),
    "halt": (255, 40, 40),
}
_GAIT_FAMILY_COLORS: dict[str, tuple[int, int, int]] = {
    "speed_": (255, 150, 40), "wheel_": (170, 120, 255)}


def terrain_color(terrain: str | None) -> tuple[int, int, int]:
    """Display colour of a terrain name; a neutral grey for unknown or None."""
    if terrain is None:
        return UNKNOWN_COLOR
    return TERRAIN_COLORS.get(terrain, UNKNOWN_COLOR)


def gait_color(gait: str | None) -> tuple[int, int, int]:
    """Trail colour of a gait name (``GAIT_COLORS``, then by family); white if unknown."""
    if not gait:
        return (230, 230, 230)
    name = "halt" if gait.lower() in ("halt", "halted") else gait
    if name in GAIT_COLORS:
        return GAIT_COLORS[name]
    for prefix, color in _GAIT_FAMILY_COLORS.items():
        if name.startswith(prefix):
            return color
    return (230, 230, 230)


def hip_positions() -> NDArray[np.float64]:
    """Hip positions in the body frame, ``(6, 3)`` m, in ``LEG_NAMES`` order (left = +y)."""
    out = np.zeros((6, 3))
    for i, name in enumerate(LEG_NAMES):
        side = 1.0 if name.startswith("left") else -1.0
        row = ("front", "middle", "rear").index(name.split("_")[1])
        out[i] = (_HIP_X_M[row], side * _HIP_Y_M, _HIP_Z_M)
    return out


def quat_about_y(angle_rad: float) -> tuple[float, float, float, float]:
    """Quaternion ``(w, x, y, z)`` for a rotation by ``angle_rad`` about +y (a leg turning)."""
    h = 0.5 * float(angle_rad)
    return (math.cos(h), 0.0, math.sin(h), 0.0)


def quat_about_z(angle_rad: float) -> tuple[float, float, float, float]:
    """Quaternion ``(w, x, y, z)`` for a rotation by ``angle_rad`` about +z (yaw)."""
    h = 0.5 * float(angle_rad)
    return (math.cos(h), 0.0, 0.0, math.sin(h))


def rotate_y(points: NDArray[np.float64], angle_rad: float) -> NDArray[np.float64]:
    """Points ``(N, 3)`` rotated about +y by ``angle_rad`` (same sense as ``quat_about_y``)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return np.asarray(points, dtype=np.float64) @ rot.T


def _swept_rect(centre_xz: tuple[float, float], radius_m: float, a0: float, a1: float, *,
                n: int, width_m: float, thickness_m: float, closed: bool) -> Mesh:
    """A rectangular section (``thickness`` radial x ``width`` along y) swept along an arc.

    The arc lies in the x-z plane around ``centre_xz``: point(a) = centre + r (sin a, cos a),
    so a = 0 is straight up from the centre and a = pi straight down. ``closed`` joins the
    last section to the first (a full ring) instead of capping both ends.
    """
    count = n if closed else n + 1
    angles = np.linspace(a0, a1, count, endpoint=not closed)
    r_in, r_out = radius_m - thickness_m / 2, radius_m + thickness_m / 2
    half_w = width_m / 2
    verts = []
    for a in angles:
        s, c = math.sin(a), math.cos(a)
        for r, y in ((r_in, -half_w), (r_out, -half_w), (r_out, half_w), (r_in, half_w)):
            verts.append((centre_xz[0] + r * s, y, centre_xz[1] + r * c))
    faces: list[tuple[int, int, int]] = []
    segments = count if closed else count - 1
    for i in range(segments):
        j = (i + 1) % count
        for k in range(4):
            a, b = 4 * i + k, 4 * i + (k + 1) % 4
            c2, d = 4 * j + (k + 1) % 4, 4 * j + k
            faces.append((a, b, c2))
            faces.append((a, c2, d))
    if not closed:
        last = 4 * (count - 1)
        faces += [(0, 2, 1), (0, 3, 2), (last, last + 1, last + 2), (last, last + 2, last + 3)]
    return np.asarray(verts, dtype=np.float32), np.asarray(faces, dtype=np.uint32)


def box_mesh(size_m: Sequence[float], centre_m: Sequence[float] = (0.0, 0.0, 0.0)) -> Mesh:
    """An axis-aligned box of ``size_m`` (x, y, z) centred on ``centre_m``: 8 vertices, 12 faces."""
    sx, sy, sz = (float(v) / 2 for v in size_m)
    corners = np.array([[x, y, z] for x in (-sx, sx) for y in (-sy, sy) for z in (-sz, sz)])
    corners += np.asarray(centre_m, dtype=np.float64)
    faces = np.array([
        (0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
        (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3),
    ])
    return corners.astype(np.float32), faces.astype(np.uint32)


def merge_meshes(meshes: Iterable[Mesh]) -> Mesh:
    """One mesh from several: vertices stacked, face indices shifted."""
    verts, faces, offset = [], [], 0
    for v, f in meshes:
        verts.append(v)
        faces.append(f + offset)
        offset += len(v)
    return (np.concatenate(verts).astype(np.float32),
            np.concatenate(faces).astype(np.uint32))


def rhex_leg_mesh(*, n: int = 20) -> Mesh:
    """The RHex semicircular ("C") leg: a half ring from the hip (origin) to the foot.

    Its diameter is ``LEG_REACH_M``; the foot is at ``(0, 0, -LEG_REACH_M)`` and the arc bulges
    forward (+x), as a C-leg that rolls over its outer face in stance.
    """
    r = LEG_REACH_M / 2
    return _swept_rect((0.0, -r), r, 0.0, math.pi, n=n, width_m=LEG_WIDTH_M,
                       thickness_m=LEG_THICKNESS_M, closed=False)


def ninja_leg_mesh(*, n: int = 32) -> Mesh:
    """The Ninja leg: a circular cage turning off centre around a flipper plate.

    The ring's centre is ``NINJA_OFFSET_M`` below the hip axis, so its lowest point reaches
    ``LEG_REACH_M``; the flipper plate runs from the hip through the ring's centre.
    """
    ring = _swept_rect((0.0, -NINJA_OFFSET_M), NINJA_RADIUS_M, 0.0, 2 * math.pi, n=n,
                       width_m=LEG_WIDTH_M * 1.6, thickness_m=LEG_THICKNESS_M, closed=True)
    plate_len = NINJA_OFFSET_M + NINJA_RADIUS_M
    plate = box_mesh((0.09, LEG_WIDTH_M * 0.4, plate_len), (0.0, 0.0, -plate_len / 2))
    return merge_meshes([ring, plate])


def leg_mesh(leg_type: str) -> Mesh:
    """The mesh of one leg of ``leg_type`` ("rhex" or "ninja")."""
    if leg_type == "rhex":
        return rhex_leg_mesh()
    if leg_type == "ninja":
        return ninja_leg_mesh()
    raise ValueError(f"leg_type must be one of ['rhex', 'ninja'], got {leg_type!r}")


CLEARANCE_SAMPLES = 720  # 0.5 degree steps: the table is off by < 0.1 mm for these legs


def clearance_table(leg_vertices: NDArray[np.float32], *,
                    n: int = CLEARANCE_SAMPLES) -> NDArray[np.float64]:
    """Depth (m) of one leg's lowest point below the body centre, at ``n`` angles over a turn.

    ``leg_vertices`` ``(V, 3)`` is the leg's mesh in its hip frame (``leg_mesh``). A leg
    turns about its hip's y axis, so a vertex (x, z) goes to z' = -sin(a) x + cos(a) z;
    entry k is for a = 2 pi k / n. Returns ``(n + 1,)`` (the first repeated at the end).
    """
    a = np.linspace(0.0, 2 * math.pi, n + 1)[:, None]
    x = leg_vertices[:, 0].astype(np.float64)[None, :]
    z = leg_vertices[:, 2].astype(np.float64)[None, :]
    return -(_HIP_Z_M + np.min(-np.sin(a) * x + np.cos(a) * z, axis=1))


def body_clearance_m(table: NDArray[np.float64], leg_angle_rad: Sequence[float]) -> float:
    """Height (m) of the body centre above the ground on which its lowest foot stands.

    ``table`` from ``clearance_table``; ``leg_angle_rad`` ``(6,)``. The lowest of the six
    legs touches the ground (or, every leg up, the belly): a leg straight down gives about
    ``RIDE_HEIGHT_M``, legs turned away lower the body, so the feet in stance meet the
    ground instead of floating over it.
    """
    a = np.asarray(leg_angle_rad, dtype=np.float64)
    if a.size == 0 or not np.all(np.isfinite(a)):
        return RIDE_HEIGHT_M
    n = len(table) - 1
    lowest = float(np.max(np.interp(np.mod(a, 2 * math.pi),
                                    np.linspace(0, 2 * math.pi, n + 1), table)))
    return max(lowest, BODY_SIZE_M[2] / 2)  # all legs up: it lies on its belly


def wave_surface(x_m: NDArray[np.floating[Any]], *, level_m: float, amplitude_m: float,
                 phase_rad: float, wavelength_m: float = 6.0) -> NDArray[np.float64]:
    """Height ``(N,)`` m of a travelling wave surface at ``x_m`` ``(N,)`` along the course.

    ``level_m + amplitude_m * sin(2 pi x / wavelength + phase_rad)``: a single long swell, as
    the beach's breaking waves of about 1 m (thesis sec. 4.1) look at the robot's scale.
    """
    k = 2 * math.pi / wavelength_m
    return level_m + amplitude_m * np.sin(k * np.asarray(x_m, dtype=np.float64) + phase_rad)


def grid_mesh(x0_m: float, x1_m: float, width_m: float, *, nx: int, ny: int = 2) -> Mesh:
    """A flat ``nx`` x ``ny`` vertex grid over x in [x0, x1], y in [-w/2, w/2], z = 0.

    Vertex ``(i, j)`` is at index ``i * ny + j`` (i along x), so a wave only rewrites z.
    """
    xs = np.linspace(x0_m, x1_m, nx)
    ys = np.linspace(-width_m / 2, width_m / 2, ny)
    verts = np.array([(x, y, 0.0) for x in xs for y in ys], dtype=np.float32)
    faces = []
    for i in range(nx - 1):
        for j in range(ny - 1):
            a, b, c, d = i * ny + j, (i + 1) * ny + j, (i + 1) * ny + j + 1, i * ny + j + 1
            faces += [(a, b, c), (a, c, d)]
    return verts, np.asarray(faces, dtype=np.uint32)


def patch_extents(patches: Iterable[object], *,
                  turn_at_m: float | None = None) -> list[tuple[str, float, float]]:
    """``(terrain, x_start_m, x_end_m)`` of course patches laid end to end from x = 0.

    A patch is an object with ``terrain`` and ``length_m`` or a ``(terrain, length_m)`` pair.
    A course that turns round at ``turn_at_m`` walks back over the ground it came on, so only
    the patches up to the turn are laid out.
    """
    out, x = [], 0.0
    for p in patches:
        if turn_at_m is not None and x >= turn_at_m - 1e-9:
            break
        if isinstance(p, tuple):
            terrain, length = p[0], p[1]
        else:
            terrain, length = getattr(p, "terrain"), getattr(p, "length_m")  # noqa: B009
        length = float(length)
        if not length > 0:
            raise ValueError(f"course patch length_m must be > 0, got {length} for {terrain!r}")
        end = x + length if turn_at_m is None else min(x + length, turn_at_m)
        out.append((str(terrain), x, end))
        x += length
    return out
